"""`ntv sweep` called exactly as CONTRACT.md writes it (no --out): the contract's JSON keys,
and the results under results/sweep/<grid file name> of the working directory."""
import json
import subprocess


def test_contract_form_runs_and_writes_its_results(ws_env, tmp_path):
    (tmp_path / 'speeds.yaml').write_text('grid: {speed_mps: [5.0, 8.0]}\n'
                                          'fixed: {duration_s: 1.0, tilt: none}\n')
    p = subprocess.run(['ntv', 'sweep', '--model', 'ipm', '--scenario', 'slalom', '--grid',
                        'speeds.yaml', '--metric', 'max_roll_rad', '--workers', '1'],
                       cwd=tmp_path, env=ws_env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    out = tmp_path / 'results' / 'sweep' / 'speeds'
    res = json.loads((out / 'sweep.json').read_text())
    assert {'runs', 'wall_s', 'workers'} <= set(res)
    assert [r['params']['speed_mps'] for r in res['runs']] == [5.0, 8.0]
    assert all(set(r['metric']) == {'m_b1', 'm_b2'} for r in res['runs'])
    assert (out / 'runs.jsonl').is_file() and (out / 'sweep.csv').is_file()
