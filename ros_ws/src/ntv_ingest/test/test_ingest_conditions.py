"""One test per condition a real logger produces, on bags written by a synthetic logger
(conftest.py: rosbags' own Writer, known signals): what ``read_recording`` makes of it,
against the known truth."""
import dataclasses

import numpy as np
import pytest

from ntv_estimation import pipeline
from ntv_ingest import topics
from ntv_ingest.errors import DropoutError, TopicError
from ntv_ingest.options import make_options
from ntv_ingest.recording import read_recording
from ntv_sim import ipm_sim

GRIDDED = (topics.CHASSIS, topics.BODY, topics.POT, topics.STEERING)


def rates(hz: float) -> dict[str, float]:
    return {**dict.fromkeys(GRIDDED, hz), topics.ODOM: 50.0}


def max_error(synth, rec, where=None) -> float:
    return max(max(synth.rel_errors(rec, t, where).values()) for t in GRIDDED)


def test_epoch_stamps_make_a_grid_the_model_accepts(logger_bag, synth):
    # 2023 epoch stamps, sub-microsecond grain, 100.0001 Hz: today's float64 seconds
    # give "the sample period 1/100.00009536752259 Hz must be a whole number of steps".
    rec = read_recording(logger_bag())
    t = rec.streams.t
    assert t[0] == 0.0 and np.all(np.diff(t) == pytest.approx(0.01, abs=1e-12))
    cfg = ipm_sim.RunConfig(6.0, 'driver', duration_s=float(t[-1]),
                            sample_rate_hz=1.0 / float(t[1] - t[0]))
    # the nominal step fits the conditioned 100 Hz grid (10 steps when it was 1 ms)
    assert cfg.dt_s == pytest.approx(ipm_sim.DT_S, rel=1e-9)
    assert abs(rec.t0_ns - synth.START_NS) < 1000              # integer ns, not float s
    rep = rec.report.topics[topics.CHASSIS]
    assert rep.rate_hz == pytest.approx(100.0001, rel=1e-8)
    assert rep.jitter_p99_s < 1e-8 and not rep.gaps and not rep.rejected
    assert max_error(synth, rec) < 1e-6


@pytest.mark.parametrize('hz', [98.0, 102.0])
def test_rate_off_nominal_by_2_percent(logger_bag, synth, hz):
    rec = read_recording(logger_bag(rate_hz=rates(hz)))
    for t in GRIDDED:
        assert rec.report.topics[t].rate_hz == pytest.approx(hz, rel=1e-7)
        how = 'interpolated' if hz < 100 else 'anti-aliased and decimated'
        assert rec.report.topics[t].resampling == f'{how} from {hz:.7g} Hz'
    assert rec.streams.t.size == 1001                    # 10 s at 100 Hz, start and end in
    assert max_error(synth, rec) < 3e-5


@pytest.mark.parametrize('hz, how, bound', [
    (350.0, 'anti-aliased and decimated', 3e-5),
    (76.0, 'interpolated', 3e-5),
    (100.3, 'anti-aliased and decimated', 1e-5)])
def test_sensor_rate_no_divisor_of_the_step(logger_bag, synth, hz, how, bound):
    rec = read_recording(logger_bag(rate_hz=rates(hz)))
    assert rec.report.topics[topics.CHASSIS].resampling == f'{how} from {hz:.7g} Hz'
    assert np.diff(rec.streams.t) == pytest.approx(0.01, abs=1e-12)
    assert max_error(synth, rec) < bound


def test_host_stamp_jitter_is_removed(logger_bag, synth):
    rng_sigma_ns = 1.2e6                                 # p99 of |jitter| about 3 ms
    rec = read_recording(logger_bag(jitter=lambda r, n: r.normal(0, rng_sigma_ns, n)))
    rep = rec.report.topics[topics.CHASSIS]
    assert 2.5e-3 < rep.jitter_p99_s < 3.5e-3
    assert 0.6e-3 < rep.jitter_p50_s < 1.0e-3
    err = max_error(synth, rec)
    # the same signal read at the jittered stamps, as the stamps' own times
    t = np.arange(1001) / 100.0001
    stamped = t + np.random.default_rng(1).normal(0, rng_sigma_ns * 1e-9, t.size)
    tr, at = synth.truth(topics.CHASSIS, t)['wz'], synth.truth(topics.CHASSIS, stamped)['wz']
    raw = np.sqrt(np.mean((tr - at) ** 2)) / np.std(tr)
    assert err < 1e-3 and err < raw / 5


