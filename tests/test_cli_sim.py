"""`ntv equilibrium` and `ntv sim` as a user runs them: JSON keys, bags, bad input."""
import json
import subprocess

import pytest
import yaml


def ntv(ws_env, *args, check=True):
    p = subprocess.run(['ntv', *map(str, args)], env=ws_env, capture_output=True, text=True,
                       timeout=300)
    if check and p.returncode != 0:
        raise AssertionError(f'ntv {args} failed ({p.returncode}): {p.stderr}')
    return p


def test_equilibrium_json(ws_env, tmp_path):
    out = tmp_path / 'eq.json'
    ntv(ws_env, 'equilibrium', '--model', 'ipm', '--json', out)
    d = json.loads(out.read_text())
    for key in ('com', 'tire_normal_N', 'suspension_force_N', 'driving_torque_Nm',
                'max_constraint_violation'):
        assert key in d
    assert set(d['tire_normal_N']) == {'W1', 'W2', 'W3'}
    assert set(d['suspension_force_N']) == {'S1', 'S2', 'S3'}
    weight = d['total_mass_kg'] * 9.81
    assert sum(d['tire_normal_N'].values()) == pytest.approx(weight, rel=1e-9)


@pytest.fixture(scope='module')
def sim_bag(ws_env, tmp_path_factory):
    d = tmp_path_factory.mktemp('sim')
    ntv(ws_env, 'sim', '--model', 'ipm', '--scenario', 'slalom', '--speed', '8.0',
        '--tilt', 'driver', '--out', d / 'bag', '--json', d / 'sim.json')
    return d / 'bag', json.loads((d / 'sim.json').read_text())


def test_sim_json_keys(sim_bag):
    _, d = sim_bag
    for key in ('duration_s', 'wall_s', 'real_time_factor', 'max_constraint_violation',
                'max_abs_roll_rad', 'messages'):
        assert key in d
    assert set(d['max_abs_roll_rad']) == {'m_b1', 'm_b2'}
    assert d['duration_s'] == pytest.approx(20.0)
    assert d['max_constraint_violation'] < 1e-8
    n = d['messages']
    assert n['/ntv/imu/chassis'] == n['/ntv/imu/body'] == n['/ntv/tilt/potentiometer'] == 2001
    assert n['/ntv/odom'] == 1001
    assert n['/ntv/sim/truth'] == 2001


def test_sim_bag_opens_with_rosbags(sim_bag):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    bag, d = sim_bag
    counts = {}
    # A fresh reader that knows nothing of ntv_msgs: the definitions travel in the bag.
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == '/ntv/sim/truth':
                assert list(msg.body_names) == ['m_b1', 'm_b2']
            if conn.topic == '/ntv/imu/chassis' and counts[conn.topic] == 1:
                assert msg.linear_acceleration.z == pytest.approx(9.81, abs=0.2)
                assert msg.header.frame_id == 'imu_chassis'
    assert counts == d['messages']


def test_sim_bag_opens_with_foxglove_reader(sim_bag):
    from mcap_ros2.reader import read_ros2_messages
    bag, d = sim_bag
    mcap = next(bag.glob('*.mcap'))
    seen = {}
    for m in read_ros2_messages(str(mcap)):
        seen[m.channel.topic] = seen.get(m.channel.topic, 0) + 1
        if m.channel.topic == '/ntv/sim/truth' and seen[m.channel.topic] == 1:
            assert m.schema.name == 'ntv_msgs/msg/VehicleTruth'
            assert len(m.ros_msg.tire_normal_force) == 3
    assert seen == d['messages']


@pytest.mark.parametrize('args, word', [
    (['--scenario', 'moose'], 'scenario'),
    (['--speed', '-1'], 'speed'),
])
def test_sim_bad_arguments(ws_env, tmp_path, args, word):
    p = ntv(ws_env, 'sim', '--model', 'ipm', *args, '--out', tmp_path / 'b', check=False)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], p.stderr
    assert not (tmp_path / 'b').exists()


