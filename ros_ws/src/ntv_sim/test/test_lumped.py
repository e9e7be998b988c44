"""Input checks the trike and Flue models share (their scenario arguments, their data files)."""
import math

import pytest

from ntv_sim.model import flue, lumped, trike

BAD_INPUTS = [
    (flue, dict(scenario='steer', speed_mps=5.0), kw)
    for kw in (dict(scenario='slalom'), dict(speed_mps=-1.0), dict(speed_mps=16.0),
               dict(dt_s=0.0), dict(sample_rate_hz=300.0))
] + [
    (trike, dict(scenario='elk', speed_mps=5.0), kw)
    for kw in (dict(scenario='moose'), dict(speed_mps=-1.0), dict(dt_s=-1e-3),
               dict(sample_rate_hz=0.0))
]


@pytest.mark.parametrize('model, base, kw', BAD_INPUTS)
def test_bad_inputs(model, base, kw):
    args = dict(base)
    args.update(kw)
    with pytest.raises(ValueError):
        model.simulate(model.load_params(), **args)


@pytest.mark.parametrize('model, entry, bad, key', [
    (flue, 'total_mass_kg: {value: 415.0', 'total_mass_kg: {value: -415.0', 'total_mass_kg'),
    (trike, 'mass_kg: {value: 300.0', 'mass_kg: {value: 0.0', 'mass_kg'),
])
def test_bad_param_names_key(tmp_path, model, entry, bad, key):
    text = model.DEFAULT_PATH.read_text().replace(entry, bad)
    f = tmp_path / 'params.yaml'
    f.write_text(text)
    with pytest.raises(ValueError, match=key):
        model.load_params(f)


def test_six_point_cluster_has_the_inertias():
    # Each point mass m/6 at +/- d along one axis: I_xx = 2 (m/6) (d_y^2 + d_z^2), etc.
    m, inertia = 300.0, (60.0, 250.0, 220.0)
    dx, dy, dz = lumped.cluster_offsets(m, *inertia)
    for i, (a, b) in zip(inertia, ((dy, dz), (dx, dz), (dx, dy))):
        assert 2 * m / 6 * (a * a + b * b) == pytest.approx(i, rel=1e-12)
    with pytest.raises(ValueError, match='triangle inequality'):
        lumped.check_inertias('trike', ('ixx', 'iyy', 'izz'), (60.0, 10.0, 20.0))


def test_steps_per_sample():
    assert lumped.steps_per_sample(1e-3, 100.0) == 10
    for dt, rate in ((1e-3, 300.0), (math.nan, 100.0), (1e-3, 0.0)):
        with pytest.raises(ValueError):
            lumped.steps_per_sample(dt, rate)
