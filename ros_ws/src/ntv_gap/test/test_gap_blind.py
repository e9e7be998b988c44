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
