"""ntv sweep's plan (grid, Latin hypercube, vehicle and effect axes) and its resume."""
import json

import numpy as np
import pytest

from ntv_control import sweep


def test_grid_is_every_combination_in_file_order(tmp_path):
    f = tmp_path / 'g.yaml'
    f.write_text('grid: {speed_mps: [4.0, 6.0, 8.0], tilt: [none, driver]}\n'
                 'fixed: {duration_s: 2.0}\n')
    points = sweep.load_plan(f)
    assert len(points) == 6
    assert points[1] == {'duration_s': 2.0, 'speed_mps': 4.0, 'tilt': 'driver'}
    assert sweep.swept_axes(points) == ['speed_mps', 'tilt']


def test_latin_hypercube_has_one_point_per_stratum(tmp_path):
    f = tmp_path / 'lh.yaml'
    f.write_text('latin_hypercube: {points: 50, seed: 3}\n'
                 'ranges: {speed_mps: [4.0, 9.0], effect.driver_lean.offset_m: [0.0, 0.05]}\n'
                 'choices: {tilt: [none, driver]}\n')
    points = sweep.load_plan(f)
    assert len(points) == 50
    for axis, (lo, hi) in (('speed_mps', (4.0, 9.0)), ('effect.driver_lean.offset_m', (0, 0.05))):
        strata = np.floor((np.array([p[axis] for p in points]) - lo) / (hi - lo) * 50)
        assert sorted(strata) == list(range(50)), axis
    assert sum(p['tilt'] == 'none' for p in points) == 25
    assert sweep.load_plan(f) == points                  # the plan is a function of the file


@pytest.mark.parametrize('text, why', [
    ('grid: {speeed: [1.0]}\n', 'unknown axis'),
    ('grid: {speed_mps: []}\n', 'expected axis'),
    ('latin_hypercube: {points: 0}\nranges: {speed_mps: [1, 2]}\n', 'points >= 1'),
    ('nothing: 1\n', 'grid: or a latin_hypercube'),
])
def test_bad_grid_files_say_why(tmp_path, text, why):
    f = tmp_path / 'bad.yaml'
    f.write_text(text)
    with pytest.raises(sweep.SweepError, match=why):
        sweep.load_plan(f)


def test_vehicle_axes_become_a_vehicle_file_over_the_paper_tables():
    doc = sweep._vehicle_doc({'vehicle.bodies.m_b2.mass_kg': 150.0,
                              'vehicle.tires.W2.stiffness_npm': 1.0e5, 'speed_mps': 5.0})
    assert doc == {'base': 'ipm', 'bodies': [{'name': 'm_b2', 'mass_kg': 150.0}],
                   'tires': [{'name': 'W2', 'stiffness_npm': 1.0e5}]}
    from ntv_sim import vehicle
    v = vehicle.from_data(doc)
    assert next(b for b in v.data['bodies'] if b['name'] == 'm_b2')['mass_kg'] == 150.0
    with pytest.raises(sweep.SweepError, match="no entry 'm_b99'"):
        sweep._vehicle_doc({'vehicle.bodies.m_b99.mass_kg': 1.0})


def test_an_interrupted_sweep_resumes_without_redoing_points(tmp_path):
    points = [{'duration_s': 1.0, 'speed_mps': v, 'seed': 0} for v in (4.0, 6.0, 8.0)]
    full = sweep.run_sweep('ipm', 'slalom', 'max_roll_rad', points, tmp_path / 'a', None)
    assert [r['params'] for r in full] == points
    assert all(set(r['metric']) == {'m_b1', 'm_b2'} for r in full)
    stream = tmp_path / 'a' / 'runs.jsonl'
    lines = stream.read_text().splitlines()
    stream.write_text('\n'.join(lines[:2]) + '\n{"index": 1, "met')   # killed mid-write
    ran = []
    again = sweep.run_sweep('ipm', 'slalom', 'max_roll_rad', points, tmp_path / 'a', None,
                            progress=ran.append)
    assert again == full
    assert ran == [1, 1, 1]          # one point found done, two run again
    other = [dict(p, seed=1) for p in points]
    with pytest.raises(sweep.SweepError, match='holds another sweep'):
        sweep.run_sweep('ipm', 'slalom', 'max_roll_rad', other, tmp_path / 'a', None)
    assert json.loads(stream.read_text().splitlines()[0])['points'] == 3
