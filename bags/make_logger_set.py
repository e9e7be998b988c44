#!/usr/bin/env python3
"""Rebuild the logger-form test set: slalom runs as real loggers give them.

Made by a path that shares nothing with the simulator's bag writer:

1. live: ``sim_node`` runs each slalom in real time on a private ROS domain and
   ``ntv record`` (the recorder node) records it over DDS. The sensors run 0.5 % slow
   (99.50 Hz instead of the vehicle file's nominal 100 Hz: a sample every 10.05 ms of sim
   time, 10 integration steps of 1.005 ms);
2. second pass (this file, rosbags' own reader and writer): every stamp moved to
   wall-clock epoch time of 2023, one-sided host-stamp jitter on the sensors, the body IMU
   on a clock 23.4 ms behind the chassis IMU's, one 50 ms dropout of the chassis IMU, the
   topics renamed as another program would name them, log times the recorder's real
   receive delays after the new stamps (in stamp order per topic: the logger writes a
   topic's samples as they come); /ntv/sim/truth kept (true times, no jitter) for scoring;
3. the clean equivalents: the same requests simulated offline (``ntv_sim.run``) and
   written by the simulator's bag writer with truth, contract names, sim-time stamps.

Why the rate error is the sensors' and not the second pass's: stamps stretched by 0.5 %
afterwards would make the bag's time run slower than its physics (a host clock 5000 ppm
off, where NTP keeps hosts within ppm), which the diagnosis reads as a sensor delay
(measured on these runs: -4.3 ms [-7.9, -0.7] against +0.6 ms [-2.3, 3.5] on the clean
bags); a sensor off its nominal rate, stamped in true time, is what loggers record.

The vehicle of every run is ``logger/vehicle.yaml``: both IMUs off their reference point
and turned, a calibrated potentiometer; the reference vehicle's effects
(``reference_vehicle.yaml``) make the gap. The live step depends on DDS timing, so a
rebuild is not byte for byte; the second pass is deterministic given the recording.

    source ros_ws/install/setup.bash && python3 bags/make_logger_set.py   # about 2 min
"""
import argparse
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.writer import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_typestore

HERE = Path(__file__).resolve().parent
OUT = HERE / 'logger'
VEHICLE = OUT / 'vehicle.yaml'
EFFECTS = HERE / 'reference_vehicle.yaml'
RUNS = ((4.7, 'driver'), (5.5, 'none'), (6.9, 'driver'), (8.0, 'driver'))
DURATION_S = 10.0
SENSOR_RATE_HZ = 100.0 / 1.005              # 0.5 % off the vehicle file's 100 Hz
SEED0 = 400
NAMES = {                                   # contract topic -> the logger's name
    '/ntv/imu/chassis': '/vehicle/imu_lower/data',
    '/ntv/imu/body': '/vehicle/imu_upper/data',
    '/ntv/tilt/potentiometer': '/vehicle/lean_pot',
    '/ntv/steering': '/vehicle/steering_angle',
    '/ntv/odom': '/vehicle/odom',
}
TRUTH = '/ntv/sim/truth'
EPOCH0_NS = 1_696_150_800_123_456_789       # 2023-10-01 09:00:00.123456789 UTC
RUN_SPACING_NS = 600_000_000_000            # each run 10 min after the one before
JITTER_FLOOR_NS, JITTER_MEAN_NS = 200_000, 800_000   # host stamping: 0.2 ms + Exp(0.8 ms)
BODY_CLOCK_OFFSET_NS = 23_400_000           # body IMU stamps trail the chassis IMU's
DROPOUT = ('/ntv/imu/chassis', 5.20, 5)     # topic, from t (s), samples (50 ms at 100 Hz)


def run_name(speed: float, tilt: str) -> str:
    return f'{speed:.1f}_{tilt}'


def _sim_node() -> str:
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix('ntv_sim')) / 'lib' / 'ntv_sim' / 'sim_node')


def live(raw: Path, speed: float, tilt: str, seed: int, env: dict[str, str]) -> None:
    """One slalom from a live sim_node, recorded over DDS by ``ntv record``."""
    topics = [*NAMES, TRUTH]
    rec = subprocess.Popen(['ntv', 'record', '--out', str(raw), '--topics', *topics], env=env,
                           stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT)
    try:
        time.sleep(2.0)                     # the recorder's subscriptions exist
        params = {'model': 'ipm', 'speed_mps': speed, 'tilt': tilt, 'duration_s': DURATION_S,
                  'seed': seed, 'noise': True, 'effects_file': str(EFFECTS),
                  'vehicle_file': str(VEHICLE), 'publish_truth': True, 'exit_at_end': True,
                  'wait_for_subscribers': 1, 'real_time_factor': 1.0,
                  'sample_rate_hz': SENSOR_RATE_HZ}
        args = [a for k, v in params.items()
                for a in ('-p', f'{k}:={str(v).lower() if isinstance(v, bool) else v}')]
        sim = subprocess.run([_sim_node(), '--ros-args', *args], env=env, capture_output=True,
                             stdin=subprocess.DEVNULL, text=True, timeout=120)
        if sim.returncode != 0:
            raise RuntimeError(f'sim_node exited {sim.returncode}: {sim.stderr[-1000:]}')
        time.sleep(1.0)
    finally:
        rec.send_signal(2)
        out = rec.communicate(timeout=30)[0].decode(errors='replace')
    if rec.returncode != 0:
        raise RuntimeError(f'ntv record exited {rec.returncode}: {out[-1000:]}')


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _set_stamp(msg, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)