@pytest.mark.parametrize('header_stamps', [True, False])
def test_header_stamps_differ_from_log_time(logger_bag, synth, header_stamps):
    delay_ns = 2_345_678                                 # logged 2.3 ms after the stamp
    rec = read_recording(logger_bag(header_stamps=header_stamps, log_delay_ns=delay_ns))
    rep = rec.report.topics[topics.CHASSIS]
    if header_stamps:
        assert rep.stamp_source == 'header'
        assert rep.stamp_minus_log_time_s == pytest.approx(-delay_ns * 1e-9, abs=1e-9)
        assert abs(rec.t0_ns - synth.START_NS) < 1000
    else:
        assert rep.stamp_source == 'log_time' and rep.stamp_minus_log_time_s is None
        assert abs(rec.t0_ns - synth.START_NS - delay_ns) < 1000
        rec = dataclasses.replace(rec, t0_ns=rec.t0_ns - delay_ns)   # the samples' true time
    assert max_error(synth, rec) < 1e-6


def test_short_dropouts_are_bridged_and_counted(logger_bag, synth):
    rec = read_recording(logger_bag(drop_s={topics.CHASSIS: [(3.0, 0.05)],
                                            topics.POT: [(5.0, 0.1)]}))
    (g,) = rec.report.topics[topics.CHASSIS].gaps
    first_missing = np.ceil(3.0 * 100.0001) / 100.0001
    assert (g.samples, g.t_s, g.length_s) == (5, pytest.approx(first_missing, abs=1e-6),
                                              pytest.approx(0.05, rel=1e-4))
    assert rec.report.topics[topics.POT].gaps[0].samples == 10
    t = rec.streams.t
    away = (np.abs(t - 3.025) > 0.1) & (np.abs(t - 5.05) > 0.1)
    # the rest of the run untouched: the band-limited kernel spreads what the bridge got
    # wrong by its tails only (measured 1.7e-5; a cubic spline, local, gave < 1e-6)
    assert max_error(synth, rec, away) < 3e-5
    near = np.abs(t - 3.025) < 0.05
    assert synth.rel_errors(rec, topics.CHASSIS, near)['fy'] < 0.05


def test_long_dropout_is_a_one_line_error_naming_topic_and_time(logger_bag):
    bag = logger_bag(drop_s={topics.BODY: [(4.0, 0.5)]})
    # the first missing sample is 401 (4.00999 s), stamped 1690000000.123456789 + 4.00999 s
    with pytest.raises(DropoutError, match=r'/ntv/imu/body: no sample for 0\.500 s from '
                                           r't = 4\.010 s \(stamp 1690000004\.13345'):
        read_recording(bag)
    # a consumer that does not need the body IMU still reads the rest
    rec = read_recording(bag, require=(topics.CHASSIS, topics.POT))
    assert [i.name for i in rec.streams.imus] == ['chassis']
    assert 'no sample for 0.500 s' in rec.report.dropped[topics.BODY]


@pytest.mark.parametrize('offset_ms', [23.7, -12.0])
def test_imu_clock_offset_is_estimated_and_corrected(logger_bag, synth, offset_ms):
    rec = read_recording(logger_bag(clock_offset_ns={topics.BODY: int(offset_ms * 1e6)}))
    o = rec.report.imu_clock_offset
    assert o.identifiable and o.corrected
    assert o.offset_s == pytest.approx(offset_ms * 1e-3, abs=1e-3)
    assert o.stderr_s < 1e-3
    assert max(synth.rel_errors(rec, topics.BODY).values()) < 5e-3