def _tables():
    from ntv_sim import vehicle
    return yaml.safe_load(vehicle.DEFAULT_FILE.read_text())


@pytest.mark.parametrize('edit, word', [
    (lambda d: d['bodies'][0].__setitem__('mass_kg', -73.7), 'mass_kg'),
    (lambda d: d['tires'][1].pop('stiffness_npm'), 'stiffness_npm'),
    (lambda d: d['sensors']['imu'].pop('gyro_bits'), 'sensors.imu.gyro_bits'),
    (lambda d: d.clear() or d.update(base='ipm', imus=[{'name': 'body', 'positon_m': [0, 0, 0]}]),
     'imus[body].positon_m'),
])
def test_sim_bad_vehicle_file(ws_env, tmp_path, edit, word):
    data = _tables()
    edit(data)
    f = tmp_path / 'bad.yaml'
    f.write_text(yaml.safe_dump(data))
    p = ntv(ws_env, 'sim', '--model', 'ipm', '--vehicle', f, '--duration', '1',
            '--out', tmp_path / 'b', check=False)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], p.stderr


def test_forces_json_against_truth(ws_env, sim_bag, tmp_path):
    bag, d = sim_bag
    out = tmp_path / 'forces.json'
    ntv(ws_env, 'forces', bag, '--json', out)
    f = json.loads(out.read_text())
    assert f['samples'] == d['messages']['/ntv/imu/chassis']
    assert set(f['rms_error_N']) == {'W1', 'W2', 'W3'}
    # 5 % of the weight per tire: the noise-free estimation error at 8 m/s is 0.5-2.4 %
    # of m g (notes/estimation.md); the sensor noise adds less than that again.
    weight = 269.71 * 9.81
    for tire, err in f['rms_error_N'].items():
        assert err['normal'] < 0.05 * weight, (tire, err)


def test_trike_elk_through_the_cli(ws_env, tmp_path):
    out = tmp_path / 'trike.json'
    # the paper's ELK at 60 km/h ends in the fall (T4): a run that rolls over exits 3
    # unless --allow-rollover, and says when
    ntv(ws_env, 'sim', '--model', 'trike', '--scenario', 'elk', '--speed', 60 / 3.6,
        '--allow-rollover', '--out', tmp_path / 'bag', '--json', out)
    d = json.loads(out.read_text())
    assert [(x['from'], x['to']) for x in d['transitions']][:3] == [
        ('T2', 'T3'), ('T3', 'T2'), ('T2', 'T1')]
    assert d['status'] == 'rolled_over' and d['transitions'][-1]['to'] == 'T4'
    assert d['status_t_s'] == pytest.approx(d['transitions'][-1]['t'], abs=0.011)
    assert set(d['max_abs_roll_rad']) == {'body'}
    assert '/ntv/imu/body' in d['messages'] and '/ntv/imu/chassis' not in d['messages']


def test_flue_steer_through_the_cli(ws_env, tmp_path):
    out = tmp_path / 'flue.json'
    ntv(ws_env, 'sim', '--model', 'flue', '--scenario', 'steer', '--speed', 5.0,
        '--out', tmp_path / 'bag', '--json', out)
    d = json.loads(out.read_text())
    # seed 002: 0.0819 rad at 5 m/s (the model's own check is in test_flue.py)
    assert d['max_abs_roll_rad']['body'] == pytest.approx(0.0819, rel=0.02)


def test_sim_with_the_tilt_controller_in_the_loop(ws_env, tmp_path):
    out = tmp_path / 'ctrl.json'
    ntv(ws_env, 'sim', '--model', 'ipm', '--tilt', 'controller', '--speed', 8.0,
        '--duration', 10, '--out', tmp_path / 'bag', '--json', out)
    d = json.loads(out.read_text())
    assert d['tilt'] == 'controller'
    assert d['messages']['/ntv/imu/chassis'] == 1001
    # the controller leans the body into the turns (seed 001 eq. 7), within the limiters
    assert 0.1 < d['max_abs_roll_rad']['m_b2'] < 0.4
