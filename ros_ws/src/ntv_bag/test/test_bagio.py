"""The bag layer: round trips of every contract type, outside readers, damaged bags.

No ROS graph here: the writer and reader are plain Python. The outside readers (rosbags'
AnyReader with only the definitions stored in the bag, Foxglove's mcap_ros2) are the
proof that the custom ntv_msgs definitions travel inside the bag.
"""
from pathlib import Path
import warnings

import pytest

from ntv_bag.errors import BagReadError, BagRecoveredWarning, BagWriteError
from ntv_bag.qos import default_qos_kind
from ntv_bag.reader import bag_info, load_topics, read_bag
from ntv_bag.recovery import STORAGES
from ntv_bag.typestore import make, msg_to_dict
from ntv_bag.writer import BagWriter


def sample_messages(i: int) -> dict[str, tuple[str, object]]:
    """One message per contract topic, every field group non-default, varying with i."""
    stamp = {'sec': 100 + i, 'nanosec': 1000 * i}
    m = make
    imu = m('sensor_msgs/msg/Imu', header={'stamp': stamp, 'frame_id': 'imu_chassis'},
            orientation={'x': 0.01 * i, 'w': 1.0},
            orientation_covariance=[0.1 * k for k in range(9)],
            angular_velocity={'x': 0.5, 'y': -0.25, 'z': i},
            linear_acceleration={'x': 0.1, 'y': -0.2, 'z': 9.81 + i})
    pot = m('sensor_msgs/msg/JointState', header={'stamp': stamp},
            name=['tilt_joint'], position=[0.001 * i], velocity=[0.5], effort=[])
    odom = m('nav_msgs/msg/Odometry', header={'stamp': stamp, 'frame_id': 'odom'},
             child_frame_id='base_link',
             pose={'pose': {'position': {'x': 0.1 * i}}, 'covariance': [1.0] * 36},
             twist={'twist': {'linear': {'x': 5.0}}})
    diag = m('diagnostic_msgs/msg/DiagnosticArray', header={'stamp': stamp}, status=[
        {'level': 1, 'name': 'estimator', 'message': f'stale {i}', 'hardware_id': 'hw',
         'values': [{'key': 'rejected', 'value': str(i)}]}])
    forces = m('ntv_msgs/msg/GroundForces', header={'stamp': stamp},
               front={'x': 1.0, 'y': 2.0, 'z': 300.0 + i}, left={'z': 250.0},
               f1=1.5, heave=-0.001, front_contact=True, right_contact=True,
               acceleration={'y': 2.0}, theta_d=0.1, method='paper', status=1)
    truth = m('ntv_msgs/msg/VehicleTruth', header={'stamp': stamp, 'frame_id': 'road'},
              model='ipm', body_names=['m_b1', 'm_b2'], body_roll=[0.01 * i, -0.02],
              body_roll_rate=[0.1, 0.2], theta_d=0.05, tire_names=['W1', 'W2', 'W3'],
              tire_normal_force=[400.0, 300.0, 200.0], tire_lateral_force=[1.0, -2.0, 3.0],
              tire_contact=[True, False, True], tilt_torque=12.5,
              j2_reaction={'y': 3.0, 'z': 4.0}, max_constraint_violation=1e-9)
    cmd = m('ntv_msgs/msg/TiltCommand', header={'stamp': stamp}, theta_d_target=0.2,
            theta_d_measured=0.19, torque=-3.5, law='steering', mode=1)
    return {
        '/ntv/imu/chassis': ('sensor_msgs/msg/Imu', imu),
        '/ntv/tilt/potentiometer': ('sensor_msgs/msg/JointState', pot),
        '/ntv/odom': ('nav_msgs/msg/Odometry', odom),
        '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', diag),
        '/ntv/ground_forces': ('ntv_msgs/msg/GroundForces', forces),
        '/ntv/sim/truth': ('ntv_msgs/msg/VehicleTruth', truth),
        '/ntv/tilt/command': ('ntv_msgs/msg/TiltCommand', cmd),
    }


