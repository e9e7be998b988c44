"""Runs the simulator's defaults do not describe: null ones must be ``none``, and other
courses than the paper's slalom are diagnosable.

Each case breaks one shortcut the diagnosis used to take (notes/gap.md, session 6): the
course's timing (a 24 m lead-in, not the tables' 15 m), the speed (varying along the run,
not constant), the noise (twice the data sheet's), the IMU mounting (off-centre and
turned, told through the vehicle data), the attitude filter's slow error (its own level
and correlation time). The runs are made by the blind suite's truth
(its own driver and sensor kinematics, numerical differentiation of the body motion:
:mod:`ntv_gap.blind_truth`), written as bags and read back; nothing else is unmodelled.
What the diagnosis before this change (main 6101a7b, ``ntv gap diagnose --vehicle``)
answers on the same bags: notes/gap.md, session 6. Then courses the phases and the floor
used to assume away: a steady turn, free driving and a double lane change in one null
diagnosis, and a double lane change with a driver lean, which must be named.
"""
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
import multiprocessing as mp

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ntv_gap import blind
from ntv_gap import blind_truth as bt
from ntv_gap import diagnose as dg
from ntv_gap.runs import load_run
from ntv_sim import effects as fx
from ntv_sim import sim_bag, vehicle
from ntv_sim.course import Slalom, SteadyTurn
from ntv_sim.run import RunRequest, RunResult, noise_covariance

PAPER = Slalom(25.0, 4.0, 15.0, False, 2.0)
STEADY = bt.Driver(0.0, 0.0, 30.0, 0.0, (), 6.0, 1.0, 0.3, 1.0, ())
SHEET = bt.SensorDraw({'chassis': 1.0, 'body': 1.0}, {'chassis': 1.0, 'body': 1.0},
                      5.0, 1.0, 0.0, 1.0, 0.0, 0.0)
MOUNTS: dict = {}                 # the paper's mounting
OFF_CENTRE = {'chassis': {'position_m': [0.35, 0.06, 0.10],
                          'orientation_xyzw': [float(x) for x in
                                               Rotation.from_rotvec([0.0, 0.03, 0.04]).as_quat()]},
              'body': {'position_m': [-0.25, 0.0, 0.0]}}
CASES = {
    'another course timing': dict(course=replace(PAPER, lead_in_m=24.0)),
    'varying speed': dict(driver=replace(STEADY, drift=0.08, ripple=0.05,
                                         ripple_wavelength_m=25.0)),
    'noise 2x the data sheet': dict(sensors=replace(SHEET, accel_factor={'chassis': 2.0,
                                                                          'body': 2.0},
                                                    gyro_factor={'chassis': 2.0, 'body': 2.0},
                                                    pot_factor=2.0)),
    'an off-centre IMU': dict(mounts=OFF_CENTRE),
    # an attitude filter whose slow error is 1.5x the sheet's at 2 s, not 5 s: its drive,
    # what shows at 2-8 Hz, 5.6x the sheet's (a blind null case called unexplained)
    'an attitude filter of its own': dict(sensors=replace(SHEET, orientation_tau_s=2.0,
                                                          orientation_factor=1.5)),
}


class FreeDriving:
    """A path of no design: curvature the sum of four waves of 15-60 m, 0.02 1/m RMS."""

    def curvature(self, s):
        waves = ((0.020, 60.0, 0.3), (0.015, 35.0, 1.9), (0.012, 22.0, 4.0), (0.008, 15.0, 2.2))
        return sum(a * np.sin(2 * np.pi * np.asarray(s, float) / lam + ph) for a, lam, ph in waves)


class DoubleLaneChange:
    """Two of the paper's lane changes (25 m arcs, 3.5 m offset): out, then back 30 m on."""

    def __init__(self):
        self.out = Slalom(25.0, 3.5, 12.0, False, 2.0)

    def curvature(self, s):
        s = np.asarray(s, float)
        return self.out.curvature(s) - self.out.curvature(s - 30.0)


@pytest.fixture(scope='module')
def pool():
    # two simulation processes: a diagnosis is ~80 simulations
    with ProcessPoolExecutor(2, mp_context=mp.get_context('fork')) as p:
        yield p


