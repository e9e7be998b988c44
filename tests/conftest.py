"""Session-wide set-up for tests that touch a ROS graph.

DDS traffic stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and each test
session gets its own ROS_DOMAIN_ID, so parallel runs on one machine (two checkouts,
CI next to a developer) do not hear each other. Both are put into os.environ when this
file is loaded, before any test starts rclpy, so in-process nodes and every child
process inherit them. tools/run_tests.sh passes tests/ first, which makes pytest load
this file at start-up for the whole run, ros_ws/src/*/test included.
"""
import os
from pathlib import Path
import subprocess
import tempfile

import pytest

REPO = Path(__file__).resolve().parents[1]
WS_INSTALL = REPO / 'ros_ws' / 'install'
VENV_PYTHON = REPO / '.venv' / 'bin' / 'python'

# Valid domain ids with the default port mapping are 0..101 (232 max on Linux); 0 is
# what an unconfigured ROS process uses, so keep clear of it.
DOMAIN_ID = 1 + os.getpid() % 101

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
# The deprecated switch would otherwise be reported as conflicting with the range.
os.environ.pop('ROS_LOCALHOST_ONLY', None)
# rcl logging needs a writable log directory (it fails at rclpy.init() without HOME);
# a per-session one also keeps test runs out of ~/.ros/log.
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='ntv-test-ros-log-'))


def _sourced_env() -> dict[str, str]:
    """The environment of `source ros_ws/install/setup.bash`, on top of os.environ."""
    setup_bash = WS_INSTALL / 'setup.bash'
    if not setup_bash.is_file():
        pytest.fail(f'{setup_bash} missing: run `make setup` first', pytrace=False)
    ament = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    if str(WS_INSTALL / 'ntv_msgs') in ament:
        return dict(os.environ)
    out = subprocess.run(
        ['bash', '-c', f'set +u; source "{setup_bash}" && env -0'],
        check=True, capture_output=True, env=dict(os.environ)).stdout
    pairs = (item.split('=', 1) for item in out.decode().split('\0') if '=' in item)
    return dict(pairs)


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    """The ROS_DOMAIN_ID of this test session."""
    return DOMAIN_ID


@pytest.fixture(scope='session')
def ws_env(ros_domain_id) -> dict[str, str]:
    """Environment for child processes: the sourced workspace plus the ROS test isolation.

    Works whether or not the calling shell sourced the workspace (tools/run_tests.sh
    does; a bare `.venv/bin/pytest tests` does not).
    """
    env = _sourced_env()
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env.pop('ROS_LOCALHOST_ONLY', None)
    env['ROS_LOG_DIR'] = os.environ['ROS_LOG_DIR']
    return env


@pytest.fixture(scope='session')
def venv_python() -> str:
    """The interpreter that has the ROS wheels (run child Python processes with it)."""
    if not VENV_PYTHON.exists():
        pytest.fail(f'{VENV_PYTHON} missing: run `make setup` first', pytrace=False)
    return str(VENV_PYTHON)


@pytest.fixture(scope='session', autouse=True)
def compiled_kernels(ws_env, tmp_path_factory):
    """Compile the simulator's numba kernels into their on-disk cache before any test.

    Why: in a fresh clone the first process that imports them compiles for tens of
    seconds; a node started by a multi-process test would then miss its start-up timeout.
    Once cached (cache=True, next to the installed modules) this costs about a second.
    """
    out = tmp_path_factory.mktemp('warmup') / 'bag'
    subprocess.run(['ntv', 'sim', '--duration', '0.2', '--out', str(out)], env=ws_env,
                   check=True, capture_output=True, timeout=600)
