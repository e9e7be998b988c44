"""The effect library: every effect's model, sign, units and limits (CONTRACT.md names)."""
import numpy as np
import pytest

from ntv_sim import effects as fx
from ntv_sim.run import RunRequest, simulate_run
from ntv_sim.sensors import models as sensors

CONTRACT = ('joint_friction', 'road_roughness', 'imu_misalignment', 'accel_bias', 'pot_offset',
            'sensor_delay', 'tire_lateral_compliance', 'driver_lean', 'mass_error', 'road_bank')


@pytest.fixture(scope='module')
def streams():
    return simulate_run(RunRequest(speed_mps=6.9, tilt='driver', duration_s=4.0,
                                   noise=False)).streams


def test_contract_names_exist():
    assert set(CONTRACT) <= set(fx.LIBRARY)


@pytest.mark.parametrize('name', CONTRACT)
def test_params_have_units_ranges_and_typical(name):
    e = fx.LIBRARY[name]
    assert e.kind in ('dynamics', 'sensor')
    for p in e.params:
        assert p.unit and p.low < p.high and p.low <= p.typical <= p.high and p.typical != 0
        with pytest.raises(ValueError):
            e.check({p.name: p.high + abs(p.high) + 1})
    with pytest.raises(ValueError):
        e.check({'no_such_param': 1.0})


def roll(imu):
    return sensors.rpy_quaternion(imu.orientation)[:, 0]


def test_zero_sensor_effects_are_identity(streams):
    for e in fx.LIBRARY.values():
        if e.kind == 'sensor':
            out = fx.apply_sensor_effects(streams, [(e, e.check({}))])
            for a, b in zip(out.imus, streams.imus):
                np.testing.assert_allclose(a.linear_acceleration, b.linear_acceleration,
                                           atol=1e-12)
            np.testing.assert_allclose(out.tilt, streams.tilt, atol=1e-12)


def test_imu_misalignment_rolls_reading_and_keeps_gyro_x(streams):
    e = fx.LIBRARY['imu_misalignment']
    out = fx.apply_sensor_effects(streams, [(e, e.check({'chassis_roll_rad': 0.02}))])
    np.testing.assert_allclose(roll(out.imus[0]) - roll(streams.imus[0]), 0.02, atol=1e-9)
    np.testing.assert_allclose(out.imus[0].angular_velocity[:, 0],
                               streams.imus[0].angular_velocity[:, 0], atol=1e-12)
    np.testing.assert_allclose(roll(out.imus[1]), roll(streams.imus[1]), atol=1e-12)
    # at rest-like level, a mount rolled by +d sees gravity on -y... sign: y' = c y + s z
    dy = out.imus[0].linear_acceleration[:, 1] - streams.imus[0].linear_acceleration[:, 1]
    assert np.median(dy) == pytest.approx(0.02 * 9.81, rel=0.1)


def test_accel_bias_offsets_and_tilts_roll(streams):
    e = fx.LIBRARY['accel_bias']
    out = fx.apply_sensor_effects(streams, [(e, e.check({'body_y_mps2': 0.1}))])
    np.testing.assert_allclose(out.imus[1].linear_acceleration[:, 1]
                               - streams.imus[1].linear_acceleration[:, 1], 0.1, atol=1e-12)
    np.testing.assert_allclose(roll(out.imus[1]) - roll(streams.imus[1]),
                               np.arctan2(0.1, 9.81), atol=1e-9)


def test_pot_offset_linear_calibration(streams):
    e = fx.LIBRARY['pot_offset']
    out = fx.apply_sensor_effects(streams, [(e, e.check({'offset_rad': 0.01,
                                                         'gain_error': 0.1}))])
    np.testing.assert_allclose(out.tilt, 1.1 * streams.tilt + 0.01, atol=1e-12)


def test_sensor_delay_lags_imu_not_pot(streams):
    e = fx.LIBRARY['sensor_delay']
    out = fx.apply_sensor_effects(streams, [(e, e.check({'imu_delay_s': 0.05}))])
    k = 5          # 50 ms at 100 Hz
    g0 = streams.imus[1].angular_velocity[:, 0]
    g1 = out.imus[1].angular_velocity[:, 0]
    np.testing.assert_allclose(g1[k + 10:-10], g0[10:-k - 10], atol=1e-9)
    np.testing.assert_allclose(out.tilt, streams.tilt)