def null_runs(tmp_path, course=PAPER, driver=STEADY, sensors_=SHEET, mounts=MOUNTS,
              seed=0, dynamics=()):
    """The blind layout's four runs of a truth (null unless ``dynamics``: library effects
    (name, params)), through bags and read with the vehicle file (its IMU mounting) the
    diagnosis is told of; ``course``: one for every run, or a list of four."""
    courses = course if isinstance(course, list) else [course] * 4
    v = vehicle.from_data(bt.vehicle_file(mounts))
    loaded = []
    for k, (speed, tilt) in enumerate(blind.FIT_LAYOUT + blind.HOLD_LAYOUT):
        draw = bt.CaseDraw(courses[k], mounts, sensors_)
        motion, p, m, bank = bt.simulate(v.model, draw, driver, speed, tilt,
                                         blind.DURATION_S, fx.split(list(dynamics))[0], None,
                                         lambda p: [])
        streams = bt.measure(motion, p, m, bank, draw, v.sensors,
                             np.random.default_rng(seed + k))
        path = tmp_path / f'{k}_{tilt}_{speed:g}'
        sim_bag.write_run(path, RunResult(RunRequest(speed_mps=speed, tilt=tilt), motion,
                                          streams, 0.0, noise_covariance(100.0, True)),
                          truth=False)
        loaded.append(load_run(path, v=v))
    return loaded, v


def diagnose(loaded, pool):
    return dg.diagnose([r for r, _ in loaded[:3]], [r for r, _ in loaded[3:]],
                       [i for _, i in loaded[:3]], [i for _, i in loaded[3:]], pool=pool)


@pytest.mark.parametrize('shortcut', list(CASES))
def test_null_run_the_defaults_do_not_describe_is_none(tmp_path, pool, shortcut):
    kw = CASES[shortcut]
    loaded, _ = null_runs(tmp_path, **{('sensors_' if k == 'sensors' else k): v
                                       for k, v in kw.items()})
    d = diagnose(loaded, pool)
    assert d.verdict.effect == 'none', (shortcut, d.verdict.reason)
    if shortcut == 'noise 2x the data sheet':
        # the floor's levels came from the data: twice the sheet's, to the estimate's
        # precision (~3 % in sd pooled over four runs; 10 % allows 3 sd)
        for name in ('chassis.accel_y', 'body.accel_z', 'chassis.gyro_x', 'body.gyro_y'):
            assert d.data is not None
            assert d.data.noise.channels[name].ratio == pytest.approx(2.0, rel=0.1), name
    if shortcut == 'an attitude filter of its own':
        # the slow error read at the sheet's 5 s: 1.5 sqrt(5 / 2) the sheet's level (its
        # estimate's sd ~3 % over four runs: test_ingest_noise.py; 12 % is 4 sd)
        for name in ('chassis.roll_drift', 'body.roll_drift'):
            assert d.data is not None
            assert d.data.noise.channels[name].ratio == pytest.approx(
                1.5 * np.sqrt(2.5), rel=0.12), name


def test_null_runs_on_other_courses_are_none(tmp_path, pool):
    # one diagnosis of runs on three courses the phases and the floor used to assume away
    # (a steady turn, free driving, a double lane change) and a held-out slalom
    loaded, _ = null_runs(tmp_path, course=[SteadyTurn(30.0, 15.0), FreeDriving(),
                                            DoubleLaneChange(), PAPER],
                          driver=replace(STEADY, drift=0.05, ripple=0.03))
    d = diagnose(loaded, pool)
    assert d.verdict.effect == 'none', d.verdict.reason


def test_a_lean_on_a_double_lane_change_is_named(tmp_path, pool):
    # 6 cm: 2x the lean's detection threshold on the slalom (notes/gap.md)
    lean = 0.06
    loaded, _ = null_runs(tmp_path, course=DoubleLaneChange(),
                          dynamics=[('driver_lean', {'offset_m': lean})])
    d = diagnose(loaded, pool)
    assert d.verdict.effect == 'driver_lean' or 'driver_lean' in d.verdict.set, d.verdict.reason
    fit = next(f for f in d.fits if f.effect == 'driver_lean')
    lo, hi = fit.ci90['offset_m']
    assert lo <= lean <= hi, (fit.params, fit.ci90)
