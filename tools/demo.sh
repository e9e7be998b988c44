#!/usr/bin/env bash
# `make demo`, for now: the smallest real end-to-end run. Two processes exchange an
# ntv_msgs/GroundForces over DDS (Fast DDS, loopback only) and the listener checks the
# content. It will grow into the main job on the default IPM vehicle.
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

out="results/demo"
mkdir -p "$out"
# The nodes' own log files go with the results (rcl logging also needs a writable
# directory: without HOME it fails at rclpy.init()).
export ROS_LOG_DIR="$root/$out/ros_log"
py="$root/.venv/bin/python"

echo "demo: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, GroundForces talker -> listener on /ntv/ground_forces"
"$py" tools/groundforces_ping.py listen --timeout 30 --expect-known > "$out/groundforces_received.json" &
listener=$!
"$py" tools/groundforces_ping.py talk --duration 30 &
talker=$!
# End the talker (by its pid) whatever happens to the listener.
trap 'kill "$talker" 2>/dev/null || true' EXIT

rc=0
wait "$listener" || rc=$?
kill "$talker" 2>/dev/null || true
wait "$talker" 2>/dev/null || true

if [[ $rc -ne 0 ]]; then
    echo "demo: FAILED (listener exit $rc)" >&2
    exit 1
fi
echo "demo: received and matched the sent message; written to $out/groundforces_received.json"
"$py" -c 'import json,sys; m=json.load(open(sys.argv[1])); print("  stamp", m["header"]["stamp"], "front", m["front"], "status", m["status"])' \
    "$out/groundforces_received.json"
