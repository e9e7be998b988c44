"""Property-based: the ``ntv`` command line over generated arguments (hypothesis).

Each case runs :func:`ntv_tools.cli.main` in this process (a traceback on the CLI is an
exception escaping it) with arguments drawn from each verb's space: numbers of every
kind as text ('nan', '-inf', '1e309', '-0', 'x'), good and bad choices, effects files
with generated contents, bags damaged at a random byte and then repaired. Properties:

* no exception escapes; the exit status is 0, 2 (bad input: one line on stderr) or 3
  (ran, but the result is cut short: rolled over, disk full);
* every number in a JSON the verb writes, and every number it prints, is finite;
* ``ntv bag repair`` of any damaged bag leaves one that the plain rosbags Reader opens,
  with the messages the project's reader recovers; forces, compare and check on it obey
  the two rules above.
"""
from contextlib import redirect_stderr, redirect_stdout
import io
import json
import math
from pathlib import Path
import re
import shutil
import tempfile

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from ntv_tools import cli

numbers = st.one_of(
    st.sampled_from(['nan', '-nan', 'inf', '-inf', '1e309', '-0', '0', 'x', '', '1e-320',
                     '3', '-3', '0.35', '-0.35', '0.2', '60', '1e6', '1e12']),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.integers(-10 ** 20, 10 ** 20).map(str))
small_durations = st.sampled_from(['0.05', '0.1', '0.2', '0.3'])
NON_FINITE = re.compile(r'(?<![\w.])[-+]?(nan|inf|infinity)(?![\w])', re.IGNORECASE)


