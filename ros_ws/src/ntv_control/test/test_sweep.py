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


def test_points_that_run_together_give_each_points_own_result(monkeypatch):
    # run_points steps the points of one topology side by side in the batched kernel
    # (through ntv_sim.run.simulate_runs and ipm_sim.run_batch): each value equals the
    # point's own run_point, noise, seeds, an effect and a vehicle value included
    from ntv_sim.model import batch
    calls = []
    many = batch.integrate_many
    monkeypatch.setattr(batch, 'integrate_many', lambda c, *a, **k: calls.append(len(c))
                        or many(c, *a, **k))
    base = {'duration_s': 1.0, 'tilt': 'driver'}
    params = [dict(base, speed_mps=v, seed=s) for v, s in ((8.0, 0), (6.0, 1), (7.0, 2))]
    params += [dict(base, speed_mps=8.0, **{'effect.driver_lean.offset_m': 0.04}),
               dict(base, speed_mps=8.0, **{'vehicle.bodies.m_b2.mass_kg': 150.0}),
               dict(base, speed_mps=5.0, tilt='none'),
               dict(base, speed_mps=5.0, duration_s=0.5)]
    for metric in ('force_rms_error_n', 'max_roll_rad'):
        tasks = [('ipm', 'slalom', metric, p) for p in params]
        together = sweep.run_points(tasks, threads=1)
        alone = [sweep.run_point(t) for t in tasks]
        assert json.dumps(together) == json.dumps(alone), metric       # NaN included
    # tilt none holds the tilt at zero by the driven row: one topology with the driver's;
    # the shorter run is alone (another length)
    assert calls == [6, 6]


def test_sweep_chunks_keep_the_closed_loop_and_other_models_alone():
    tasks = [('ipm', 'slalom', 'max_roll_rad', {'speed_mps': float(v)}) for v in range(7)]
    tasks += [('ipm', 'slalom', 'max_roll_rad', {'tilt': 'controller'}),
              ('trike', 'elk', 'max_roll_rad', {})]
    chunks = sweep._chunks(list(range(10, 19)), tasks, 2)
    assert [ks for ks, _ in chunks] == [[10, 11, 12, 13], [14, 15, 16], [17], [18]]
