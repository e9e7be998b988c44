"""The sensors' noise estimated from a recording (ntv_ingest.noise): on synthetic streams
of known white-noise levels under a manoeuvre of large slow signals, and at standstill."""
import numpy as np
import pytest

from ntv_ingest import noise
from ntv_sim import vehicle
from ntv_sim.sensors.models import ImuStream, SensorStreams, quaternion_rpy

RATE, ODOM_RATE, DURATION = 100.0, 50.0, 12.0
SHEET = vehicle.load().sensors


def slow(t, seed, rms):
    """A manoeuvre-like signal: 20 tones in 0.05-3 Hz, amplitude falling as 1/f."""
    rng = np.random.default_rng(seed)
    f = np.geomspace(0.05, 3.0, 20)
    a = rms / f / np.sqrt(0.5 * np.sum(1 / f ** 2))
    return np.sin(2 * np.pi * np.multiply.outer(t, f) + rng.uniform(0, 6.3, 20)) @ a


def streams(sd, seed=0, still_s=0.0):
    """Streams whose white-noise levels per sample are ``sd`` (channel -> sd); the vehicle
    stands still for the first ``still_s`` seconds (signals constant)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(DURATION * RATE)) / RATE
    moving = np.clip((t - still_s) / 1.0, 0.0, 1.0)        # 1 s to get going

    def ch(key, k, rms, mean=0.0):
        return mean + moving * slow(t, 10 * k, rms) + rng.normal(0, sd.get(key, 1e-9), t.size)
    imus = []
    for i, name in enumerate(('chassis', 'body')):
        acc = np.column_stack([ch(f'{name}.accel_{a}', 3 * i + j, 1.0, 9.81 * (a == 'z'))
                               for j, a in enumerate('xyz')])
        gyr = np.column_stack([ch(f'{name}.gyro_{a}', 20 + 3 * i + j, 0.2)
                               for j, a in enumerate('xyz')])
        roll = ch(f'{name}.roll', 40 + i, 0.1)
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
        assert c.method == ('standstill' if still_s else 'band above the manoeuvre'), key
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