def run(argv: list[str]) -> tuple[int, str, str]:
    """Exit status, stdout, stderr of ``ntv argv`` in this process."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = cli.main([str(a) for a in argv])
        except SystemExit as e:                      # argparse: usage errors, --help
            code = e.code if isinstance(e.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def finite_json(value) -> bool:
    if isinstance(value, dict):
        return all(finite_json(v) for v in value.values())
    if isinstance(value, list):
        return all(finite_json(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)


def check(argv: list[str], json_path: Path | None = None) -> int:
    code, out, err = run(argv)
    assert code in (0, 2, 3), (argv, code, err[-2000:])
    lines = [ln for ln in err.splitlines() if ln.strip() and 'Warning' not in ln
             and not ln.startswith(' ')]
    if code == 2 and argv[0] != 'check':   # ntv check: 2 = some verb cannot use the bag
        assert len(lines) == 1, (argv, err)
    assert not NON_FINITE.search(out), (argv, out)
    if json_path is not None and json_path.exists():
        text = json_path.read_text()
        assert 'NaN' not in text and 'Infinity' not in text, (argv, text[:2000])
        assert finite_json(json.loads(text)), argv
    return code


@pytest.fixture(scope='module')
def work():
    """A scratch directory and a 2 s slalom bag made once for the module."""
    d = Path(tempfile.mkdtemp(prefix='ntv-cli-props-'))
    assert run(['sim', '--duration', '2', '--out', d / 'bag'])[0] == 0
    yield d
    shutil.rmtree(d, ignore_errors=True)


def _fresh(work: Path, name: str) -> Path:
    p = work / name
    if p.exists():
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    return p


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(['equilibrium', 'rollover']), numbers, numbers, st.booleans())
def test_equilibrium_and_rollover(work, verb, theta, road, with_road):
    js = _fresh(work, 'eq.json')
    argv = [verb, '--theta-d', theta, '--json', js]
    if with_road and verb == 'equilibrium':
        argv += ['--road-height', road]
    check(argv, js)


effects_templates = st.sampled_from([
    'effects: [{name: joint_friction, params: {strut_coulomb_n: V}}]',
    'effects: [{name: road_roughness, params: {gd_n0_m3: 6.4e-5, seed: V}}]',
    'effects: [{name: mass_error, params: {m_b2_relative: V}}]',
    'effects: [{name: accel_bias, params: {chassis_y_mps2: V}}]',
    'effects: [{name: bogus}]', 'effects: 3', '[1, 2', 'plugins: [{path: nope.py}]',
    'road_profile: {path: road.py, function: road, params: {h: V}}',
    'plugins: [{path: road.py, function: force, params: {k: V}}]'])


sane_speeds = st.sampled_from(['0', '4', '8', '12', '15', '30', '69.9'])


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(['ipm', 'ipm', 'ipm', 'trike', 'flue', 'bogus']),
       st.sampled_from([None, None, None, 'slalom', 'elk', 'turn', 'steer', 'x']),
       st.one_of(sane_speeds, sane_speeds, numbers),
       st.one_of(small_durations, small_durations, numbers),
       st.sampled_from(['driver', 'none', 'controller', 'sideways']),
       st.one_of(st.none(), st.none(), st.tuples(effects_templates, numbers)),
       st.one_of(st.integers(0, 5).map(str), numbers),
       st.booleans())
def test_sim(work, model, scenario, speed, duration, tilt, effects, seed, mirror):
    (work / 'road.py').write_text(
        'import numpy as np\n'
        'def road(s, tire, p):\n    return np.full_like(np.asarray(s, float), float(p["h"]))\n'
        'def force(t, q, qd, p):\n    return np.full(24, float(p["k"]))\n')
    js = _fresh(work, 'sim.json')
    argv = ['sim', '--model', model, '--speed', speed, '--duration', duration,
            '--tilt', tilt, '--seed', seed, '--out', _fresh(work, 'sim_bag'), '--json', js]
    if scenario:
        argv += ['--scenario', scenario]
    if mirror:
        argv.append('--mirror')
    if effects:
        template, value = effects
        (work / 'fx.yaml').write_text(template.replace('V', value or '0'))
        argv += ['--effects', work / 'fx.yaml']
    code = check(argv, js)
    if code == 3:       # cut short: the JSON says why and when
        out = json.loads(js.read_text())
        assert out['status'] in ('rolled_over', 'left_model_validity') and out['status_reason']


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(['forces', 'compare', 'check']), st.data())
def test_reading_verbs_with_generated_options(work, verb, data):
    js = _fresh(work, 'read.json')
    argv = [verb, work / 'bag', '--json', js]
    if verb == 'forces':
        argv += data.draw(st.sampled_from([[], ['--method', 'paper'], ['--zero-phase'],
                                           ['--method', 'magic']]))
    elif verb == 'check':
        remaps = data.draw(st.lists(st.sampled_from([
            '/ntv/odom:=/ntv/odom', '/a:=/ntv/odom', '/ntv/imu/body:=/ntv/imu/chassis',
            'x', ':=', '/ntv/steering:=/other']), max_size=2))
        argv += [a for r in remaps for a in ('--remap', r)]
        argv += data.draw(st.sampled_from([[], ['--tilt-joint', 'tilt_joint'],
                                           ['--tilt-joint', 'nope']]))
    check(argv, js)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(['truncate', 'flip', 'zero']), st.floats(0.0, 1.0), st.integers(0, 255),
       st.sampled_from(['forces', 'compare', 'check']))
def test_repair_of_any_damaged_bag_is_read_by_every_reader(work, damage, where, byte, verb):
    from rosbags.rosbag2 import Reader

    from ntv_bag.errors import BagReadError
    from ntv_bag.reader import bag_info
    bag = _fresh(work, 'damaged')
    shutil.copytree(work / 'bag', bag)
    f = bag / 'bag.mcap'
    data = bytearray(f.read_bytes())
    at = min(len(data) - 1, int(where * len(data)))
    if damage == 'truncate':
        data = data[:at]
    elif damage == 'flip':
        data[at] ^= 1 << (byte % 8)
    else:
        data[at:at + 64] = bytes(len(data[at:at + 64]))
    (bag / 'bag.mcap').write_bytes(bytes(data))
    try:
        recovered = bag_info(bag)['message_count']
    except BagReadError:
        recovered = None                             # not even an MCAP header left
    js = _fresh(work, 'repair.json')
    code = check(['bag', 'repair', bag, '--json', js], js)
    if code != 0:
        assert recovered is None or recovered == 0
        return
    with Reader(bag) as r:
        count = r.message_count
        assert sum(1 for _ in r.messages()) == count
    assert bag_info(bag)['damage'] is None
    assert sum(json.loads(js.read_text())['messages'].values()) == count
    check([verb, bag, '--json', _fresh(work, 'after.json')], work / 'after.json')


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(['gap', 'record', 'replay', 'bag']), st.data())
def test_verbs_refusing_bad_input_before_they_start(work, verb, data):
    if verb == 'gap':
        argv = data.draw(st.sampled_from([
            ['gap', 'diagnose', '--fit', work / 'bag', '--holdout', work / 'bag'],
            ['gap', 'diagnose', '--fit', work / 'bag', '--holdout', work / 'none'],
            ['gap', 'diagnose', '--fit', work / 'bag'],
            ['gap', 'blind', '--cases', data.draw(st.integers(-3, 0).map(str))],
            ['gap', 'blind', '--cases', 'x'], ['gap']]))
    elif verb == 'record':
        argv = ['record', '--out', work / 'bag'] + data.draw(st.sampled_from(
            [[], ['--flush-period', data.draw(numbers)], ['--storage', 'zip']]))
    elif verb == 'replay':
        argv = ['replay', data.draw(st.sampled_from([work / 'none', work / 'road.py']))]
        argv += data.draw(st.sampled_from([[], ['--rate', data.draw(numbers)],
                                           ['--start-offset', data.draw(numbers)]]))
    else:
        argv = data.draw(st.sampled_from([['bag'], ['bag', 'repair'],
                                          ['bag', 'repair', work / 'none'],
                                          ['bag', 'repair', work / 'road.py']]))
    code = check(argv)
    assert code == 2, argv
