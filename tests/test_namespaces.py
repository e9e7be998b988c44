"""Two vehicles on one graph: sim_node + estimator_node in /car1 and in /car2.

Every node uses names relative to its namespace (``ntv/imu/chassis``), so ``__ns:=/car1``
moves a whole vehicle. The two simulators drive at different speeds; each namespace must
carry only its own vehicle's odometry, each estimator must see only its own simulator's
samples (a second simulator's stream with the same stamps would be rejected as
``stamp_not_increasing``), and the root namespace's contract topics stay silent.
"""
import pytest

rclpy = pytest.importorskip('rclpy')

SPEEDS = {'/car1': 5.0, '/car2': 9.0}
DURATION_S = 3.0
SAMPLES = int(DURATION_S * 100) + 1


def test_two_vehicles_in_two_namespaces_do_not_hear_each_other(ros_graph):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu

    from ntv_msgs.msg import GroundForces
    g = ros_graph
    got = {ns: {'odom': g.collect(Odometry, f'{ns}/ntv/odom'),
                'imu': g.collect(Imu, f'{ns}/ntv/imu/chassis', sensor=True),
                'forces': g.collect(GroundForces, f'{ns}/ntv/ground_forces')}
           for ns in SPEEDS}
    root = {'odom': g.collect(Odometry, '/ntv/odom'),
            'imu': g.collect(Imu, '/ntv/imu/chassis', sensor=True),
            'forces': g.collect(GroundForces, '/ntv/ground_forces')}
    diags = g.collect(DiagnosticArray, '/diagnostics')
    for ns in SPEEDS:
        g.start('estimator_node', '-r', f'__ns:={ns}')
    sims = [g.start('sim_node', '-r', f'__ns:={ns}', '-p', f'speed_mps:={v}',
                    '-p', f'duration_s:={DURATION_S}', '-p', 'real_time_factor:=0.5',
                    '-p', 'exit_at_end:=true',
                    # the test's subscriber and the estimator, before sample 0
                    '-p', 'wait_for_subscribers:=2', '-p', 'publish_truth:=false')
            for ns, v in SPEEDS.items()]
    assert g.wait_for(lambda: all(p.poll() is not None for p in sims), 120), 'sims still run'
    g.spin(1.5)                                   # the last estimates and a diagnostics tick
    for p in sims:
        assert p.returncode == 0, p.stderr.read()[-2000:]
    for topic, msgs in root.items():
        assert msgs == [], f'{len(msgs)} messages on /ntv/{topic} (root namespace)'
    for ns, v in SPEEDS.items():
        odom, imu, forces = got[ns]['odom'], got[ns]['imu'], got[ns]['forces']
        speeds = [m.twist.twist.linear.x for m in odom]
        # 50 Hz odometry of this namespace's vehicle only (the other drives 4 m/s apart)
        assert len(odom) >= 0.9 * SAMPLES / 2, f'{ns}: {len(odom)} odometry messages'
        assert max(abs(s - v) for s in speeds) < 1.0, f'{ns}: speeds {min(speeds)}..{max(speeds)}'
        assert len(imu) >= 0.9 * SAMPLES, f'{ns}: {len(imu)} IMU messages'
        assert len({(m.header.stamp.sec, m.header.stamp.nanosec) for m in imu}) == len(imu), \
            f'{ns}: repeated IMU stamps (another vehicle on this topic)'
        est = [v for _, _, v in g.diag(diags, f'{ns} ntv_estimation')]
        assert est, f'no /diagnostics of the estimator in {ns}'
        # on 2 shared cores an estimator behind its input drops sensor-QoS samples
        # (seen: 150 of 301 at load 8): the bound says it estimates in its namespace
        assert len(forces) >= 0.4 * SAMPLES, f'{ns}: {len(forces)} ground-force estimates'
        assert est[-1]['rejected_total'] == '0', f'{ns} estimator: {est[-1]}'
        assert int(est[-1]['received']) <= 3 * SAMPLES, f'{ns} estimator: {est[-1]}'
