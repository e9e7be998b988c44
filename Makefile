# Two commands: `make demo` and `make test` (both run `make setup` first).
# Set-up is idempotent and cheap when nothing changed: tools/setup_venv.sh skips pip and
# tools/build_ws.sh skips colcon unless the content of their inputs changed (hash stamps
# in .venv/.ntv_pip_hash and ros_ws/install/.ntv_src_hash).
SHELL := /bin/bash
PYTHON ?= python3

.PHONY: setup venv workspace test demo clean

setup: workspace

venv:
	PYTHON="$(PYTHON)" tools/setup_venv.sh

workspace: venv
	tools/build_ws.sh

test: setup
	tools/run_tests.sh

demo: setup
	tools/demo.sh

# Build products only; results/ is kept.
clean:
	rm -rf .venv ros_ws/build ros_ws/install ros_ws/log
