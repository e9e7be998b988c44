"""The sensors' noise estimated from a recording (ntv_ingest.noise): on synthetic streams
of known white-noise levels under a manoeuvre of large slow signals, and at standstill."""
import dataclasses

import numpy as np
import pytest
import scipy.signal

from ntv_ingest import noise
from ntv_sim import vehicle
from ntv_sim.sensors.models import ImuStream, SensorStreams, quaternion_rpy

RATE, ODOM_RATE, DURATION = 100.0, 50.0, 12.0
SHEET = vehicle.load().sensors


def slow(t, seed, rms, derivative=False):
    """A manoeuvre-like signal: 20 tones in 0.05-3 Hz, amplitude falling as 1/f (or its
    time derivative)."""
    rng = np.random.default_rng(seed)
    f = np.geomspace(0.05, 3.0, 20)
    a = rms / f / np.sqrt(0.5 * np.sum(1 / f ** 2))
    arg = 2 * np.pi * np.multiply.outer(t, f) + rng.uniform(0, 6.3, 20)
    return np.cos(arg) @ (2 * np.pi * f * a) if derivative else np.sin(arg) @ a


def streams(sd, seed=0, still_s=0.0, roll_error=None):
    """Streams whose white-noise levels per sample are ``sd`` (channel -> sd); the vehicle
    stands still for the first ``still_s`` seconds (signals constant). Each IMU rolls as
    its gyro_x says; ``roll_error(rng, n)``, if given, is added to the roll readings."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(DURATION * RATE)) / RATE
    moving = np.clip((t - still_s) / 1.0, 0.0, 1.0)        # 1 s to get going
    starting = ((t > still_s) & (t < still_s + 1.0)).astype(float)    # moving's rate

    def ch(key, k, rms, mean=0.0):
        return mean + moving * slow(t, 10 * k, rms) + rng.normal(0, sd.get(key, 1e-9), t.size)
    imus = []
    for i, name in enumerate(('chassis', 'body')):
        acc = np.column_stack([ch(f'{name}.accel_{a}', 3 * i + j, 1.0, 9.81 * (a == 'z'))
                               for j, a in enumerate('xyz')])
        gyr = np.column_stack([ch(f'{name}.gyro_{a}', 20 + 3 * i + j, 0.2)
                               for j, a in enumerate('xyz')])
        # level (no pitch): the roll rate is gyro_x
        roll = moving * slow(t, 400 + i, 0.1)
        gyr[:, 0] = (moving * slow(t, 400 + i, 0.1, derivative=True)
                     + starting * slow(t, 400 + i, 0.1)
                     + rng.normal(0, sd.get(f'{name}.gyro_x', 1e-9), t.size))
        roll = roll + rng.normal(0, sd.get(f'{name}.roll', 1e-9), t.size)
        if roll_error is not None:
            roll = roll + roll_error(rng, t.size)
        imus.append(ImuStream(name, quaternion_rpy(np.column_stack([roll, 0 * t, 0 * t])),
                              gyr, acc))
    to = np.arange(int(DURATION * ODOM_RATE)) / ODOM_RATE
    mo = np.clip((to - still_s) / 1.0, 0.0, 1.0)
    speed = mo * (6.0 + slow(to, 50, 0.3)) + rng.normal(0, sd.get('odometry.speed', 1e-9),
                                                        to.size)
    yaw = mo * slow(to, 51, 0.2) + rng.normal(0, sd.get('odometry.yaw_rate', 1e-9), to.size)
    return SensorStreams(t, tuple(imus), ch('potentiometer', 60, 0.1), 0 * t, to,
                         np.zeros((to.size, 2)), 0 * to, speed, yaw)


# 0.7-2.3x the data sheet's levels per sample (its odometry is exact)
LEVELS = {'chassis.accel_y': 0.05, 'body.accel_z': 0.02, 'chassis.gyro_x': 0.008,
          'body.gyro_y': 0.01, 'chassis.roll': 0.002, 'potentiometer': 0.0015,
          'odometry.speed': 0.02, 'odometry.yaw_rate': 0.006}


@pytest.mark.parametrize('still_s', [0.0, 4.0])
def test_levels_are_read_from_the_data(still_s):
    # four runs pooled: ~1300 bins per channel above 12 Hz, the median's sd of the log
    # level ~ sqrt(1 / (2 n ln^2 2)) ~ 3 %; 10 % is 3 sd (odometry: half the bins)
    est = noise.estimate([streams(LEVELS, seed=k, still_s=still_s) for k in range(4)], SHEET)
    for key, sd in LEVELS.items():
        c = est.channels[key]
        assert c.sd == pytest.approx(sd, rel=0.1 if not key.startswith('odometry') else 0.15), key
        method = 'standstill' if still_s else 'band above the manoeuvre'
        assert c.method == (noise.ORIENTATION_METHOD if key.endswith('roll') else method), key
    # the data sheet is the prior and is reported beside the estimate
    acc = est.channels['chassis.accel_y']
    assert acc.prior_density == pytest.approx(SHEET['imu']['accel_noise_density_mps2_rthz'])
    assert acc.density == pytest.approx(0.05 / np.sqrt(RATE / 2), rel=0.1)


def test_the_spec_of_the_estimate_makes_a_monte_carlo_of_those_levels():
    est = noise.estimate([streams(LEVELS, seed=k) for k in range(4)], SHEET)
    spec = est.spec(SHEET)
    over = spec['imu_overrides']['chassis']
    assert over['accel_noise_density_mps2_rthz'][1] == pytest.approx(
        0.05 / np.sqrt(RATE / 2), rel=0.1)
    assert spec['odom']['yaw_rate_noise_radps'] == pytest.approx(0.006, rel=0.15)
    # the potentiometer's white part: the level less its quantisation
    q = SHEET['potentiometer']['resolution_rad'] ** 2 / 12
    assert spec['potentiometer']['noise_rad'] == pytest.approx(np.sqrt(0.0015 ** 2 - q),
                                                               rel=0.15)


def vibrating(sd, seed, gains):
    """``streams(sd, seed)`` plus a vehicle vibration in the noise band: one random
    12-40 Hz source (a rough road's wheel hop) reaching the channels of ``gains``
    (channel -> amplitude, m/s^2 or rad/s RMS), each with its own delay of up to 2 ms, the
    same in every run (the vehicle's: filters, the clock offset the ingestion leaves)."""
    s = streams(sd, seed)
    rng = np.random.default_rng(1000 + seed)
    delays = np.random.default_rng(999).uniform(0.0, 0.002, len(gains))
    n = s.t.size
    spec = np.fft.rfft(rng.normal(size=n))
    f = np.fft.rfftfreq(n, 1.0 / RATE)
    spec[(f < 10.0) | (f > 45.0)] = 0.0
    imus = list(s.imus)
    for (key, rms), delay in zip(gains.items(), delays):
        x = np.fft.irfft(spec * np.exp(-2j * np.pi * f * delay), n)
        x *= rms / np.std(x)
        name, what = key.split('.')
        i = [m.name for m in imus].index(name)
        field = 'linear_acceleration' if what.startswith('accel') else 'angular_velocity'
        arr = getattr(imus[i], field).copy()
        arr[:, 'xyz'.index(what[-1])] += x
        imus[i] = dataclasses.replace(imus[i], **{field: arr})
    return dataclasses.replace(s, imus=tuple(imus))


def test_a_vibration_that_reaches_every_imu_is_not_read_as_noise():
    # a road's wheel hop at 8-50x the noise (the shipped test set has 20x on accel_z)
    # reaches the vertical and lateral accelerations and the roll rates of both IMUs
    gains = {'chassis.accel_z': 1.0, 'body.accel_z': 0.8, 'chassis.accel_y': 0.4,
             'body.accel_y': 0.5, 'chassis.gyro_x': 0.1, 'body.gyro_x': 0.12}
    sheet = noise.prior_levels(SHEET, ('chassis', 'body'), RATE)
    sd = {**{k: sheet[k][0] for k in gains}, **LEVELS}
    runs = [vibrating(sd, k, gains) for k in range(4)]
    est = noise.estimate(runs, SHEET)
    plain = noise.estimate([streams(sd, seed=k) for k in range(4)], SHEET)
    for key, g in gains.items():
        c = est.channels[key]
        # What a regression on the other unit's channels leaves of one source seen by
        # all: the sensor's own noise N plus the references' noise it leaks in,
        # g^2 / sum_j (g_j^2 / N_j) (the best combination of the references): an upper
        # bound, never below the sensor's level. Sampling: 18 bins x 4 runs x (18
        # segments - 7 references) degrees of freedom, ~2 % on the sd; 8 % is 4 sd.
        other = [k for k in gains if k.split('.')[0] != key.split('.')[0]]
        bound = np.sqrt(sd[key] ** 2 + g ** 2 / sum(gains[k] ** 2 / sd[k] ** 2 for k in other))
        assert c.sd == pytest.approx(bound, rel=0.08), key
        assert c.sd > 0.95 * sd[key], key
        assert c.coherent_share > 0.95, key
        # the same runs without the vibration: the plain level, so the regression itself
        # does not bias it
        assert plain.channels[key].sd == pytest.approx(sd[key], rel=0.1), key
    # the channels the vibration does not reach read as without it
    for key in ('chassis.roll', 'body.gyro_y', 'potentiometer'):
        assert est.channels[key].sd == pytest.approx(plain.channels[key].sd, rel=0.1), key
        assert est.channels[key].coherent_share < 0.2, key


def test_the_orientation_error_is_read_against_the_imus_own_gyros():
    # An attitude filter's slow error at 1.7x the sheet's level and half its correlation
    # time (its drive, all that shows above 1 Hz, 5.8x the sheet's), white noise of 0.8
    # mrad and the sheet's 0.1 deg quantisation: in 2-8 Hz the slow error holds several
    # times the white part, so a level from the band above 12 Hz alone reads it as white.
    imu = SHEET['imu']
    res, tau = imu['orientation_resolution_rad'], imu['orientation_error_tau_s']
    sigma, white = 1.7 * imu['orientation_accuracy_rad'], 0.0008
    a = np.exp(-1.0 / (RATE * tau / 2))

    def error(rng, n):
        drive = rng.normal(0, sigma * np.sqrt(1 - a * a), n)
        drive[0] = rng.normal(0, sigma)
        return scipy.signal.lfilter([1.0], [1.0, -a], drive) + rng.normal(0, white, n)

    def quantised(s):
        imus = [dataclasses.replace(m, orientation=quaternion_rpy(
            np.round(noise.rpy_quaternion(m.orientation) / res) * res)) for m in s.imus]
        return dataclasses.replace(s, imus=tuple(imus))
    gyro = {'chassis.gyro_x': 0.01, 'body.gyro_x': 0.006}       # 2.3x and 1.4x the sheet
    runs = [quantised(streams(gyro, seed=k, roll_error=error)) for k in range(4)]
    est = noise.estimate(runs, SHEET)
    spec = est.spec(SHEET)
    # the drive at the sheet's correlation time: sigma sqrt(tau / (tau / 2)); the white
    # level: the noise and the quantisation (res^2 / 12 for a signal that crosses many
    # steps). Over 12 seeds of these 4 runs the ratios to these had sd 3.2 % and 3.9 %
    # (means 1.00, 0.99): 12 % is 3 sd or more.
    for name in ('chassis', 'body'):
        drift, level = est.channels[f'{name}.roll_drift'], est.channels[f'{name}.roll']
        assert drift.sd == pytest.approx(sigma * np.sqrt(2.0), rel=0.12), name
        assert level.sd == pytest.approx(np.hypot(white, res / np.sqrt(12)), rel=0.12), name
        assert drift.method == level.method == noise.ORIENTATION_METHOD
        over = spec['imu_overrides'][name]
        assert over['orientation_accuracy_rad'] == drift.sd
        assert over['orientation_noise_rad'] == pytest.approx(white, rel=0.2), name
    # the sheet's levels are the prior, reported beside
    assert est.channels['chassis.roll_drift'].prior_sd == imu['orientation_accuracy_rad']
