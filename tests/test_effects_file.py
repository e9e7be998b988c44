"""`ntv sim --effects FILE`: plugins and a road profile exactly as CONTRACT.md describes."""
import json
import subprocess
import textwrap

import numpy as np


def test_plugin_and_road_profile_change_the_run(ws_env, tmp_path):
    (tmp_path / 'my_effect.py').write_text(textwrap.dedent("""
        import numpy as np
        def push(t, q, qd, params):
            f = np.zeros(24)
            f[3 * 1 + 2] = params['torque_nm']      # a roll torque on m_b2
            return f
    """))
    (tmp_path / 'my_road.py').write_text(textwrap.dedent("""
        import math
        def bump(s, tire, params):                  # scalar-only on purpose (math.sin)
            return params['h_m'] * math.sin(s) if tire == 'W3' else 0.0
    """))
    (tmp_path / 'fx.yaml').write_text(textwrap.dedent("""
        plugins: [{path: my_effect.py, function: push, params: {torque_nm: 30.0}}]
        road_profile: {path: my_road.py, function: bump, params: {h_m: 0.005}}
    """))
    out = {}
    for name, extra in (('nominal', []), ('effects', ['--effects', str(tmp_path / 'fx.yaml')])):
        j = tmp_path / f'{name}.json'
        p = subprocess.run(['ntv', 'sim', '--speed', '5.5', '--tilt', 'none', '--noise', 'off',
                            '--duration', '3', '--out', str(tmp_path / name), '--json', str(j),
                            *extra], env=ws_env, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        out[name] = json.loads(j.read_text())
    from ntv_ingest.recording import read_recording
    truth = {name: read_recording(tmp_path / name).truth for name in out}
    # straight: the first clothoid starts at 14 m (2.55 s), its curvature smoothed over
    # the tires' relaxation length (ipm.yaml course.relaxation_m) from ~12.5 m (2.3 s)
    lead_in = (truth['nominal']['t'] > 1.0) & (truth['nominal']['t'] < 2.0)
    # a steady +30 N m roll torque on m_b2 leans the straight-running vehicle to the right
    shift = (truth['effects']['body_roll'][lead_in].mean(0)
             - truth['nominal']['body_roll'][lead_in].mean(0))
    assert np.all(shift > 1e-3), shift
    # a 5 mm sine under the left tire (W3) makes its load vary (the body follows the slow
    # 0.9 Hz wave almost quasi-statically: a few N); on the flat road it is steady
    w3 = truth['nominal']['tire_names'].index('W3')
    std = {k: truth[k]['tire_normal_force'][lead_in, w3].std() for k in truth}
    assert std['nominal'] < 1e-6 and std['effects'] > 1.0, std
    assert out['effects']['max_constraint_violation'] < 1e-8


def test_unknown_effect_is_one_line(ws_env, tmp_path):
    (tmp_path / 'fx.yaml').write_text('effects: [{name: gremlins, params: {}}]\n')
    p = subprocess.run(['ntv', 'sim', '--effects', str(tmp_path / 'fx.yaml'), '--out',
                        str(tmp_path / 'b')], env=ws_env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and 'gremlins' in lines[0]
