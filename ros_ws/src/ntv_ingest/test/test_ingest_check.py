"""``ntv check``: the CONTRACT.md JSON keys, exit 0 on a usable recording, and on one that
a verb cannot use, exit 2 with the one reason."""
import json

import pytest

from ntv_ingest import topics
from ntv_tools import cli

TOPIC_KEYS = {'count', 'rate_hz', 'jitter_p50_s', 'jitter_p99_s', 'gaps', 'non_finite',
              'stamp_minus_log_time_s'}


def run_check(bag, tmp_path, *extra):
    out = tmp_path / 'check.json'
    code = cli.main(['check', str(bag), '--json', str(out), *extra])
    return code, json.loads(out.read_text())


def test_a_logger_bag_is_usable_by_every_verb(logger_bag, tmp_path, capsys):
    bag = logger_bag(bad={topics.CHASSIS: {250: 'nan'}},
                     clock_offset_ns={topics.BODY: 15_000_000},
                     drop_s={topics.POT: [(6.0, 0.04)]})
    code, out = run_check(bag, tmp_path)
    assert code == 0
    assert out['usable'] == {'forces': True, 'compare': True, 'gap': True}
    assert out['reasons'] == {}
    assert set(out['topics']) == set(topics.MEASURED)
    for rep in out['topics'].values():
        assert TOPIC_KEYS <= set(rep)
        assert all(set(g) >= {'t_s', 'length_s'} for g in rep['gaps'])
    chassis = out['topics'][topics.CHASSIS]
    assert chassis['non_finite'] == 1 and chassis['count'] == 1001
    assert chassis['rate_hz'] == pytest.approx(100.0001, rel=1e-7)
    assert chassis['stamp_minus_log_time_s'] == pytest.approx(-2.345678e-3, abs=1e-9)
    (gap,) = out['topics'][topics.POT]['gaps']
    assert gap['t_s'] == pytest.approx(6.0, abs=0.011) and gap['length_s'] == pytest.approx(0.04)
    assert out['imu_clock_offset_s'] == pytest.approx(0.015, abs=1e-3)
    text = capsys.readouterr().out
    assert 'gap      usable' in text and 'non_finite 1' in text


@pytest.mark.parametrize('logger, extra, usable, reason', [
    ({'skip': (topics.STEERING,)}, [], {'forces': True, 'compare': True, 'gap': False},
     'no /ntv/steering'),
    ({'skip': (topics.ODOM,)}, [], {'forces': True, 'compare': False, 'gap': False},
     'no /ntv/odom'),
    ({'names': {topics.CHASSIS: '/imu/front', topics.BODY: '/imu/rear'}}, [],
     {'forces': False, 'compare': False, 'gap': False},
     'no /ntv/imu/chassis; the bag has sensor_msgs/msg/Imu on /imu/front, /imu/rear '
     '(read one with --remap FROM:=/ntv/imu/chassis)'),
    ({'names': {topics.CHASSIS: '/imu/front'}}, ['--remap', '/imu/fornt:=/ntv/imu/chassis'],
     {'forces': False, 'compare': False, 'gap': False},
     'no /imu/fornt (read as /ntv/imu/chassis); the bag has sensor_msgs/msg/Imu on /imu/front'),
    ({'duration_s': 1.5}, [], {'forces': True, 'compare': False, 'gap': False},
     'too short: 1.49 s of data on every sensor, compare needs at least 2 s'),
    ({'rate_hz': {**dict.fromkeys(topics.GRIDDED, 100.0), topics.POT: 10.0,
                  topics.ODOM: 50.0}}, [], {'forces': False, 'compare': False, 'gap': False},
     '/ntv/tilt/potentiometer: 10.0 Hz is too low for the 3 Hz low-pass (needs at least '
     '12 Hz)'),
    ({'rate_hz': {**dict.fromkeys(topics.GRIDDED, 20.0), topics.ODOM: 50.0}}, [],
     {'forces': True, 'compare': True, 'gap': False},
     '/ntv/imu/chassis: 20.0 Hz is too low for the 8 Hz input filter and the 2-8 Hz band'),
    ({'drop_s': {topics.BODY: [(4.0, 0.5)]}}, [],
     {'forces': False, 'compare': False, 'gap': False},
     '/ntv/imu/body: no sample for 0.500 s from t = 4.010 s'),
    ({'bad': {topics.CHASSIS: dict.fromkeys(range(1001), 'zero_q')}}, [],
     {'forces': False, 'compare': False, 'gap': False},
     '/ntv/imu/chassis: 0 valid samples of 1001; rejected bad_quaternion 1001'),
])
def test_an_unusable_bag_names_the_reason_and_exits_2(logger_bag, tmp_path, capsys, logger,
                                                      extra, usable, reason):
    # ``reason``: that of the first verb the bag is no use to
    code, out = run_check(logger_bag(**logger), tmp_path, *extra)
    assert code == 2
    assert out['usable'] == usable
    assert set(out['reasons']) == {v for v, ok in usable.items() if not ok}
    first = next(v for v in ('forces', 'compare', 'gap') if not usable[v])
    assert reason in out['reasons'][first]
    assert all('\n' not in r for r in out['reasons'].values())
    assert f'{first:8s} NOT usable: {out["reasons"][first]}' in capsys.readouterr().out


def test_the_same_bag_with_its_remaps_is_usable(logger_bag, tmp_path):
    bag = logger_bag(names={topics.CHASSIS: '/imu/front', topics.BODY: '/imu/rear'})
    code, out = run_check(bag, tmp_path, '--remap', '/imu/front:=/ntv/imu/chassis',
                          '--remap', 'imu/rear:=/ntv/imu/body')
    assert code == 0 and out['topics'][topics.BODY]['source'] == '/imu/rear'


@pytest.mark.parametrize('args, message', [
    (['/no/such/bag'], 'ntv check: error: '),
    (['BAG', '--remap', '/imu/front=/ntv/imu/chassis'],
     "--remap '/imu/front=/ntv/imu/chassis': expected FROM:=TO"),
    (['BAG', '--remap', '/imu/front:=/ntv/imu/front'],
     '/ntv/imu/front is not a topic the verbs read'),
    (['BAG', '--vehicle', '/no/such/vehicle.yaml'], '--vehicle /no/such/vehicle.yaml: no such'),
])
def test_bad_input_is_one_line_and_exit_2(logger_bag, capsys, args, message):
    bag = str(logger_bag(duration_s=1.0))
    code = cli.main(['check', *[bag if a == 'BAG' else a for a in args]])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count('\n') == 1


def test_check_reports_the_noise_beside_the_data_sheet(logger_bag, tmp_path, capsys):
    # the logger's channels are noise-free tones up to 10 Hz: above the manoeuvre (12 Hz
    # up) the estimated levels are far below the data sheet's, and both are reported
    code, out = run_check(logger_bag(), tmp_path)
    assert code == 0
    acc = out['noise']['chassis.accel_y']
    assert {'density', 'prior_density', 'sd', 'prior_sd', 'method', 'bins'} <= set(acc)
    assert acc['prior_density'] == pytest.approx(0.0039)          # the 3DM-GX1 sheet
    assert acc['density'] < 0.1 * acc['prior_density']
    assert acc['method'] == 'band above the manoeuvre' and acc['bins'] > 100
    assert 'noise, estimated / data sheet' in capsys.readouterr().out
