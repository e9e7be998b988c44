"""The shipped slalom test set: complete, only measured topics, readable, reproducible."""
from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
SET = REPO / 'bags' / 'slalom'
NAMES = [f'{v:.1f}_{t}' for v in (4.7, 5.5, 6.9, 8.0) for t in ('none', 'driver')]
MEASURED = {'/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer', '/ntv/steering',
            '/ntv/odom'}


def test_set_is_complete_and_small():
    assert sorted(p.name for p in SET.iterdir()) == sorted(NAMES)
    size = sum(f.stat().st_size for f in SET.rglob('*') if f.is_file())
    assert size < 4e6, f'{size / 1e6:.1f} MB'


@pytest.mark.parametrize('name', NAMES)
def test_bag_holds_only_measured_topics(name):
    from rosbags.highlevel import AnyReader
    with AnyReader([SET / name]) as reader:
        topics = {c.topic for c in reader.connections}
        assert topics == MEASURED
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts['/ntv/imu/chassis'] == counts['/ntv/imu/body'] == 1001


def test_opens_with_foxglove_reader():
    from mcap_ros2.reader import read_ros2_messages
    mcap = SET / '8.0_driver' / '8.0_driver.mcap'
    topics = {m.channel.topic for m in read_ros2_messages(str(mcap))}
    assert topics == MEASURED


def test_rebuild_is_byte_for_byte(ws_env, tmp_path):
    name = '6.9_driver'
    subprocess.run([sys.executable, str(REPO / 'bags' / 'make_test_set.py'), '--out',
                    str(tmp_path), '--only', name], env=ws_env, check=True,
                   capture_output=True, timeout=300)
    for f in (SET / name).iterdir():
        assert (tmp_path / name / f.name).read_bytes() == f.read_bytes(), f.name
