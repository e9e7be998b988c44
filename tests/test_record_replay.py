"""`ntv record` and `ntv replay` as real processes over real DDS (loopback, own domain).

Each test starts the processes it needs (the helper nodes are small scripts written to
tmp_path), stops them with signals as a user would, and checks the bags with the bag reader.
"""
import json
from pathlib import Path
import signal
import subprocess
import textwrap
import time

import pytest

from ntv_bag.errors import BagRecoveredWarning
from ntv_bag.reader import bag_info, load_topics, read_bag
from ntv_bag.typestore import make, msg_to_dict
from ntv_bag.writer import BagWriter

RATE_HZ = 100
PERIOD_NS = 10_000_000

# Publishes N Imu at 100 Hz (sensor QoS) and a GroundForces every 20th sample (reliable),
# with content derived from the index, once the recorder has matched both topics.
PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    from ntv_msgs.msg import GroundForces
    n, log = int(sys.argv[1]), open(sys.argv[2], 'w')
    rclpy.init()
    node = rclpy.create_node('test_publisher')
    imu_pub = node.create_publisher(Imu, '/ntv/imu/chassis', qos_profile_sensor_data)
    gf_pub = node.create_publisher(GroundForces, '/ntv/ground_forces', 10)
    t0 = time.monotonic()
    while imu_pub.get_subscription_count() < 1 or gf_pub.get_subscription_count() < 1:
        if time.monotonic() - t0 > 20:
            sys.exit('publisher: no subscriber matched in 20 s')
        time.sleep(0.02)
    time.sleep(0.5)  # the reader side of the match may lag the writer side
    print('publishing', flush=True)
    start = time.monotonic()
    for i in range(n):
        imu = Imu()
        imu.header.stamp.sec, imu.header.stamp.nanosec = 1000 + i // 100, (i % 100) * 10_000_000
        imu.header.frame_id = 'imu_chassis'
        imu.linear_acceleration.z = 9.81 + 0.001 * i
        imu.angular_velocity.x = float(i)
        imu_pub.publish(imu)
        if i % 20 == 0:
            gf = GroundForces()
            gf.header.stamp = imu.header.stamp
            gf.front.z, gf.method, gf.status, gf.front_contact = 300.0 + i, 'paper', 1, True
            gf_pub.publish(gf)
        log.write(f'{i}\\n'); log.flush()
        delay = start + (i + 1) / 100 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.5)  # reliable samples still in flight
    node.destroy_node(); rclpy.try_shutdown()
""")

# Timestamps every /ntv/imu/chassis arrival with time.monotonic(); exits after N or a
# timeout, writing the arrivals as JSON.
# Arrival times are the rmw's receive timestamps of each sample (taken from the DDS
# layer), not the time a Python executor got round to a callback: the test measures the
# replay's timing on the wire, not the scheduling of the measuring process.
ARRIVALS = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    n, out, timeout = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node('test_arrivals')
    sub = node.create_subscription(Imu, '/ntv/imu/chassis', lambda m: None,
                                   qos_profile_sensor_data)
    arrivals = []
    print('ready', flush=True)
    end = time.monotonic() + timeout
    while len(arrivals) < n and time.monotonic() < end:
        with sub.handle:
            got = sub.handle.take_message(Imu, False)
        if got is None:
            time.sleep(0.0005)
            continue
        arrivals.append(got[1]['received_timestamp'] * 1e-9)
    json.dump(arrivals, open(out, 'w'))
    node.destroy_node(); rclpy.try_shutdown()
""")

# The machine's own timer jitter, side by side with a replay: a plain sleeper on an
# absolute 100 Hz schedule, wake-ups in wall time (the clock of rmw's receive stamps).
TICKER = textwrap.dedent("""
    import json, sys, time
    duration, out = float(sys.argv[1]), sys.argv[2]
    t0, wakes = time.monotonic(), []
    for k in range(int(duration / 0.01)):
        wait = t0 + k * 0.01 - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        wakes.append(time.time())
    json.dump(wakes, open(out, 'w'))
""")

