#!/bin/bash
# Source ROS and the workspace (which chains /opt/ros/jazzy), then run the command.
set -e
set +u
source /ntv/ros_ws/install/setup.bash
exec "$@"
