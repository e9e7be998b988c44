"""The estimator node's own path (EstimatorCore -> the compiled online step) over whole
shipped bags, against the array code it replaced and against the offline ``ntv forces``
path (pipeline.estimate_bag_arrays) on the same recording."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from ntv_estimation import pipeline as pl
from ntv_estimation.estimator_core import EstimatorCore, NodeParams
from ntv_ingest.options import IngestOptions
from ntv_ingest.recording import read_recording

REPO = Path(__file__).resolve().parents[1]
LOGGER = REPO / 'bags' / 'logger'
BAGS = {'slalom_8.0_driver': (REPO / 'bags' / 'slalom' / '8.0_driver', None),
        'logger_6.9_driver': (LOGGER / '6.9_driver', LOGGER / 'vehicle.yaml')}
FIELDS = ('force', 'spring', 'heave', 'pitch', 'roll_deflection', 'acceleration', 'theta_d',
          'theta_m', 'l_mo')


def _inputs(name):
    bag, vfile = BAGS[name]
    opts = None
    if vfile is not None:
        remap = yaml.safe_load((LOGGER / 'remap.yaml').read_text())['remap']
        opts = IngestOptions(sources=tuple((dst, src) for src, dst in remap.items()),
                             vehicle=vfile)
    s = read_recording(bag, opts).streams
    imus = {i.name: pl.imu_array(i) for i in s.imus}
    return s, imus['chassis'], imus['body'], ('' if vfile is None else str(vfile))


def _stack(samples, field):
    return np.array([np.asarray(getattr(x, field), float) for x in samples])


@pytest.mark.parametrize('name', sorted(BAGS))
@pytest.mark.parametrize('method', ['paper', 'kalman'])
def test_node_path_over_a_bag_equals_the_array_path_and_the_offline_path(name, method):
    s, ch, bd, vfile = _inputs(name)
    core = EstimatorCore(NodeParams(method=method, vehicle_file=vfile))
    ref = pl.ArrayOnlineEstimator(core.estimator.config, core.estimator.core.vehicle)
    stamps = [10**9 + int(round(t * 1e9)) for t in s.t]
    got, want = [], []
    for k, stamp in enumerate(stamps):
        out = core.add_tilt(stamp, ['tilt_joint'], [float(s.tilt[k])])
        out += core.add_imu('chassis', stamp, ch[k].copy())
        out += core.add_imu('body', stamp, bd[k].copy())
        got += out
        want += [ref.step(st * 1e-9, ch[k], bd[k], s.tilt[k]) for st, _ in out]
    assert [st for st, _ in got] == stamps[:len(got)] and len(got) >= len(stamps) - 1
    new = [x for _, x in got]
    assert [x.status for x in new] == [x.status for x in want]
    assert np.array_equal(_stack(new, 'contact'), _stack(want, 'contact'))
    for f in FIELDS:
        a, b = _stack(want, f), _stack(new, f)
        scale = np.max(np.abs(a))
        assert np.max(np.abs(a - b)) <= 1e-12 * scale, f      # the operation order only
    # the offline path: the paper's low-pass is the same recursion (sosfilt), so the same
    # numbers to rounding (measured 9e-15); the offline Kalman (filterpy's batch_filter)
    # predicts once more at the first sample and steps at the median dt, not each
    # sample's own: 2-3e-4 of the largest force, from before the kernel
    off = pl.estimate_bag_arrays(s.t, ch, bd, s.tilt, config=core.estimator.config,
                                 vehicle=core.estimator.core.vehicle)
    n = len(new)
    scale = np.max(np.abs(off.force[:n]))
    tol = 1e-12 if method == 'paper' else 1e-3
    assert np.max(np.abs(_stack(new, 'force') - off.force[:n])) <= tol * scale
    assert np.array_equal(np.array([x.status for x in new]), off.status[:n])