# A node with use_sim_time: samples its own clock every 50 ms of wall time.
SIM_CLOCK = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.parameter import Parameter
    out, duration = sys.argv[1], float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('test_sim_clock',
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    samples = []
    print('ready', flush=True)
    end = time.monotonic() + duration
    next_sample = time.monotonic()
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
        if time.monotonic() >= next_sample:
            samples.append((time.monotonic(), node.get_clock().now().nanoseconds))
            next_sample += 0.05
    json.dump(samples, open(out, 'w'))
    node.destroy_node(); rclpy.try_shutdown()
""")


def _script(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _start(cmd, env, tmp_path: Path, name: str) -> subprocess.Popen:
    """Start a process with stdout/stderr to files (pipes could fill and block it)."""
    out = open(tmp_path / f'{name}.out', 'w')
    err = open(tmp_path / f'{name}.err', 'w')
    return subprocess.Popen([str(c) for c in cmd], env=env, stdout=out, stderr=err,
                            cwd=tmp_path)


def _log(tmp_path: Path, name: str) -> str:
    return ((tmp_path / f'{name}.out').read_text() + (tmp_path / f'{name}.err').read_text())


def _stop(proc: subprocess.Popen, tmp_path: Path, name: str, sig=signal.SIGINT) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f'{name} did not stop after {sig.name}:\n{_log(tmp_path, name)}')


def _wait_for(path_or_pred, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path_or_pred():
            return
        time.sleep(0.05)
    pytest.fail(f'timed out after {timeout} s waiting for {what}')


def _imu_bag(path: Path, n: int, t0_ns: int = 1000 * 10**9, with_forces: bool = True) -> None:
    """A 100 Hz bag of n Imu (content from the index) and a GroundForces every 20th."""
    with BagWriter(path) as bag:
        bag.add_topic('/ntv/imu/chassis', 'sensor_msgs/msg/Imu', 'sensor')
        if with_forces:
            bag.add_topic('/ntv/ground_forces', 'ntv_msgs/msg/GroundForces', 'default')
        for i in range(n):
            t = t0_ns + i * PERIOD_NS
            stamp = {'sec': t // 10**9, 'nanosec': t % 10**9}
            bag.write('/ntv/imu/chassis', t, make(
                'sensor_msgs/msg/Imu', header={'stamp': stamp, 'frame_id': 'imu_chassis'},
                linear_acceleration={'z': 9.81 + 0.001 * i}, angular_velocity={'x': float(i)}))
            if with_forces and i % 20 == 0:
                bag.write('/ntv/ground_forces', t + 1, make(
                    'ntv_msgs/msg/GroundForces', header={'stamp': stamp},
                    front={'z': 300.0 + i}, method='paper', status=1, front_contact=True))


def _check_published_content(bag: Path, n: int) -> None:
    data = load_topics(bag)
    imu = data['/ntv/imu/chassis']
    assert len(imu) == n, f'expected {n} Imu in the bag, got {len(imu)}'
    assert [int(m.angular_velocity.x) for _, m in imu] == list(range(n))
    for i, (_t, m) in enumerate(imu):
        assert m.linear_acceleration.z == pytest.approx(9.81 + 0.001 * i)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1000 + i // 100, (i % 100) * 10**7)
        assert m.header.frame_id == 'imu_chassis'
    gf = data['/ntv/ground_forces']
    assert [m.front.z for _, m in gf] == [300.0 + i for i in range(0, n, 20)]
    assert all(m.method == 'paper' and m.status == 1 and m.front_contact for _, m in gf)


def test_record_holds_exactly_what_was_published(tmp_path, ws_env, venv_python):
    n = 300
    bag = tmp_path / 'rec'
    rec = _start(['ntv', 'record', '--out', bag, '--topics', '/ntv/imu/chassis',
                  '/ntv/ground_forces', '--json', tmp_path / 'rec.json'], ws_env, tmp_path, 'rec')
    pub = subprocess.run([venv_python, _script(tmp_path, 'pub.py', PUBLISHER), str(n),
                          tmp_path / 'pub.log'], env=ws_env, capture_output=True, text=True,
                         timeout=40)
    assert pub.returncode == 0, pub.stderr
    assert _stop(rec, tmp_path, 'rec') == 0, _log(tmp_path, 'rec')
    report = json.loads((tmp_path / 'rec.json').read_text())
    assert report['messages'] == {'/ntv/imu/chassis': n, '/ntv/ground_forces': n // 20}
    assert report['received'] == report['messages']
    _check_published_content(bag, n)
    # Receive times are the recorder's clock, increasing; QoS of the publishers is kept.
    info = bag_info(bag)
    assert info['damage'] is None
    assert info['topics']['/ntv/imu/chassis']['qos'][0].reliability.name == 'BEST_EFFORT'
    assert info['topics']['/ntv/ground_forces']['qos'][0].reliability.name == 'RELIABLE'


def test_replay_into_recorder_gives_same_messages(tmp_path, ws_env):
    n = 200
    src = tmp_path / 'src'
    _imu_bag(src, n)
    out = tmp_path / 'out'
    rec = _start(['ntv', 'record', '--out', out, '--topics', '/ntv/imu/chassis',
                  '/ntv/ground_forces'], ws_env, tmp_path, 'rec')
    play = subprocess.run(['ntv', 'replay', src, '--wait-subscribers', '1', '--delay', '0.5',
                           '--json', tmp_path / 'play.json'], env=ws_env, capture_output=True,
                          text=True, timeout=40, cwd=tmp_path)
    assert play.returncode == 0, play.stderr
    time.sleep(0.3)
    assert _stop(rec, tmp_path, 'rec') == 0, _log(tmp_path, 'rec')
    played = json.loads((tmp_path / 'play.json').read_text())
    assert played['messages'] == {'/ntv/imu/chassis': n, '/ntv/ground_forces': n // 20}

    def by_topic(path):
        result = {}
        for topic, _type, _t, msg in read_bag(path):
            result.setdefault(topic, []).append(msg_to_dict(msg))
        return result
    # Same content, same order. (Not byte-equal: the DDS layer pads CDR payloads to a
    # multiple of 4 bytes, which rosbags' serializer does not, so the recorded copy may
    # end in up to 3 padding bytes.)
    assert by_topic(out) == by_topic(src)


def _cpu_times() -> tuple[int, int]:
    """(idle, total) jiffies of the machine, to tell a loaded machine in the report."""
    values = [int(v) for v in Path('/proc/stat').read_text().split('\n')[0].split()[1:]]
    return values[3] + values[4], sum(values)


# The bound is 2 ms beyond a plain sleeper's p99 in the same seconds: this VM stalls now
# and then (a 20 ms stall once in nine quiet runs, the player late too). Reruns: a stall
# the sleeper happens not to share.
@pytest.mark.timing
@pytest.mark.flaky(reruns=2)
def test_replay_timing_jitter(tmp_path, ws_env, venv_python):
    n = 500  # 5 s at 100 Hz
    src = tmp_path / 'src'
    _imu_bag(src, n, with_forces=False)
    sub = _start([venv_python, _script(tmp_path, 'arrivals.py', ARRIVALS), n,
                  tmp_path / 'arrivals.json', 25], ws_env, tmp_path, 'sub')
    _wait_for(lambda: 'ready' in _log(tmp_path, 'sub'), 20, 'the subscriber to start')
    idle0, total0 = _cpu_times()
    ticker = _start([venv_python, _script(tmp_path, 'ticker.py', TICKER), 15,
                     tmp_path / 'ticks.json'], ws_env, tmp_path, 'ticker')
    play = subprocess.run(['ntv', 'replay', src, '--wait-subscribers', '1', '--delay', '0.5',
                           '--json', tmp_path / 'play.json'], env=ws_env, capture_output=True,
                          text=True, timeout=40, cwd=tmp_path)
    idle1, total1 = _cpu_times()
    idle = (idle1 - idle0) / max(1, total1 - total0)
    assert play.returncode == 0, play.stderr
    assert sub.wait(timeout=30) == 0, _log(tmp_path, 'sub')
    arrivals = json.loads((tmp_path / 'arrivals.json').read_text())
    assert len(arrivals) == n, f'expected {n} arrivals, got {len(arrivals)}'
    assert ticker.wait(timeout=30) == 0, _log(tmp_path, 'ticker')
    ticks = [t for t in json.loads((tmp_path / 'ticks.json').read_text())
             if arrivals[0] <= t <= arrivals[-1]]
    assert len(ticks) > 0.9 * n, 'the reference sleeper did not cover the replay'

    def deviations_ms(stamps):
        return sorted(abs((b - a) * 1e3 - 10.0) for a, b in zip(stamps, stamps[1:]))
    dev_ms, machine_ms = deviations_ms(arrivals), deviations_ms(ticks)
    p99 = dev_ms[int(0.99 * (len(dev_ms) - 1))]
    p50 = dev_ms[len(dev_ms) // 2]
    machine_p99 = machine_ms[int(0.99 * (len(machine_ms) - 1))]
    # Drift check: absolute schedule, so the whole run lasts (n - 1) periods.
    span_ms = (arrivals[-1] - arrivals[0]) * 1e3
    late = json.loads((tmp_path / 'play.json').read_text())['lateness_ms']
    summary = (f'inter-arrival |dt - 10 ms|: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max '
               f'{dev_ms[-1]:.3f} ms; span {span_ms:.1f} ms for {n - 1} periods; player '
               f'lateness p99 {late["p99"]:.3f} ms; a plain sleeper beside it p99 '
               f'{machine_p99:.3f} ms; machine CPU idle {idle:.0%} during the run')
    print(summary)
    # 2 ms beyond what the machine's own timers did in the same seconds
    assert p99 < 2.0 + machine_p99, summary
    assert abs(span_ms - (n - 1) * 10.0) < 5.0, summary


def test_sigkill_leaves_readable_bag(tmp_path, ws_env, venv_python):
    bag = tmp_path / 'rec'
    rec = _start(['ntv', 'record', '--out', bag, '--topics', '/ntv/imu/chassis',
                  '/ntv/ground_forces'], ws_env, tmp_path, 'rec')
    pub = _start([venv_python, _script(tmp_path, 'pub.py', PUBLISHER), 1000,
                  tmp_path / 'pub.log'], ws_env, tmp_path, 'pub')
    _wait_for(lambda: 'publishing' in _log(tmp_path, 'pub'), 25, 'the publisher to start')
    time.sleep(4.0)
    rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=10)
    published = len((tmp_path / 'pub.log').read_text().split())
    _stop(pub, tmp_path, 'pub', signal.SIGTERM)
    with pytest.warns(BagRecoveredWarning):
        imu = [m for t, _, _, m in read_bag(bag) if t == '/ntv/imu/chassis']
    got = len(imu)
    # Bound: the recorder makes the bag durable every 0.5 s (50 samples at 100 Hz) and
    # discovery can miss nothing (the publisher waited for the match), so at least 80 %
    # of the ~400 samples published before the kill must be there, as a gapless head.
    fraction = got / published
    print(f'SIGKILL after {published} published: {got} recovered ({fraction:.1%})')
    assert fraction >= 0.8, f'recovered {got} of {published} published ({fraction:.1%})'
    assert got <= published
    assert [int(m.angular_velocity.x) for m in imu] == list(range(got))


def test_replay_clock_drives_sim_time(tmp_path, ws_env, venv_python):
    n = 300  # 3 s of bag time starting at t = 1000 s
    src = tmp_path / 'src'
    _imu_bag(src, n, with_forces=False)
    # The sampler's window (15 s) must outlast the replay's start-up (a cold first import
    # in a fresh clone took over 3 s), its 1 s delay and the 3 s of bag.
    sub = _start([venv_python, _script(tmp_path, 'simclock.py', SIM_CLOCK),
                  tmp_path / 'clock.json', 15.0], ws_env, tmp_path, 'sub')
    _wait_for(lambda: 'ready' in _log(tmp_path, 'sub'), 20, 'the sim-time node to start')
    play = subprocess.run(['ntv', 'replay', src, '--clock', '--topics', '/ntv/imu/chassis',
                           '--delay', '1.0'], env=ws_env, capture_output=True, text=True,
                          timeout=40, cwd=tmp_path)
    assert play.returncode == 0, play.stderr
    assert sub.wait(timeout=30) == 0, _log(tmp_path, 'sub')
    samples = [(w, s) for w, s in json.loads((tmp_path / 'clock.json').read_text()) if s > 0]
    assert len(samples) > 20, f'sim time never moved: {len(samples)} samples after /clock'
    sims = [s for _, s in samples]
    t0, t_end = 1000 * 10**9, 1000 * 10**9 + (n - 1) * PERIOD_NS
    assert all(t0 <= s <= t_end for s in sims), (min(sims), max(sims))
    assert sims == sorted(sims)
    assert sims[-1] >= t_end - 50_000_000, f'sim time stopped at {sims[-1]}, bag ends {t_end}'
    # While the bag plays, sim time advances at the wall rate (rate 1).
    moving = [(w, s) for w, s in samples if s < t_end]
    slope = (moving[-1][1] - moving[0][1]) * 1e-9 / (moving[-1][0] - moving[0][0])
    assert slope == pytest.approx(1.0, abs=0.1), f'sim/wall rate {slope:.3f}'


def test_cli_bad_input_one_line_exit_2(tmp_path, ws_env):
    for cmd, expected in (
            (['ntv', 'replay', tmp_path / 'missing'], 'no such path'),
            (['ntv', 'replay', tmp_path, '--rate', '0'], '--rate must be > 0'),
            (['ntv', 'record', '--out', tmp_path], 'does not exist'),
    ):
        res = subprocess.run([str(c) for c in cmd], env=ws_env, capture_output=True, text=True,
                             timeout=30)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and expected in lines[0], res.stderr
