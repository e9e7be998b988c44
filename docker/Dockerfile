# syntax=docker/dockerfile:1
# The stack on a real ROS 2 Jazzy (Ubuntu 24.04): system ROS, rosdep for every key the
# package.xml files name, pip only for what has no rosdep key.
#   docker build -f docker/Dockerfile -t ntv:jazzy .       (from the repo root)
#   docker run --rm ntv:jazzy                               (ros2 run ntv_sim sim_node)
#   docker run --rm -it ntv:jazzy ntv --help
# Not built in the project's own set-up (no Docker engine on the dev/CI machines).
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
WORKDIR /ntv

# rosdep reads the package.xml files under ros_ws/src.
COPY ros_ws/src ros_ws/src
RUN apt-get update \
 && rosdep update --rosdistro jazzy \
 && rosdep install --from-paths ros_ws/src --ignore-src -y --rosdistro jazzy \
 && apt-get install -y --no-install-recommends python3-pip \
 && rm -rf /var/lib/apt/lists/*

# pip-only dependencies (no rosdep keys): rosbags, mcap, mcap-ros2-support (bag I/O,
# ntv_tools), filterpy (ntv_estimation "kalman"), numba and llvmlite (ntv_sim), control
# (python-control, ntv_control), dask and distributed (the fan-out engine, ntv_sim.fanout).
# Same versions as requirements/constraints.txt. numpy and
# scipy stay Ubuntu's (held as constraints): the ROS message modules are compiled
# against that numpy. --break-system-packages: Ubuntu 24.04 marks its Python
# externally managed (PEP 668).
COPY requirements/constraints.txt /tmp/constraints.txt
RUN python3 -c 'import numpy, scipy; print(f"numpy=={numpy.__version__}"); print(f"scipy=={scipy.__version__}")' \
        > /tmp/system-pins.txt \
 && grep -E '^(rosbags|mcap|mcap-ros2-support|filterpy|numba|llvmlite|control|dask|distributed)==' \
        /tmp/constraints.txt \
        > /tmp/pip-only.txt \
 && pip3 install --break-system-packages --no-cache-dir \
        -c /tmp/system-pins.txt -r /tmp/pip-only.txt

# The rest of the workspace and a plain colcon build: on a real ROS install no include
# path fix (tools/cmake) is needed, and executables land in install/<pkg>/lib/<pkg>/.
COPY . .
RUN source /opt/ros/jazzy/setup.bash \
 && colcon --log-base ros_ws/log build --base-paths ros_ws/src \
        --build-base ros_ws/build --install-base ros_ws/install

COPY docker/entrypoint.sh /ntv_entrypoint.sh
ENTRYPOINT ["/ntv_entrypoint.sh"]
CMD ["ros2", "run", "ntv_sim", "sim_node"]
