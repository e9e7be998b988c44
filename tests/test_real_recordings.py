"""Recordings as real loggers write them, through the verbs (issue 14: a test per condition).

A simulated slalom (``ntv sim``: 8 m/s, driver tilt, the test set's reference vehicle, a
rough road and strut friction, sensor noise, truth) is written again
as another program logs it, with rosbags' own reader and writer and nothing of the
project's bag code: wall-clock epoch stamps of 2023 with sub-microsecond grain, a rate off
nominal, sensors at other rates, host-stamp jitter, dropouts, an IMU clock offset,
renamed topics, NaN and zero-quaternion samples. ``ntv forces`` and ``ntv compare`` then
read each bag (with ``--remap`` where it needs it) and must give what they give on the
clean bag: every force RMS error against the truth, both roll errors (RMS and largest)
within 10 % (the issue's bound for the logger-form test set). The tests drive the ``ntv``
command line and rosbags only, so they run against older code as they are.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
import json
from pathlib import Path
import signal
import subprocess
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp
import yaml

REPO = Path(__file__).resolve().parents[1]
EFFECTS = REPO / 'bags' / 'reference_vehicle.yaml'
EPOCH_NS = 1_690_000_000_123_456_789            # 2023-07-22, epoch ns, sub-microsecond grain
CHASSIS, BODY = '/ntv/imu/chassis', '/ntv/imu/body'
POT, STEERING, ODOM, TRUTH = ('/ntv/tilt/potentiometer', '/ntv/steering', '/ntv/odom',
                              '/ntv/sim/truth')
TOLERANCE = 0.10
LOGGER_NAMES = {CHASSIS: '/imu/front/data', BODY: '/imu/rear/data', POT: '/tilt/joint_states',
                STEERING: '/steer/joint_states', ODOM: '/wheel/odom'}


def ntv(ws_env, *args, check=True):
    p = subprocess.run(['ntv', *map(str, args)], env=ws_env, capture_output=True, text=True,
                       timeout=600)
    if check and p.returncode != 0:
        raise AssertionError(f'ntv {" ".join(map(str, args))} exited {p.returncode}: '
                             f'{p.stderr[-2000:]}')
    return p


# ------------------------------------------------------------------ the logger

def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _set_stamp(msg, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)


@dataclass
class Logger:
    """How the other program samples, stamps and drops; every field per contract topic."""

    names: dict[str, str] = field(default_factory=dict)       # contract -> bag topic
    rate_hz: dict[str, float] = field(default_factory=dict)   # a sensor at another rate
    scale: float = 1.0                    # stamps = epoch + t x scale: a rate off nominal
    jitter_mean_ns: float = 0.0           # one-sided host stamping: 0.2 ms + Exp(mean)
    offset_ns: dict[str, int] = field(default_factory=dict)   # a sensor's clock offset
    drop: dict[str, tuple[float, float]] = field(default_factory=dict)  # (from s, for s)
    bad: dict[str, dict[int, str]] = field(default_factory=dict)   # index -> nan | zero_q
    seed: int = 1


def _resample(msgs: list, t_ns: np.ndarray, t_new_ns: np.ndarray) -> list:
    """The samples of an IMU or a JointState read at other times, as a sensor at another
    rate would give them: orientation by slerp, every other field by a cubic spline."""
    t, tn = t_ns * 1e-9, t_new_ns * 1e-9
    out = [copy.deepcopy(msgs[0]) for _ in tn]
    if hasattr(msgs[0], 'orientation'):
        q = Slerp(t, Rotation.from_quat([[m.orientation.x, m.orientation.y, m.orientation.z,
                                          m.orientation.w] for m in msgs]))(tn).as_quat()
        vec = {f: CubicSpline(t, [[getattr(m, f).x, getattr(m, f).y, getattr(m, f).z]
                                  for m in msgs])(tn)
               for f in ('angular_velocity', 'linear_acceleration')}
        for k, m in enumerate(out):
            m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = q[k]
            for f, v in vec.items():
                getattr(m, f).x, getattr(m, f).y, getattr(m, f).z = v[k]
    else:
        x = CubicSpline(t, [float(m.position[0]) for m in msgs])(tn)
        for k, m in enumerate(out):
            m.position = np.array([x[k]])
    return out


def _spoil(msg, how: str) -> None:
    if how == 'nan':
        if hasattr(msg, 'linear_acceleration'):
            msg.linear_acceleration.y = float('nan')
        else:
            msg.position = np.array([np.nan])
    elif how == 'zero_q':
        msg.orientation.x = msg.orientation.y = msg.orientation.z = msg.orientation.w = 0.0


def relog(src: Path, dst: Path, lg: Logger) -> Path:
    """``src`` (a sim bag, sim-time stamps) logged again as ``lg`` says."""
    rng = np.random.default_rng(lg.seed)
    with AnyReader([src], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        store = r.typestore
        topics: dict[str, tuple[str, list]] = {}
        for conn, _, data in r.messages():
            topics.setdefault(conn.topic, (conn.msgtype, []))[1].append(
                r.deserialize(data, conn.msgtype))
    records = []
    for topic, (msgtype, msgs) in topics.items():
        t_ns = np.array([_stamp(m) for m in msgs], dtype=np.int64)
        if topic in lg.rate_hz:
            new = np.arange(0, t_ns[-1] + 1, 1e9 / lg.rate_hz[topic])
            msgs, t_ns = _resample(msgs, t_ns, new), np.round(new).astype(np.int64)
        stamps = EPOCH_NS + np.round(t_ns * lg.scale).astype(np.int64)
        if topic != TRUTH and lg.jitter_mean_ns:
            jitter = 200_000 + rng.exponential(lg.jitter_mean_ns, t_ns.size)
            stamps = stamps + np.round(jitter).astype(np.int64)
            ramp = 1000 * np.arange(t_ns.size)      # a host stamps in arrival order
            stamps = np.maximum.accumulate(stamps + ramp) - ramp
        stamps = stamps + lg.offset_ns.get(topic, 0)
        keep = np.ones(t_ns.size, bool)
        if topic in lg.drop:
            a, length = lg.drop[topic]
            keep &= ~((t_ns >= a * 1e9) & (t_ns < (a + length) * 1e9 - 1))
        for i, how in lg.bad.get(topic, {}).items():
            _spoil(msgs[i], how)
        log = np.maximum.accumulate(stamps + 1_500_000) + np.arange(t_ns.size)
        name = lg.names.get(topic, topic)
        for i in np.flatnonzero(keep):
            _set_stamp(msgs[i], stamps[i])
            records.append((int(log[i]), name, msgtype, msgs[i]))
    records.sort(key=lambda x: x[0])
    with Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for log_ns, name, msgtype, msg in records:
            if name not in conns:
                conns[name] = w.add_connection(name, msgtype, typestore=store)
            w.write(conns[name], log_ns, store.serialize_cdr(msg, msgtype))
    return dst


# ------------------------------------------------------------------ the verbs

def verbs(ws_env, bag: Path, out: Path, *extra) -> tuple[dict, dict]:
    """``ntv forces`` and ``ntv compare`` JSON of a bag."""
    ntv(ws_env, 'forces', bag, '--json', out / 'forces.json', *extra)
    ntv(ws_env, 'compare', bag, '--json', out / 'compare.json', *extra)
    return (json.loads((out / 'forces.json').read_text()),
            json.loads((out / 'compare.json').read_text()))


def relative_changes(got: tuple[dict, dict], ref: tuple[dict, dict]) -> dict[str, float]:
    """Every force RMS error and roll error of ``got`` relative to ``ref``, minus 1."""
    out = {}
    for tire, axes in ref[0]['rms_error_N'].items():
        for axis, v in axes.items():
            out[f'{tire} {axis}'] = got[0]['rms_error_N'][tire][axis] / v - 1
    for key in ('rms_roll_rad', 'max_abs_roll_error_rad'):
        for body, v in ref[1][key].items():
            out[f'{key} {body}'] = got[1][key][body] / v - 1
    return out


def sim(ws_env, out: Path, *extra) -> Path:
    ntv(ws_env, 'sim', '--speed', '8.0', '--tilt', 'driver', '--duration', '8', '--seed', '11',
        '--effects', EFFECTS, '--out', out, *extra)
    return out


@pytest.fixture(scope='module')
def clean(ws_env, tmp_path_factory):
    d = tmp_path_factory.mktemp('clean')
    bag = sim(ws_env, d / 'bag')
    return bag, verbs(ws_env, bag, d)


CONDITIONS = {
    # wall-clock epoch stamps, the mean rate 100.0001 Hz (the recordings)
    'epoch_stamps': (Logger(scale=1 / 1.000001), []),
    # the logger's clock 2 % off the sensors' (98.04 Hz in its stamps)
    'rate_off_2_percent': (Logger(scale=1.02), []),
    # the 3DM-GX1 at 350 Hz (no whole divisor of the 1 ms model step)
    'imus_at_350_hz': (Logger(rate_hz={CHASSIS: 350.0, BODY: 350.0}), []),
    'sensors_at_76_hz': (Logger(rate_hz={CHASSIS: 76.0, BODY: 76.0, POT: 76.0,
                                         STEERING: 76.0}), []),
    # host stamping: 0.2 ms + Exp(0.8 ms) (p99 3.9 ms), in arrival order
    'host_stamp_jitter': (Logger(jitter_mean_ns=800_000.0), []),
    'dropout_short': (Logger(drop={CHASSIS: (3.0, 0.05), POT: (5.0, 0.03)}), []),
    # the body IMU on its own clock, 25 ms behind the chassis IMU's
    'imu_clock_offset': (Logger(offset_ns={BODY: 25_000_000}), []),
    'renamed_topics': (Logger(names=LOGGER_NAMES),
                       [a for c, n in LOGGER_NAMES.items() for a in ('--remap', f'{n}:={c}')]),
    'nan_samples': (Logger(bad={CHASSIS: {300: 'nan', 301: 'nan'}, BODY: {420: 'nan'},
                                POT: {500: 'nan'}}), []),
    'zero_quaternions': (Logger(bad={BODY: {200: 'zero_q', 201: 'zero_q', 650: 'zero_q'},
                                     CHASSIS: {410: 'zero_q'}}), []),
}


@pytest.mark.parametrize('condition', CONDITIONS)
def test_a_logger_condition_changes_no_result(ws_env, clean, tmp_path, condition):
    bag, ref = clean
    lg, extra = CONDITIONS[condition]
    got = verbs(ws_env, relog(bag, tmp_path / 'bag', lg), tmp_path, *extra)
    changes = relative_changes(got, ref)
    assert max(abs(c) for c in changes.values()) < TOLERANCE, changes


def test_a_long_dropout_is_one_line_naming_topic_and_time(ws_env, clean, tmp_path):
    bag = relog(clean[0], tmp_path / 'bag', Logger(drop={CHASSIS: (4.0, 0.3)}))
    for verb in ('forces', 'compare'):
        p = ntv(ws_env, verb, bag, check=False)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1, p.stderr
        assert CHASSIS in lines[0] and 'from t = 4.0' in lines[0], lines[0]


def test_the_clock_offset_is_found(ws_env, clean, tmp_path):
    # identifiable from the road's heave, which both IMUs see (on a flat road the slow yaw
    # rate alone gives a standard error of 5-7 ms: not identifiable, left uncorrected)
    bag = relog(clean[0], tmp_path / 'bag', Logger(offset_ns={BODY: 25_000_000}))
    ntv(ws_env, 'check', bag, '--json', tmp_path / 'check.json')
    found = json.loads((tmp_path / 'check.json').read_text())['imu_clock_offset_s']
    assert found == pytest.approx(0.025, abs=1e-3)


# ------------------------------------------------------------------ the vehicle file

OFF_CENTRE = {
    'base': 'ipm',
    'imus': [{'name': 'chassis', 'position_m': [-0.10, 0.05, 0.08],
              'orientation_xyzw': Rotation.from_euler(
                  'xyz', [1.0, -1.5, 2.0], degrees=True).as_quat().tolist()},
             {'name': 'body', 'position_m': [0.30, -0.05, 0.02],
              'orientation_xyzw': Rotation.from_euler(
                  'xyz', [-2.0, 3.0, -4.0], degrees=True).as_quat().tolist()}],
}


def test_an_imu_off_the_mass_centre_and_turned_needs_its_vehicle_file(ws_env, clean, tmp_path):
    # The same run with both IMUs off their reference points and turned (8-30 cm, 1-4
    # deg): with the vehicle file, forces and roll as accurate as on the paper's
    # vehicle; without it the roll errors are at least 1.5 times the clean ones (the
    # mounting's roll goes into the measured roll) and some force error 15 % larger.
    f = tmp_path / 'vehicle.yaml'
    f.write_text(yaml.safe_dump(OFF_CENTRE))
    bag = sim(ws_env, tmp_path / 'bag', '--vehicle', f)
    (tmp_path / 'with').mkdir()
    (tmp_path / 'without').mkdir()
    with_file = relative_changes(verbs(ws_env, bag, tmp_path / 'with', '--vehicle', f), clean[1])
    assert max(abs(c) for c in with_file.values()) < TOLERANCE, with_file
    without = relative_changes(verbs(ws_env, bag, tmp_path / 'without'), clean[1])
    assert min(without['rms_roll_rad m_b1'], without['rms_roll_rad m_b2']) > 0.5, without
    assert max(without.values()) > 0.15, without


# ------------------------------------------------------------------ replay

def test_replay_publishes_a_logger_bag_under_the_contract_names(ws_env, clean, tmp_path):
    bag = relog(clean[0], tmp_path / 'bag', Logger(names=LOGGER_NAMES))
    rec = subprocess.Popen(['ntv', 'record', '--out', str(tmp_path / 'rec'), '--topics',
                            CHASSIS, POT], env=ws_env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT)
    try:
        time.sleep(2.0)
        play = ntv(ws_env, 'replay', bag, '--rate', '4', '--wait-subscribers', '1',
                   '--remap', f'{LOGGER_NAMES[CHASSIS]}:={CHASSIS}',
                   '--remap', f'{LOGGER_NAMES[POT]}:={POT}')
        time.sleep(1.0)
    finally:
        rec.send_signal(signal.SIGINT)
        rec.communicate(timeout=30)
    counts = {t: v['message_count'] for t, v in
              ((x['topic_metadata']['name'], x) for x in yaml.safe_load(
                  (tmp_path / 'rec' / 'metadata.yaml').read_text())['rosbag2_bagfile_information'][
                  'topics_with_message_count'])}
    sent = json.loads(play.stdout.split('ntv replay: ', 1)[1])['messages']
    assert sent[LOGGER_NAMES[CHASSIS]] == 801
    # best effort into the recorder: a loaded machine may drop a few
    assert counts[CHASSIS] >= 0.95 * 801 and counts[POT] >= 0.95 * 801, counts
