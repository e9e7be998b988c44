"""The integration step by measured accuracy (ipm_sim.step_limit, notes/speed.md)."""
import numpy as np
import pytest
from scipy import signal

from ntv_sim import effects as fx
from ntv_sim import ipm_sim, vehicle
from ntv_sim.sensors import models as sensors


@pytest.fixture(scope='module')
def v():
    return vehicle.load()


def friction(f_c):
    return [(fx.LIBRARY['joint_friction'], {'strut_coulomb_n': f_c})]


def test_the_step_is_chosen_for_the_effects():
    cfg = ipm_sim.RunConfig(8.0, 'driver')
    assert cfg.dt_s == ipm_sim.DT_S == 2.5e-3
    assert ipm_sim.RunConfig(8.0, 'controller').dt_s == ipm_sim.FINE_DT_S
    road = [(fx.LIBRARY['road_roughness'], fx.LIBRARY['road_roughness'].check({}))]
    assert cfg.for_effects(road).dt_s == pytest.approx(1e-3)
    # F_c h <= 0.06 N s, and a whole number of steps per 10 ms sample
    for f_c, step in ((30.0, 1e-3), (120.0, 5e-4), (200.0, 1e-2 / 34), (400.0, 1e-2 / 67)):
        got = cfg.for_effects(friction(f_c)).dt_s
        assert got == pytest.approx(step, rel=1e-9) and f_c * got <= 0.06 + 1e-12
    assert cfg.for_effects(friction(0.0)) is cfg
    # a step set by hand is kept, unless an effect is inaccurate at it
    coarse = ipm_sim.RunConfig(8.0, 'driver', dt_s=5e-3)
    assert coarse.for_effects() is coarse
    with pytest.raises(ValueError, match='0.5 ms or less'):
        ipm_sim.make_simulator(vehicle.load().model, coarse, dynamics=friction(120.0))


def _band_error(v, dynamics, dt, ref_dt):
    # 12-40 Hz RMS of the step's error in the IMUs' accelerations over the signal's
    sos = signal.butter(4, [12, 40], 'bandpass', fs=100, output='sos')

    def acc(step):
        cfg = ipm_sim.RunConfig(8.0, 'driver', duration_s=8.0, dt_s=step)
        st = sensors.measure(ipm_sim.simulate(v.model, cfg, dynamics=dynamics), v.sensors,
                             noise=False)
        return np.column_stack([i.linear_acceleration[:, 1:] for i in st.imus])
    ref = acc(ref_dt)
    err = signal.sosfiltfilt(sos, acc(dt) - ref, axis=0)
    sig = signal.sosfiltfilt(sos, ref, axis=0)
    return float(np.max(np.sqrt(np.mean(err ** 2, 0) / np.mean(sig ** 2, 0))))


def test_strong_strut_friction_is_stepped_stably(v):
    # 200 N at the old fixed 1 ms: RK4 unstable near rest, the error ~6x the signal
    cfg = ipm_sim.RunConfig(8.0, 'driver', duration_s=8.0).for_effects(friction(200.0))
    assert _band_error(v, friction(200.0), cfg.dt_s, 1.25e-4) < 0.01


def test_the_tire_relaxation_lag_is_exact_for_a_linear_input(v):
    # the first-order hold: within 1 % of the 12-40 Hz signal at the default 2.5 ms (the
    # zero-order hold it replaced: 5 %, a half-step lag)
    lag = [(fx.LIBRARY['tire_lateral_compliance'], {'relaxation_length_m': 0.4})]
    assert _band_error(v, lag, ipm_sim.DT_S, 2.5e-4) < 0.01
