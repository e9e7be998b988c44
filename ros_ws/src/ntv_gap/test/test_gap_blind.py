"""A small blind subset through bags (the full 60-case suite runs outside make test)."""
from ntv_gap import blind


def test_case_plan_split():
    plan = blind.case_plan(60, 3)
    kinds = [c['kind'] for c in plan]
    assert kinds.count('in') == 40 and kinds.count('null') == 10 and kinds.count('out') == 10
    assert {c['level'] for c in plan if c['kind'] == 'in'} == {'low', 'high'}


def test_one_null_case_end_to_end(tmp_path):
    case = blind.case_plan(6, 1)[4]
    assert case['kind'] == 'null'
    res = blind.summarize([blind.run_case(case, str(tmp_path))])
    assert res['cases'] == 1
    r = res['results'][0]
    # the truth has no effect: the diagnosis names none of the library (at worst a false
    # alarm, 'unexplained'), and the score says so
    assert r['verdict'] in ('none', 'unexplained') and r['set'] == [], r['reason']
    assert not r['wrong_effect'] and r['hit'] == (r['verdict'] == 'none')


def test_compound_cases_leave_the_single_cases_as_they_were():
    plain, more = blind.case_plan(12, 5), blind.case_plan(12, 5, compound=4)
    assert more[:12] == plain
    comp = more[12:]
    assert [len(c['effects']) for c in comp] == [2, 3, 2, 3]
    for c in comp:
        assert c['kind'] == 'compound' and len(set(c['effects'])) == len(c['effects'])
        assert set(c['effects']) <= set(blind.fx.EFFECT_NAMES)
        assert set(c['levels']) <= {'low', 'high'} and c['effect'] == '+'.join(c['effects'])


def _scored(named):
    case = {'kind': 'compound', 'effect': 'road_roughness+joint_friction',
            'effects': ['road_roughness', 'joint_friction'], 'verdict': 'road_roughness',
            'set': [], 'verdict_effects': [{'effect': e, 'set': list(m)} for e, m in named]}
    return blind._score(case)


def test_compound_score_every_true_effect_named_and_extra_effects():
    assert _scored([('road_roughness', ()), ('joint_friction', ())]) == {
        'hit': True, 'wrong_effect': False, 'named_true': ['joint_friction', 'road_roughness']}
    # one missing; one named that is not in the truth
    assert _scored([('road_roughness', ())])['hit'] is False
    got = _scored([('road_roughness', ()), ('joint_friction', ()), ('driver_lean', ())])
    assert got['hit'] and got['wrong_effect']
    # in a set of two: named; in a set of three: not
    assert _scored([('road_roughness', ()),
                    ('mass_error', ('mass_error', 'joint_friction'))])['hit']
    assert not _scored([('road_roughness', ()), ('mass_error', (
        'mass_error', 'joint_friction', 'driver_lean'))])['hit']
    # nothing named (none, unexplained): no hit, no extra effect
    assert _scored([]) == {'hit': False, 'wrong_effect': False, 'named_true': []}


def test_truth_friction_is_its_stribeck_law():
    # the compiled plugin against the law written plainly, strut by strut, at states
    # around the rest state with strut rates through the Stribeck range (0-0.1 m/s)
    import math

    import numpy as np

    from ntv_sim import vehicle
    model = vehicle.load().model
    f_c = 120.0
    plug = blind.stribeck_plugin(model, f_c)
    ratio, v_s, v_eps = blind.STRIBECK
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = model.q0 + rng.normal(0.0, 0.01, model.q0.size)
        qd = rng.normal(0.0, 0.05, q.size)
        want = np.zeros(q.size)
        for (i, j), si, sj in zip(model.sp_b, model.sp_si, model.sp_sj):
            ri = np.array([[math.cos(q[3 * i + 2]), -math.sin(q[3 * i + 2])],
                           [math.sin(q[3 * i + 2]), math.cos(q[3 * i + 2])]]) @ si
            rj = np.array([[math.cos(q[3 * j + 2]), -math.sin(q[3 * j + 2])],
                           [math.sin(q[3 * j + 2]), math.cos(q[3 * j + 2])]]) @ sj
            d = q[3 * j:3 * j + 2] + rj - q[3 * i:3 * i + 2] - ri
            u = d / np.linalg.norm(d)
            vi = qd[3 * i:3 * i + 2] + qd[3 * i + 2] * np.array([-ri[1], ri[0]])
            vj = qd[3 * j:3 * j + 2] + qd[3 * j + 2] * np.array([-rj[1], rj[0]])
            rate = float(u @ (vj - vi))
            mag = (f_c + (ratio - 1.0) * f_c * math.exp(-(rate / v_s) ** 2)) * math.tanh(
                rate / v_eps)
            force = -mag * u                               # on j, against the extension
            want[3 * j:3 * j + 2] += force
            want[3 * j + 2] += rj[0] * force[1] - rj[1] * force[0]
            want[3 * i:3 * i + 2] -= force
            want[3 * i + 2] -= ri[0] * force[1] - ri[1] * force[0]
        got = plug(0.0, q, qd)
        assert np.abs(want).max() > 10.0
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)


def test_truth_path_moments_are_their_laws():
    # the compiled out-of-library plugins against their laws written plainly
    import math

    import numpy as np
    times = np.linspace(0.0, 12.0, 1201)
    signal = np.sin(times) + 2.0
    f = blind._moment_of_path
    for t in (0.0, 3.3333, 11.99):
        x = float(np.interp(t, times, signal))
        assert math.isclose(f(t, np.zeros(24), np.zeros(24), (times, signal, 2.5, 1.0, 2))[2],
                            2.5 * x, rel_tol=1e-14)
        assert math.isclose(f(t, np.zeros(24), np.zeros(24), (times, signal, 0.6, 2.0, 5))[5],
                            0.6 * x * x, rel_tol=1e-14)
    edges, amp, w, zeta = np.array([2.0, 3.5, 5.0]), 60.0, 2 * np.pi * 4.0, 0.08
    for t in (1.0, 2.7, 4.1, 9.0):
        want = sum((-1) ** k * amp * math.exp(-zeta * w * (t - e)) * math.sin(w * (t - e))
                   for k, e in enumerate(edges) if t >= e)
        got = blind._torsion_transients(t, np.zeros(24), np.zeros(24), (edges, amp, w, zeta, 2))
        assert abs(got[2] - want) <= 1e-12 * amp and np.count_nonzero(got) == (t >= 2.0)
