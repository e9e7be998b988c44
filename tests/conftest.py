"""Session-wide set-up for tests that touch a ROS graph.

DDS traffic stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and each test
session gets its own ROS_DOMAIN_ID, so parallel runs on one machine (two checkouts,
CI next to a developer) do not hear each other. Both are put into os.environ when this
file is loaded, before any test starts rclpy, so in-process nodes and every child
process inherit them. tools/run_tests.sh passes tests/ as a path, which makes pytest load
this file at start-up for the whole run, ros_ws/src/*/test included.
"""
import os
from pathlib import Path
import subprocess
import tempfile
import time

from hypothesis import HealthCheck, settings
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

# Property-based tests (hypothesis): the same generated cases on every run (seeded), no
# example database in the tree; each test sets its own max_examples and deadline.
settings.register_profile('ntv', derandomize=True, database=None, suppress_health_check=[
    HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
settings.load_profile('ntv')


def pytest_configure(config):
    config.addinivalue_line('markers', 'timing: a wall-clock bound; tools/run_tests.sh runs '
                                       'these alone, after the parallel pass')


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


NODE_EXES = {'sim_node': ('ntv_sim', 'sim_node'),
             'estimator_node': ('ntv_estimation', 'estimator_node'),
             'tilt_controller_node': ('ntv_control', 'tilt_controller_node')}


class RosGraph:
    """A test's own rclpy context and node: publish hand-made messages, collect topics,
    start node processes (killed at the end)."""

    def __init__(self, env: dict[str, str]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.env = env
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('ntv_test_graph', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.procs: list[subprocess.Popen] = []
        self._pubs: dict[str, object] = {}

    # -- processes -------------------------------------------------------------------
    def start(self, name: str, *ros_args: str) -> subprocess.Popen:
        p = subprocess.Popen([str(node_path(name)), '--ros-args', *ros_args], env=self.env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.procs.append(p)
        return p

    # -- topics ----------------------------------------------------------------------
    def publish(self, topic: str, msg: object) -> None:
        from rclpy.qos import qos_profile_sensor_data
        if topic not in self._pubs:
            sensor = topic in ('/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer',
                               '/ntv/steering', '/ntv/odom', '/ntv/ground_forces')
            self._pubs[topic] = self.node.create_publisher(
                type(msg), topic, qos_profile_sensor_data if sensor else 10)
        self._pubs[topic].publish(msg)

    def collect(self, msg_type: type, topic: str, sensor: bool = False) -> list:
        """Every message on ``topic`` from now on. ``sensor``: best effort, as the sensor
        topics are offered, with a deep queue: the sensor profile's 5 dropped samples
        when the test process was slow to spin beside a busy worker (269 of 301)."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        got: list = []
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT) if sensor \
            else 1000
        self.node.create_subscription(msg_type, topic, got.append, qos)
        return got

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def wait_for(self, predicate, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if predicate():
                return True
            self.spin(0.05)
        return predicate()

    @staticmethod
    def diag(arrays: list, name_part: str) -> list:
        """The DiagnosticStatus entries of collected /diagnostics arrays whose name has
        ``name_part``, in arrival order: (level int, message, {key: value})."""
        out = []
        for arr in arrays:
            for st in arr.status:
                if name_part in st.name:
                    level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                    out.append((level, st.message, {kv.key: kv.value for kv in st.values}))
        return out

    def close(self) -> None:
        import rclpy
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=20)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def ros_graph(ws_env):
    """A :class:`RosGraph` on this session's domain; its node processes die with it."""
    g = RosGraph(ws_env)
    try:
        yield g
    finally:
        g.close()


def node_path(name: str) -> Path:
    """The installed executable of a node (``ros2 run`` layout)."""
    pkg, exe = NODE_EXES[name]
    return WS_INSTALL / pkg / 'lib' / pkg / exe


@pytest.fixture(scope='session')
def node_exe():
    """:func:`node_path`: the executable of a node by name."""
    return node_path


def stamp_msg(msg, stamp_ns: int):
    """``msg`` with its header stamp set to ``stamp_ns``."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return msg


@pytest.fixture(scope='session')
def make_msg():
    """Builders of the contract's input messages (rclpy types), by topic."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, JointState

    def imu(stamp_ns: int, accel_z: float = 9.81, rate_x: float = 0.0):
        m = Imu()
        m.orientation.w = 1.0
        m.angular_velocity.x = float(rate_x)
        m.linear_acceleration.z = float(accel_z)
        return stamp_msg(m, stamp_ns)

    def joint(stamp_ns: int, name: str, value: float):
        m = JointState()
        m.name = [name]
        m.position = [float(value)]
        return stamp_msg(m, stamp_ns)

    def odom(stamp_ns: int, speed: float):
        m = Odometry()
        m.twist.twist.linear.x = float(speed)
        m.pose.pose.orientation.w = 1.0
        return stamp_msg(m, stamp_ns)
    return {'imu': imu, 'joint': joint, 'odom': odom}
