"""`sim_node` as its own process over real DDS: the sensor topics arrive at 100 Hz."""
import os
from pathlib import Path
import subprocess
import time

import pytest

REPO = Path(__file__).resolve().parents[1]
SIM_NODE = REPO / 'ros_ws' / 'install' / 'ntv_sim' / 'lib' / 'ntv_sim' / 'sim_node'


def test_sim_node_is_installed_for_ros2_run():
    assert SIM_NODE.is_file() and os.access(SIM_NODE, os.X_OK)


# A wall-clock rate: beside a busy test worker the node falls behind real time and
# restarts its schedule (97.4 Hz seen in CI), which measures the other worker.
@pytest.mark.timing
def test_sim_node_publishes_sensors_at_100_hz(ws_env):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState

    proc = subprocess.Popen([str(SIM_NODE), '--ros-args', '-p', 'duration_s:=12.0',
                             '-p', 'tilt:=driver', '-p', 'speed_mps:=8.0'],
                            env=ws_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node('rate_probe')
    arrivals = {'/ntv/imu/chassis': [], '/ntv/imu/body': [], '/ntv/tilt/potentiometer': []}
    stamps = {k: [] for k in arrivals}

    def cb(topic):
        def f(msg):
            arrivals[topic].append(time.monotonic())
            stamps[topic].append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        return f
    for topic in arrivals:
        typ = JointState if 'tilt' in topic else Imu
        # best effort as offered, a deep queue: a probe slow to spin drops none
        node.create_subscription(typ, topic, cb(topic),
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and min(len(v) for v in arrivals.values()) < 700:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        proc.terminate()
        out = proc.communicate(timeout=10)[0].decode(errors='replace')
    for topic, arr in arrivals.items():
        assert len(arr) >= 700, f'{topic}: {len(arr)} messages; node said: {out[-2000:]}'
        # rate over a 5 s window after the start-up transient (discovery, first samples)
        a = [x for x in arr if arr[0] + 1.0 <= x <= arr[0] + 6.0]
        rate = (len(a) - 1) / (a[-1] - a[0])
        assert rate == pytest.approx(100.0, rel=0.02), f'{topic}: {rate:.2f} Hz'
        # stamps are sim time of the measurement: 10 ms apart exactly
        d = [b - a_ for a_, b in zip(stamps[topic], stamps[topic][1:])]
        assert max(abs(x - 0.01) for x in d) < 1e-6 or len({round(x, 6) for x in d}) <= 2


def test_sim_node_drives_clock_with_the_sim_time_it_stamps(ros_graph):
    """Stamps are sim time from 0: by default the node publishes that time on /clock, so
    the stamps mean something on the graph (a node with use_sim_time follows them)."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu
    g = ros_graph
    clock = g.collect(Clock, '/clock')
    imu = g.collect(Imu, '/ntv/imu/chassis', sensor=True)
    p = g.start('sim_node', '-p', 'duration_s:=1.0', '-p', 'wait_for_subscribers:=1')
    assert g.wait_for(lambda: p.poll() is not None, 60), 'sim_node did not end its run'
    g.spin(0.3)

    def ns(t):
        return t.sec * 10**9 + t.nanosec
    ticks = [ns(m.clock) for m in clock]
    stamps = [ns(m.header.stamp) for m in imu]
    assert len(ticks) >= 90 and len(stamps) >= 90, (len(ticks), len(stamps))
    # one tick per sample, at the sample's stamp (sim time 0 .. 1 s)
    assert set(stamps) <= set(ticks) and max(ticks) == 10**9, (ticks[:3], ticks[-3:])


def test_sim_node_publishes_the_vehicle_as_markers_and_tf(ros_graph):
    """/ntv/markers: the eight bodies, three wheels and the road, in base_link, at 20 Hz
    of sim time, each array stamped with a sample's stamp (the truth's: reliable QoS, so
    every sample's arrives; the IMUs are best effort and lose some on a loaded machine);
    /tf and /tf_static join the frames the messages name, and the chassis frame's roll is
    the truth's."""
    import math

    from sensor_msgs.msg import Imu
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray

    from ntv_msgs.msg import VehicleTruth
    g = ros_graph
    arrays = g.collect(MarkerArray, '/ntv/markers')
    tf = g.collect(TFMessage, '/tf')
    tf_static = g.collect(TFMessage, '/tf_static')
    truth = g.collect(VehicleTruth, '/ntv/sim/truth')
    g.collect(Imu, '/ntv/imu/chassis', sensor=True)     # the subscriber sim_node waits for
    p = g.start('sim_node', '-p', 'duration_s:=1.0', '-p', 'wait_for_subscribers:=1')
    assert g.wait_for(lambda: p.poll() is not None, 60), 'sim_node did not end its run'
    g.spin(0.3)
    assert 18 <= len(arrays) <= 21, len(arrays)          # 1 s at 20 Hz (+ sample 0)
    kinds = sorted(m.type for m in arrays[-1].markers)
    assert kinds == [1, 3, 3, 3] + [4] * 8, kinds         # CUBE, 3 CYLINDERs, 8 LINE_STRIPs
    assert {m.header.frame_id for m in arrays[-1].markers} == {'base_link'}
    stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in truth}
    assert len(stamps) >= 100, len(stamps)                # every sample of 1 s at 100 Hz
    assert {(a.markers[0].header.stamp.sec, a.markers[0].header.stamp.nanosec)
            for a in arrays} <= stamps
    edges = {(t.header.frame_id, t.child_frame_id) for m in tf for t in m.transforms}
    assert edges == {('odom', 'base_link')} | {('base_link', f'm_b{i}') for i in range(1, 9)}
    static = {(t.header.frame_id, t.child_frame_id) for m in tf_static for t in m.transforms}
    assert static == {('odom', 'road'), ('m_b1', 'imu_chassis'), ('m_b2', 'imu_body')}
    roll = {(m.header.stamp.sec, m.header.stamp.nanosec): m.body_roll[0] for m in truth}
    checked = 0
    for m in tf:
        for t in m.transforms:
            key = (t.header.stamp.sec, t.header.stamp.nanosec)
            if t.child_frame_id == 'm_b1' and key in roll:
                phi = 2 * math.atan2(t.transform.rotation.x, t.transform.rotation.w)
                assert abs(phi - roll[key]) < 1e-9, (phi, roll[key])
                checked += 1
    assert checked >= 15, checked
