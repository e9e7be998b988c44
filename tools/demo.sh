#!/usr/bin/env bash
# `make demo`: the main job on the default IPM vehicle (tools/demo.py says what it runs),
# in the workspace environment with DDS kept on loopback.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
set +u
# shellcheck disable=SC1091
source ros_ws/install/setup.bash
set -u

# Keep DDS on loopback and off other runs' domains (same rule as the tests).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=$(( 1 + $$ % 101 ))
unset ROS_LOCALHOST_ONLY

mkdir -p results/demo
# The nodes' own log files go with the results (rcl logging also needs a writable
# directory: without HOME it fails at rclpy.init()).
export ROS_LOG_DIR="$root/results/demo/ros_log"
exec "$root/.venv/bin/python" tools/demo.py