def second_pass(raw: Path, out: Path, k: int) -> dict[str, object]:
    """The recording as a real logger gives it (see the module docstring)."""
    rng = np.random.default_rng(SEED0 + k)
    epoch = EPOCH0_NS + k * RUN_SPACING_NS
    with AnyReader([raw], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        store = reader.typestore
        by_topic: dict[str, list] = {}
        types = {}
        for conn, log_ns, data in reader.messages():
            by_topic.setdefault(conn.topic, []).append((log_ns, reader.deserialize(data,
                                                                                   conn.msgtype)))
            types[conn.topic] = conn.msgtype
    # the recorder's receive delay of each message, from its sim-time stamp
    sim0 = min(log - _stamp_ns(m) for msgs in by_topic.values() for log, m in msgs)
    records = []
    kept: dict[str, object] = {}
    delays = np.concatenate([[log - sim0 - _stamp_ns(m) for log, m in msgs]
                             for msgs in by_topic.values()])
    kept['receive delay p50/p99/max ms'] = '/'.join(
        f'{x * 1e-6:.2f}' for x in (*np.percentile(delays, [50, 99]), delays.max()))
    for topic, msgs in by_topic.items():
        t_ns = np.array([_stamp_ns(m) for _, m in msgs], dtype=np.int64)
        delay = np.array([log for log, _ in msgs], dtype=np.int64) - sim0 - t_ns
        stamps = epoch + t_ns
        if topic != TRUTH:
            jitter = JITTER_FLOOR_NS + rng.exponential(JITTER_MEAN_NS, t_ns.size)
            stamps = stamps + np.round(jitter).astype(np.int64)
            # a host stamps in arrival order: a sample never before the one ahead of it
            stamps = np.maximum.accumulate(stamps + 1000 * np.arange(t_ns.size)) \
                - 1000 * np.arange(t_ns.size)
        if topic == '/ntv/imu/body':
            stamps = stamps + BODY_CLOCK_OFFSET_NS
        keep = np.ones(t_ns.size, bool)
        if topic == DROPOUT[0]:
            first = int(np.searchsorted(t_ns, int(DROPOUT[1] * 1e9)))
            keep[first:first + DROPOUT[2]] = False
        name = NAMES.get(topic, topic)
        kept[name] = int(keep.sum())
        # written a real receive delay after the stamp, never before the topic's last
        log_new = np.maximum.accumulate(stamps + np.maximum(delay, 0) + 100_000)
        for i in np.flatnonzero(keep):
            _set_stamp(msgs[i][1], stamps[i])
            records.append((int(log_new[i] + i), name, types[topic], msgs[i][1]))
    records.sort(key=lambda r: r[0])
    w = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        conns = {}
        for _, name, msgtype, _msg in records:
            if name not in conns:
                conns[name] = w.add_connection(name, msgtype, typestore=store)
        for log_ns, name, msgtype, msg in records:
            w.write(conns[name], log_ns, store.serialize_cdr(msg, msgtype))
    return kept


def clean(out: Path, speed: float, tilt: str, seed: int) -> None:
    """The same run simulated offline, written by the simulator's bag writer with truth."""
    from ntv_sim import sim_bag
    from ntv_sim.run import RunRequest, simulate_run
    req = RunRequest(model='ipm', scenario='slalom', speed_mps=speed, tilt=tilt,
                     duration_s=DURATION_S, seed=seed, noise=True, effects_path=str(EFFECTS),
                     vehicle_path=str(VEHICLE), sample_rate_hz=SENSOR_RATE_HZ)
    sim_bag.write_run(out, simulate_run(req), truth=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--out', default=str(OUT), help='output directory')
    args = p.parse_args()
    out = Path(args.out)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(1 + os.getpid() % 101))
    env.pop('ROS_LOCALHOST_ONLY', None)
    with tempfile.TemporaryDirectory(prefix='ntv_logger_') as tmp:
        for k, (speed, tilt) in enumerate(RUNS):
            name = run_name(speed, tilt)
            raw = Path(tmp) / name
            live(raw, speed, tilt, SEED0 + k, env)
            for d in (out / name, out / 'clean' / name):
                if d.exists():
                    shutil.rmtree(d)
            kept = second_pass(raw, out / name, k)
            clean(out / 'clean' / name, speed, tilt, SEED0 + k)
            print(f'{out / name}: ' + ', '.join(f'{t} {n}' for t, n in kept.items()),
                  file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
