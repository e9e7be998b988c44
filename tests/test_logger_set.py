"""The logger-form test set (bags/logger) read as a user reads a recording: each verb with
the set's remap and vehicle file gives what it gives on the clean equivalent bags
(bags/logger/clean, the same runs written by the simulator's bag writer).

The logger-form bags were recorded from a live sim_node over DDS and then stamped, renamed
and thinned as a real logger does (bags/README.md); the clean bags share the runs' physics
and sensor seeds but none of that path. The bounds are the real-recordings issue's: the
force RMS errors within 10 % of the clean bag's, the same verdict, every estimated
parameter inside the other's 90 % interval.
"""
from __future__ import annotations

import json
from pathlib import Path
import subprocess

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
LOGGER = REPO / 'bags' / 'logger'
RUNS = ('4.7_driver', '5.5_none', '6.9_driver', '8.0_driver')
FIT, HOLDOUT = RUNS[:3], RUNS[3:]
VEHICLE = ('--vehicle', LOGGER / 'vehicle.yaml')
READ_AS_LOGGED = ('--map', LOGGER / 'remap.yaml', *VEHICLE)
# bags/README.md: the body IMU's clock 23.4 ms behind the chassis IMU's
BODY_CLOCK_OFFSET_S = 0.0234


def ntv_json(ws_env, out: Path, *args) -> dict:
    p = subprocess.run(['ntv', *map(str, args), '--json', str(out)], env=ws_env,
                       capture_output=True, text=True, timeout=1200)
    assert p.returncode == 0, f'ntv {" ".join(map(str, args))}: {p.stderr[-2000:]}'
    return json.loads(out.read_text())


@pytest.mark.parametrize('run', RUNS)
def test_check_finds_the_bag_usable_and_its_clock_offset(ws_env, tmp_path, run):
    got = ntv_json(ws_env, tmp_path / 'check.json', 'check', LOGGER / run, *READ_AS_LOGGED)
    assert got['usable'] == {'forces': True, 'compare': True, 'gap': True}, got['reasons']
    # within a tenth of a sample period (measured: 23.0-23.1 ms, standard error 0.2 ms)
    assert got['imu_clock_offset_s'] == pytest.approx(BODY_CLOCK_OFFSET_S, abs=1e-3)
    assert got['imu_clock_offset']['corrected']


def test_forces_and_roll_errors_match_the_clean_bag(ws_env, tmp_path):
    # The held-out run (the other three measured alike: force RMS errors 0-2.5 % above
    # the clean bag's, roll RMS within 0.4 %); one run keeps the suite's time down.
    run = HOLDOUT[0]
    changes = {}
    for verb, key in (('forces', 'rms_error_N'), ('compare', 'rms_roll_rad')):
        got = ntv_json(ws_env, tmp_path / f'{verb}.json', verb, LOGGER / run, *READ_AS_LOGGED)
        ref = ntv_json(ws_env, tmp_path / f'{verb}_clean.json', verb, LOGGER / 'clean' / run,
                       *VEHICLE)
        if verb == 'forces':
            for tire, axes in ref[key].items():
                for axis, v in axes.items():
                    changes[f'{tire} {axis}'] = got[key][tire][axis] / v - 1
        else:
            for body, v in ref[key].items():
                changes[f'roll {body}'] = got[key][body] / v - 1
    assert max(abs(c) for c in changes.values()) < 0.10, changes


def _diagnose(ws_env, out: Path, root: Path, *extra) -> dict:
    return ntv_json(ws_env, out, 'gap', 'diagnose', '--fit', *(root / r for r in FIT),
                    '--holdout', *(root / r for r in HOLDOUT), '--workers', '2', *extra)


def test_the_diagnosis_is_the_clean_bags_diagnosis(ws_env, tmp_path):
    # measured (session 10): both name road_roughness and then joint_friction under it:
    # clean Gd 6.6e-5, friction 102 N [69, 145] on the slalom bags of the same layout
    logged = _diagnose(ws_env, tmp_path / 'logger.json', LOGGER, *READ_AS_LOGGED)
    clean = _diagnose(ws_env, tmp_path / 'clean.json', LOGGER / 'clean', *VEHICLE)
    assert logged['verdict']['effect'] == clean['verdict']['effect'] != 'none'
    # verdict.effects (CONTRACT.md): its first entry is the verdict's effect; the set's
    # two effects (reference_vehicle.yaml) are named, each parameter's 90 % interval
    # holding its true value (the road's coherence: constant, its decay 0)
    truth = {e['name']: e['params'] for e in
             yaml.safe_load((REPO / 'bags' / 'reference_vehicle.yaml').read_text())['effects']}
    truth['road_roughness'].setdefault('coherence_decay_m', 0.0)
    for got in (logged, clean):
        effects = {e['effect']: e for e in got['verdict']['effects']}
        assert got['verdict']['effects'][0]['effect'] == got['verdict']['effect']
        assert set(effects) == set(truth), got['verdict']['reason']
        for effect, params in truth.items():
            for name, value in params.items():
                if name == 'seed':
                    continue
                lo, hi = effects[effect]['ci90'][name]
                assert lo <= value <= hi, (effect, name, value, effects[effect]['ci90'][name])
    ranked = {c['effect']: c for c in clean['ranking']}
    compared = 0
    for cand in logged['ranking']:
        other = ranked[cand['effect']]
        for name, value in cand['params'].items():
            lo, hi = other['ci90'][name]
            assert lo <= value <= hi, (cand['effect'], name, value, other['ci90'][name])
            lo, hi = cand['ci90'][name]
            assert lo <= other['params'][name] <= hi, (cand['effect'], name)
            compared += 1
    assert compared >= 5