def write_sample_bag(path: Path, storage: str, n: int = 5, **kwargs) -> list:
    """Write n rounds of sample_messages; return [(topic, type, t_ns, dict)] written."""
    written = []
    with BagWriter(path, storage, **kwargs) as bag:
        for topic, (msgtype, _msg) in sample_messages(0).items():
            bag.add_topic(topic, msgtype, qos=default_qos_kind(topic))
        for i in range(n):
            for k, (topic, (msgtype, msg)) in enumerate(sample_messages(i).items()):
                t_ns = 1_000_000_000 + i * 10_000_000 + k
                bag.write(topic, t_ns, msg)
                written.append((topic, msgtype, t_ns, msg_to_dict(msg)))
    return written


@pytest.mark.parametrize('storage', STORAGES)
def test_round_trip_every_contract_type(tmp_path, storage):
    written = write_sample_bag(tmp_path / 'bag', storage)
    read = [(t, ty, ts, msg_to_dict(m)) for t, ty, ts, m in read_bag(tmp_path / 'bag')]
    assert read == written
    info = bag_info(tmp_path / 'bag')
    assert info['storage'] == storage and info['damage'] is None
    counts = {t: v['count'] for t, v in info['topics'].items()}
    assert counts == dict.fromkeys(sample_messages(0), 5)
    # QoS travels with the topic: sensor topics best effort, the others reliable.
    assert info['topics']['/ntv/imu/chassis']['qos'][0].reliability.name == 'BEST_EFFORT'
    assert info['topics']['/ntv/odom']['qos'][0].reliability.name == 'RELIABLE'
    grouped = load_topics(tmp_path / 'bag', topics=['/ntv/sim/truth'])
    assert list(grouped) == ['/ntv/sim/truth'] and len(grouped['/ntv/sim/truth']) == 5
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file()


@pytest.mark.parametrize('storage', STORAGES)
def test_rosbags_anyreader_decodes_with_bag_definitions_only(tmp_path, storage):
    from rosbags.highlevel import AnyReader
    written = write_sample_bag(tmp_path / 'bag', storage, n=2)
    # No default_typestore: AnyReader must build the ntv_msgs types from the bag itself.
    with AnyReader([tmp_path / 'bag']) as reader:
        got = [(c.topic, c.msgtype, t, msg_to_dict(reader.deserialize(raw, c.msgtype)))
               for c, t, raw in reader.messages()]
    assert sorted(got, key=lambda x: x[2]) == written


@pytest.mark.filterwarnings('ignore::DeprecationWarning')  # mcap_ros2.reader's own notice
def test_foxglove_mcap_ros2_reader_decodes_custom_types(tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    write_sample_bag(tmp_path / 'bag', 'mcap', n=3)
    seen = {}
    for m in read_ros2_messages(str(tmp_path / 'bag' / 'bag.mcap')):
        seen.setdefault(m.channel.topic, []).append(m.ros_msg)
    assert {t: len(v) for t, v in seen.items()} == dict.fromkeys(sample_messages(0), 3)
    truth = seen['/ntv/sim/truth'][2]
    assert list(truth.body_names) == ['m_b1', 'm_b2'] and truth.body_roll[0] == pytest.approx(0.02)
    assert list(truth.tire_contact) == [True, False, True]
    forces = seen['/ntv/ground_forces'][1]
    assert forces.front.z == 301.0 and forces.method == 'paper' and forces.status == 1
    assert seen['/ntv/tilt/command'][0].law == 'steering'


def _many_chunk_bag(path: Path) -> list:
    """An MCAP bag of 40 rounds in many small chunks (about one round per chunk)."""
    return write_sample_bag(path, 'mcap', n=40, chunk_bytes=2048)


def test_truncated_mcap_recovers_complete_chunks(tmp_path):
    written = _many_chunk_bag(tmp_path / 'bag')
    mcap = tmp_path / 'bag' / 'bag.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])  # cuts a chunk (or its index) in the middle
    with pytest.raises(BagReadError, match=r'truncated') as err:
        list(read_bag(tmp_path / 'bag', recover=False))
    n = err.value.recovered
    assert 0 < n < len(written), f'recovered {n} of {len(written)}'
    assert f'{n} complete messages' in str(err.value)
    with pytest.warns(BagRecoveredWarning, match=f'recovered the {n} complete messages'):
        got = [(t, ty, ts, msg_to_dict(m)) for t, ty, ts, m in read_bag(tmp_path / 'bag')]
    # The recovered part is exactly the head of what was written, nothing altered.
    assert got == written[:n]
    # Half the file holds about half the messages; small chunks lose little.
    assert n >= 0.4 * len(written)


def test_corrupt_chunk_is_detected_by_crc(tmp_path):
    written = _many_chunk_bag(tmp_path / 'bag')
    mcap = tmp_path / 'bag' / 'bag.mcap'
    data = bytearray(mcap.read_bytes())
    # Flip one byte inside a message payload of a chunk in the middle of the file: the
    # structure stays valid, only the chunk CRC can tell.
    pos = data.index(b'stale 20')
    data[pos + 6] ^= 0x01
    mcap.write_bytes(bytes(data))
    with pytest.warns(BagRecoveredWarning, match='CRC mismatch'):
        got = [(t, ty, ts, msg_to_dict(m)) for t, ty, ts, m in read_bag(tmp_path / 'bag')]
    # Everything before the damaged chunk, unaltered; the damaged round is not in it.
    assert 0 < len(got) < len(written) and got == written[:len(got)]
    assert all(d['status'][0]['message'] != 'stale 20' for t, _, _, d in got if t == '/diagnostics')


@pytest.mark.parametrize('storage', STORAGES)
def test_killed_writer_keeps_what_was_flushed(tmp_path, storage):
    """A writer that is never closed (as after SIGKILL) leaves every flushed message."""
    bag = BagWriter(tmp_path / 'bag', storage).open()
    bag.add_topic('/ntv/imu/chassis', 'sensor_msgs/msg/Imu', 'sensor')
    imu = sample_messages(0)['/ntv/imu/chassis'][1]
    for i in range(30):
        bag.write('/ntv/imu/chassis', i, imu)
    bag.flush()
    for i in range(30, 35):  # in the pending chunk / open transaction only
        bag.write('/ntv/imu/chassis', i, imu)
    if storage == 'mcap':
        bag._writer.storage.bio.flush()  # as the OS would keep a killed process's writes
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagRecoveredWarning)
        got = list(read_bag(tmp_path / 'bag'))
    assert [t for _, _, t, _ in got] == list(range(30))
    # Also without metadata.yaml (a recorder killed before writing it): reindexed.
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', BagRecoveredWarning)
        info = bag_info(tmp_path / 'bag')
    assert info['reindexed'] and info['topics']['/ntv/imu/chassis']['count'] == 30