def test_no_clock_offset_is_left_alone(logger_bag):
    o = read_recording(logger_bag()).report.imu_clock_offset
    assert o.identifiable and not o.corrected and abs(o.offset_s) < 1e-3


def test_renamed_topics_and_a_joint_state_of_several_joints(logger_bag, synth, tmp_path):
    names = {topics.CHASSIS: '/imu/front', topics.BODY: '/imu/rear',
             topics.POT: '/tilt/joint_states'}
    bag = logger_bag(names=names, joints={topics.POT: ['lean_left', 'tilt_pot', 'wheel']},
                     joint_index={topics.POT: 1}, storage='sqlite3')
    with pytest.raises(TopicError, match='no /ntv/imu/chassis; the bag has sensor_msgs/msg/'
                                         'Imu on /imu/front, /imu/rear'):
        read_recording(bag)
    mapfile = tmp_path / 'map.yaml'
    mapfile.write_text('remap:\n  /imu/front: /ntv/imu/chassis\n  /imu/rear: /ntv/imu/body\n')
    remap = ['/tilt/joint_states:=/ntv/tilt/potentiometer']
    with pytest.raises(TopicError, match='holds joints lean_left, tilt_pot, wheel: name the '
                                         'one to read with --tilt-joint'):
        read_recording(bag, make_options(remap, mapfile))
    rec = read_recording(bag, make_options(remap, mapfile, tilt_joint='tilt_pot'))
    assert rec.report.topics[topics.POT].source == '/tilt/joint_states'
    assert max_error(synth, rec) < 1e-6


def test_nan_samples_are_rejected_and_never_poison_the_run(logger_bag, synth):
    bad = {topics.CHASSIS: {300: 'nan', 301: 'nan', 640: 'nan'}, topics.POT: {500: 'nan'}}
    rec = read_recording(logger_bag(bad=bad))
    assert rec.report.topics[topics.CHASSIS].rejected == {'non_finite': 3}
    assert rec.report.topics[topics.POT].rejected == {'non_finite': 1}
    assert [g.samples for g in rec.report.topics[topics.CHASSIS].gaps] == [2, 1]
    t = rec.streams.t
    away = (np.abs(t - 3.0) > 0.1) & (np.abs(t - 6.4) > 0.1) & (np.abs(t - 5.0) > 0.1)
    assert max_error(synth, rec, away) < 3e-5           # as for the dropouts above
    # the paper-method estimate (3 Hz low-pass) stays finite to the end of the run
    imus = {i.name: np.hstack([i.orientation, i.angular_velocity, i.linear_acceleration])
            for i in rec.streams.imus}
    est = pipeline.estimate_bag_arrays(t, imus['chassis'], imus['body'], rec.streams.tilt,
                                       method='paper')
    assert np.all(np.isfinite(est.force))


def test_zero_and_non_unit_quaternions_are_rejected(logger_bag, synth):
    bad = {topics.BODY: {100: 'zero_q', 101: 'zero_q', 700: 'zero_q'}}
    rec = read_recording(logger_bag(bad=bad))
    assert rec.report.topics[topics.BODY].rejected == {'bad_quaternion': 3}
    body = {i.name: i for i in rec.streams.imus}['body']
    assert np.linalg.norm(body.orientation, axis=1) == pytest.approx(1.0, abs=1e-12)
    assert synth.rel_errors(rec, topics.BODY)['roll'] < 1e-3


def test_out_of_order_and_duplicated_stamps_cost_one_sample_each(logger_bag, synth):
    bad = {topics.CHASSIS: {200: 'dup', 400: 'future'}}
    rec = read_recording(logger_bag(bad=bad))
    rep = rec.report.topics[topics.CHASSIS]
    assert rep.rejected == {'duplicate_stamp': 1, 'stamp_out_of_order': 1}
    assert rep.count == 1002 and rep.kept == 1000
    assert max_error(synth, rec, np.abs(rec.streams.t - 4.0) > 0.1) < 3e-5   # as above