def test_iso8608_profile_level():
    prof = fx.iso8608_profile(64e-6, 3, 1.5)
    s = np.linspace(0, 2000, 200001)
    h = prof(s, 'W2')
    # variance = integral of Gd(n) over the band 0.05-10 cycle/m
    n = np.geomspace(0.05, 10, 4001)
    var = np.trapezoid(64e-6 * (n / 0.1) ** -2, n)
    assert np.var(h) == pytest.approx(var, rel=0.3)
    assert not np.allclose(prof(s[:100], 'W2'), prof(s[:100], 'W3'))
    assert abs(np.corrcoef(h, prof(s, 'W3'))[0, 1]) < 0.15     # independent tracks


def test_iso8608_slope_is_the_derivative_of_the_height_on_every_tire():
    # central differences of the height at 1e-5 m: error ~ (k h)^2 / 6 < 1e-7 of the
    # slope at the band's top (k = 2 pi 10 / m); the rear wheel is W1's shifted half
    prof = fx.iso8608_profile(64e-6, 4, 1.5, coherence=0.4, coherence_decay_m=2.0)
    s = np.linspace(0.0, 60.0, 6001)
    h = 1e-5
    for tire in ('W1', 'W2', 'W3'):
        fd = (prof(s + h, tire) - prof(s - h, tire)) / (2 * h)
        slope = prof.slope(s, tire)
        assert np.abs(slope - fd).max() < 1e-6 * np.abs(slope).max(), tire
        # what the cache returns is what it computed: the same a second time, and at
        # another level scaled by the square root of the level ratio
        np.testing.assert_array_equal(prof(s, tire), prof(s, tire))
        other = fx.iso8608_profile(16e-6, 4, 1.5, coherence=0.4, coherence_decay_m=2.0)
        np.testing.assert_allclose(other(s, tire), 0.5 * prof(s, tire), rtol=1e-12)


def test_iso8608_track_coherence():
    s = np.linspace(0, 2000, 200001)
    for c in (0.0, 0.5, 1.0):
        prof = fx.iso8608_profile(64e-6, 5, 1.5, coherence=c)
        left, right = prof(s, 'W3'), prof(s, 'W2')
        # each track keeps the level; their difference (the roll input) has 2 (1 - c) Gd
        assert np.var(right) / np.var(left) == pytest.approx(1.0, rel=0.3)
        assert np.var(left - right) / np.var(left) == pytest.approx(2 * (1 - c), abs=0.3)
    with pytest.raises(ValueError, match='coherence'):
        fx.iso8608_profile(64e-6, 5, 1.5, coherence=1.5)


def test_iso8608_coherence_falls_with_spatial_frequency():
    """g(n) = c exp(-n L): the tracks' cross-spectrum over their spectrum, by band, over
    24 roads (one road has a few waves a band, each with its own random phases)."""
    from scipy import signal
    dx = 0.02
    s = np.arange(0, 1000, dx)
    c, length = 0.9, 2.0
    bands = ((0.1, 0.2), (0.4, 0.6), (1.0, 1.5), (2.0, 3.0))
    sums = np.zeros((len(bands), 3))
    for seed in range(24):
        prof = fx.iso8608_profile(64e-6, seed, 1.5, coherence=c, coherence_decay_m=length)
        left, right = prof(s, 'W3'), prof(s, 'W2')
        n, pxy = signal.csd(left, right, fs=1 / dx, nperseg=4096)
        _, pxx = signal.welch(left, fs=1 / dx, nperseg=4096)
        _, pyy = signal.welch(right, fs=1 / dx, nperseg=4096)
        for k, band in enumerate(bands):
            m = (n >= band[0]) & (n < band[1])
            sums[k] += np.sum(pxy[m].real), np.sum(pxx[m]), np.sum(pyy[m])
    for (cross, pl, pr), band in zip(sums, bands):
        m = (n >= band[0]) & (n < band[1])
        expected = c * np.mean(np.exp(-n[m] * length))
        assert cross / np.sqrt(pl * pr) == pytest.approx(expected, abs=0.05), band
        assert pr / pl == pytest.approx(1.0, rel=0.1), band   # each track keeps its level
    with pytest.raises(ValueError, match='coherence decay'):
        fx.iso8608_profile(64e-6, 5, 1.5, coherence=0.5, coherence_decay_m=-1.0)
