#!/usr/bin/env bash
# The whole suite in one pytest run, from the repo root, in the workspace environment
# (ros_ws/install/setup.bash, which chains the venv), with the venv's interpreter.
# Extra arguments go to pytest (e.g. tools/run_tests.sh -k dds -x).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

if [[ ! -f ros_ws/install/setup.bash ]]; then
    echo "run_tests: ros_ws/install/setup.bash missing; run make setup first" >&2
    exit 2
fi
# colcon's scripts read unset variables.
set +u
# shellcheck disable=SC1091
source ros_ws/install/setup.bash
set -u

# The gap diagnosis's tests first: they are the longest files, and a worker that takes
# one last runs alone at the end while the other idles.
test_dirs=(ros_ws/src/ntv_gap/test tests)
for d in ros_ws/src/*/test; do
    [[ -d "$d" && "$d" != ros_ws/src/ntv_gap/test ]] && test_dirs+=("$d")
done

# Static checks first (ruff.toml, mypy.ini): they take seconds and name the line.
"$root/.venv/bin/ruff" check --quiet
"$root/.venv/bin/mypy"

# importlib mode: several packages have test files of the same name
# (test_package_layout.py) and ROS test dirs have no __init__.py.
# One worker per core (NTV_TEST_WORKERS overrides; 0: in this process), whole files per
# worker: a file's module fixtures (the diagnoses, the recordings) are computed once, and
# each worker has its own ROS_DOMAIN_ID (tests/conftest.py), so DDS tests do not meet.
# Most of a serial run waits on node processes and DDS, so two workers on two cores
# take about half the time. Tests marked `timing` (wall-clock jitter bounds) then run
# alone: beside a busy worker they measure the other worker, not the code.
workers="${NTV_TEST_WORKERS:-$(nproc)}"
pytest=("$root/.venv/bin/python" -m pytest --rootdir "$root" --import-mode=importlib
        --timeout=900 -ra)
status=0
"${pytest[@]}" -n "$workers" --dist loadfile -m "not timing" "${test_dirs[@]}" "$@" || status=$?
timing=0
"${pytest[@]}" -p no:xdist -m timing "${test_dirs[@]}" "$@" || timing=$?
# 5: no test selected in that pass (e.g. -k naming tests of the other); in both: 5
if [[ $status -eq 5 && $timing -eq 5 ]]; then exit 5; fi
[[ $status -eq 5 ]] && status=0
[[ $timing -eq 5 ]] && timing=0
exit $(( status > timing ? status : timing ))
