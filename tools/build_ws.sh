#!/usr/bin/env bash
# colcon build of ros_ws/ against the venv (plain install, no --symlink-install).
# Skips colcon when nothing it depends on changed: a hash of every file under
# ros_ws/src and tools/wheel_vendor (names and contents, caches excluded), the CMake fix,
# this script and the venv's requirement hash, kept in ros_ws/install/.ntv_src_hash. A
# changed source file rebuilds (colcon itself then rebuilds incrementally).
# tools/wheel_vendor: interfaces the PyPI wheels lack (tf2_msgs), built only here.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
ws="$root/ros_ws"
stamp="$ws/install/.ntv_src_hash"

if [[ ! -f "$venv/.ntv_pip_hash" ]]; then
    echo "build: .venv missing or incomplete; run tools/setup_venv.sh (make setup) first" >&2
    exit 2
fi

src_hash() {
    (
        cd "$root"
        find ros_ws/src tools/wheel_vendor -type f \
            -not -path '*/__pycache__/*' -not -path '*/.pytest_cache/*' \
            -not -name '*.pyc' -not -path '*.egg-info/*' -print0 \
            | LC_ALL=C sort -z | xargs -0 sha256sum
        sha256sum tools/cmake/*.cmake tools/build_ws.sh
        cat "$venv/.ntv_pip_hash"
    ) | sha256sum | cut -d' ' -f1
}

want="$(src_hash)"
if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
    echo "build: ros_ws/install up to date (sources unchanged), skipping colcon"
    exit 0
fi
rm -f "$stamp"

# The venv is the only underlay: a ROS install sourced in the calling shell would mix
# two ROS builds in one process. AMENT_PREFIX_PATH also makes colcon chain
# .venv/local_setup.* into install/setup.bash.
export AMENT_PREFIX_PATH="$venv"
export CMAKE_PREFIX_PATH="$venv"
unset COLCON_PREFIX_PATH PYTHONPATH
# Build at most two packages at once (2 cores; cmake of ntv_msgs is the long one).
cd "$root"
"$venv/bin/colcon" --log-base ros_ws/log build \
    --base-paths ros_ws/src tools/wheel_vendor \
    --build-base ros_ws/build \
    --install-base ros_ws/install \
    --parallel-workers 2 \
    --event-handlers console_cohesion+ summary+ status- \
    --cmake-args \
        -DCMAKE_PROJECT_INCLUDE="$root/tools/cmake/wheel_include_fix.cmake" \
        -DPython3_EXECUTABLE="$venv/bin/python" \
        -DBUILD_TESTING=OFF \
        --no-warn-unused-cli

# Compile the numba kernels into their on-disk cache now, not in the first `ntv sim`
# (the install is a fresh copy, whose cache numba does not have: ~1 min to compile).
(
    set +u
    source "$ws/install/setup.bash"
    "$venv/bin/python" -m ntv_sim.warm
    "$venv/bin/python" -m ntv_estimation.online_kernel
    "$venv/bin/python" -m ntv_gap.blind
)

echo "$want" > "$stamp"