def test_missing_metadata_reindexes_intact_bag(tmp_path):
    written = write_sample_bag(tmp_path / 'bag', 'mcap', n=3)
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    got = [(t, ty, ts, msg_to_dict(m)) for t, ty, ts, m in read_bag(tmp_path / 'bag')]
    assert got == written and bag_info(tmp_path / 'bag')['reindexed']


def test_not_a_bag_gives_clear_errors(tmp_path):
    with pytest.raises(BagReadError, match='no such path'):
        bag_info(tmp_path / 'nothing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagReadError, match=r'expected metadata.yaml and a .mcap or .db3'):
        list(read_bag(tmp_path / 'empty'))
    (tmp_path / 'text.mcap').write_text('hello, not a bag\n')
    with pytest.raises(BagReadError, match='expected a rosbag2 bag directory or an MCAP'):
        list(read_bag(tmp_path / 'text.mcap'))
    (tmp_path / 'd').mkdir()
    (tmp_path / 'd' / 'd.mcap').write_bytes(b'\x89MCAP0\r\n' + b'\x01')
    with pytest.raises(BagReadError, match='damaged bag.*0 complete messages'):
        list(read_bag(tmp_path / 'd'))
    # A BagReadError is a ValueError, which the ntv CLI turns into exit status 2.
    assert issubclass(BagReadError, ValueError)


def test_writer_checks(tmp_path):
    with pytest.raises(BagWriteError, match='unknown storage'):
        BagWriter(tmp_path / 'x', 'rosbag1')
    bag = BagWriter(tmp_path / 'b').open()
    bag.add_topic('/ntv/odom', 'nav_msgs/msg/Odometry')
    bag.write('/ntv/odom', 1, make('nav_msgs/msg/Odometry'))
    with pytest.raises(BagWriteError, match='expected counts differ'):
        bag.close(expected={'/ntv/odom': 2})
    with pytest.raises(BagWriteError, match='exists already'):
        BagWriter(tmp_path / 'b')
    with pytest.raises(ValueError, match='has no field'):
        make('sensor_msgs/msg/Imu', accel=1.0)
    with pytest.raises(BagReadError, match='expected topic'):
        list(read_bag(tmp_path / 'b', topics=['/nope']))
