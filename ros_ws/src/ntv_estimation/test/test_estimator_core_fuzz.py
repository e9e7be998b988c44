"""The estimator's pairing and rejection core: exact counts on 10,000 mixed inputs."""
import math

import numpy as np
import pytest

from ntv_estimation.errors import ConfigError
from ntv_estimation.estimator_core import EstimatorCore, NodeParams
from ntv_estimation.estimator_node import to_message


def test_params_validated():
    NodeParams()
    with pytest.raises(ConfigError):
        NodeParams(cutoff_hz=-1.0)
    with pytest.raises(ConfigError):
        NodeParams(method='magic')


def test_core_fuzz_counts_and_finite():
    rng = np.random.default_rng(2)
    core = EstimatorCore(NodeParams(method='paper'))
    row = np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 9.81])
    stamp, expected, out = 10**12, {}, []
    core.add_tilt(stamp, ['tilt_joint'], [0.05])
    out += core.add_imu('chassis', stamp, row)
    out += core.add_imu('body', stamp, row)
    for _ in range(10_000):
        kind = rng.choice(['good', 'good', 'good', 'nan', 'absurd_accel', 'backwards', 'tilt_nan'])
        if kind == 'good':
            stamp += 10_000_000
            core.add_tilt(stamp, ['tilt_joint'], [0.05])
            out += core.add_imu('chassis', stamp, row + np.r_[np.zeros(7), rng.normal(0, 0.1, 3)])
            out += core.add_imu('body', stamp, row)
        elif kind == 'nan':
            bad = row.copy()
            bad[8] = math.nan
            out += core.add_imu('body', stamp + 1, bad)
            expected['body_non_finite'] = expected.get('body_non_finite', 0) + 1
        elif kind == 'absurd_accel':
            bad = row.copy()
            bad[9] = 1e5
            out += core.add_imu('chassis', stamp + 1, bad)
            expected['chassis_absurd_accel'] = expected.get('chassis_absurd_accel', 0) + 1
        elif kind == 'backwards':
            out += core.add_imu('chassis', stamp - 10**8, row)
            expected['chassis_stamp_not_increasing'] = \
                expected.get('chassis_stamp_not_increasing', 0) + 1
        else:
            core.add_tilt(stamp + 1, ['tilt_joint'], [math.nan])
            expected['tilt_non_finite'] = expected.get('tilt_non_finite', 0) + 1
    for k, v in expected.items():
        assert core.rejected[k] == v, k
    msgs = [to_message(s, e, 'base_link', 'paper') for s, e in out]
    assert all(m is not None for m in msgs)
    stamps = [s for s, _ in out]
    assert stamps == sorted(set(stamps))


def test_stale_partner_rejected():
    core = EstimatorCore(NodeParams(stale_timeout_s=0.05))
    row = np.array([0, 0, 0, 1, 0, 0, 0, 0, 0, 9.81])
    t = 10**12
    core.add_tilt(t, ['tilt_joint'], [0.0])
    assert len(core.add_imu('chassis', t, row)) == 0
    assert len(core.add_imu('body', t, row)) == 1
    for k in range(1, 20):                       # the body IMU falls silent
        core.add_tilt(t + k * 10**7, ['tilt_joint'], [0.0])
        core.add_imu('chassis', t + k * 10**7, row)
    assert core.rejected['stale_body'] > 0
