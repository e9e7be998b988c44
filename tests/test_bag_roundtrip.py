"""Bags on the live graph: sim_node -> ntv record -> ntv replay -> ntv record, and a bag
played into estimator_node (use_sim_time, /clock) against `ntv forces` on the same bag."""
from pathlib import Path
import signal
import subprocess
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
LIB = REPO / 'ros_ws' / 'install'


def exe(pkg, name):
    return str(LIB / pkg / 'lib' / pkg / name)


def stop(p, timeout=20):
    p.send_signal(signal.SIGINT)
    try:
        return p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        return p.communicate()


def record(ws_env, bag, topics):
    return subprocess.Popen(['ntv', 'record', '--out', str(bag), '--topics', *topics],
                            env=ws_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def messages(bag):
    from ntv_bag.reader import read_bag
    from ntv_bag.typestore import msg_to_dict
    out = {}
    for topic, _, _, msg in read_bag(bag):
        out.setdefault(topic, []).append(msg_to_dict(msg))
    return out


TOPICS = ['/ntv/imu/chassis', '/ntv/imu/body', '/ntv/tilt/potentiometer', '/ntv/steering',
          '/ntv/odom']


def test_live_record_then_replay_gives_the_same_messages(ws_env, tmp_path):
    first = tmp_path / 'live'
    rec = record(ws_env, first, TOPICS)
    try:                             # a failed run must not leave the recorder running
        time.sleep(2.0)
        sim = subprocess.run([exe('ntv_sim', 'sim_node'), '--ros-args', '-p',
                              'duration_s:=4.0', '-p', 'exit_at_end:=true', '-p',
                              'publish_truth:=false', '-p', 'wait_for_subscribers:=1'],
                             env=ws_env, capture_output=True, text=True, timeout=120)
        time.sleep(1.0)
    finally:
        stop(rec)
    assert sim.returncode == 0, sim.stderr[-1000:]
    live = messages(first)
    assert len(live['/ntv/imu/chassis']) == 401, {t: len(v) for t, v in live.items()}

    second = tmp_path / 'replayed'
    rec = record(ws_env, second, TOPICS)
    try:
        time.sleep(2.0)
        play = subprocess.run(['ntv', 'replay', str(first), '--wait-subscribers', '1',
                               '--delay', '0.5'], env=ws_env, capture_output=True, text=True,
                              timeout=120)
        time.sleep(1.0)
    finally:
        stop(rec)
    assert play.returncode == 0, play.stderr
    again = messages(second)
    assert {t: len(v) for t, v in again.items()} == {t: len(v) for t, v in live.items()}
    for topic in live:
        assert again[topic] == live[topic], topic


def test_bag_into_estimator_node_matches_ntv_forces(ws_env, tmp_path):
    bag = tmp_path / 'sim'
    subprocess.run(['ntv', 'sim', '--speed', '8.0', '--duration', '6', '--out', str(bag)],
                   env=ws_env, check=True, capture_output=True, timeout=300)
    est = subprocess.Popen([exe('ntv_estimation', 'estimator_node'), '--ros-args',
                            '-p', 'use_sim_time:=true'], env=ws_env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    out = tmp_path / 'forces_live'
    rec = record(ws_env, out, ['/ntv/ground_forces'])
    time.sleep(3.0)
    play = subprocess.run(['ntv', 'replay', str(bag), '--clock', '--topics', *TOPICS,
                           '--wait-subscribers', '1', '--delay', '1.0'],
                          env=ws_env, capture_output=True, text=True, timeout=120)
    assert play.returncode == 0, play.stderr
    time.sleep(1.5)
    stop(rec)
    stop(est)
    live = messages(out)['/ntv/ground_forces']
    # sensor QoS (best effort, depth 5) into the node: a loaded 2-core machine drops a few
    assert len(live) >= 0.95 * 601, len(live)

    from ntv_estimation import pipeline
    from ntv_ingest.recording import read_recording
    run = read_recording(bag)
    imus = {i.name: i for i in run.streams.imus}
    ref = pipeline.estimate_bag_arrays(run.streams.t, imus['chassis'], imus['body'],
                                       run.streams.tilt)
    t_ref = np.round(run.t0_ns * 1e-9 + ref.t, 6)
    index = {t: k for k, t in enumerate(t_ref)}
    worst = 0.0
    for m in live:
        t = round(m['header']['stamp']['sec'] + 1e-9 * m['header']['stamp']['nanosec'], 6)
        k = index[t]
        got = np.array([m['front']['z'], m['rear']['z'], m['left']['z'], m['right']['z']])
        worst = max(worst, np.abs(got - ref.force[k, :, 2]).max())
    # the node and `ntv forces` run the same filter over the same samples; a sample lost
    # on the way changes the node's filter state slightly afterwards, hence not exact
    assert worst < 1.0, worst


def test_replay_refuses_to_wait_for_a_topic_it_does_not_publish(ws_env):
    """--wait-for a topic the bag does not hold would wait its whole timeout for nothing
    (a misspelt name in a launch file): one line, exit 2, before anything is played."""
    play = subprocess.run(['ntv', 'replay', str(REPO / 'bags' / 'slalom' / '5.5_none'),
                           '--wait-for',
                           '/ntv/imu/bodyy', '--wait-timeout', '600'], env=ws_env,
                          capture_output=True, text=True, timeout=120)
    assert play.returncode == 2, play.stderr
    err = play.stderr.strip().splitlines()[-1]
    assert '/ntv/imu/bodyy' in err and '/ntv/imu/body,' in err and 'Traceback' not in play.stderr
