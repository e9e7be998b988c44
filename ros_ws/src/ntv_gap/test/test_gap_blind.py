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
