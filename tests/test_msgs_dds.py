"""The workspace as a user meets it: ntv_msgs over real DDS between processes, and `ntv`."""
import json
from pathlib import Path
import subprocess

import pytest

# Not imported from conftest: under --import-mode=importlib it is not on sys.path.
REPO = Path(__file__).resolve().parents[1]
WS_INSTALL = REPO / 'ros_ws' / 'install'

PING = str(REPO / 'tools' / 'groundforces_ping.py')

# Every verb the contract names (shared/CONTRACT.md, "Command line"); `gap` carries
# `diagnose` and `blind` as its own subcommands.
CONTRACT_VERBS = {
    'equilibrium', 'sim', 'forces', 'compare', 'gap', 'sweep', 'replay', 'record', 'rollover',
    'bench', 'check',
}
# Verbs beyond the contract's: `bag repair BAG` finishes a damaged bag (a killed
# recorder, a full disk) so that any rosbag2 reader opens it, which the contract promises
# of every bag ("Topics") but names no verb for. Kept out of CONTRACT_VERBS on purpose.
EXTRA_VERBS = {'bag'}


def test_ntv_msgs_installed():
    prefix = WS_INSTALL / 'ntv_msgs'
    assert prefix.is_dir()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'ntv_msgs').is_file()
    for name in ('GroundForces', 'VehicleTruth', 'TiltCommand'):
        assert (prefix / 'share' / 'ntv_msgs' / 'msg' / f'{name}.msg').is_file()
    # The C typesupport libraries rclpy loads to (de)serialize the messages.
    assert list((prefix / 'lib').glob('libntv_msgs__rosidl_typesupport_c.so'))


@pytest.mark.timeout(120)
def test_groundforces_between_two_processes(ws_env, venv_python):
    """A talker process publishes a known GroundForces; a listener process gets it intact."""
    listener = subprocess.Popen(
        [venv_python, PING, 'listen', '--timeout', '60'],
        env=ws_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    talker = subprocess.Popen(
        [venv_python, PING, 'talk', '--duration', '60'],
        env=ws_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        out, err = listener.communicate(timeout=90)
    finally:
        talker.terminate()
        talker.wait(timeout=30)
        if listener.poll() is None:
            listener.kill()
    assert listener.returncode == 0, f'listener failed: {err}'
    lines = out.splitlines()
    assert len(lines) == 1, out
    got = json.loads(lines[0])

    # Values written independently of groundforces_ping.known_message(): a wrong field,
    # a lost stamp or a float cut to 32 bits shows here.
    assert got['header']['stamp'] == {'sec': 1234, 'nanosec': 567_890_000}
    assert got['header']['frame_id'] == 'base_link'
    assert got['front'] == {'x': 1.5, 'y': -2.25, 'z': 812.0}
    assert got['rear'] == {'x': 0.5, 'y': 0.25, 'z': 640.125}
    assert got['right'] == {'x': 0.0, 'y': -7.75, 'z': 0.0}
    assert [got['f1'], got['f2'], got['f3'], got['f4']] == [101.0, 202.0, 303.0, -404.0]
    assert got['heave'] == -0.0125 and got['l_mo'] == 0.375 and got['theta_d'] == 0.2
    assert [got['front_contact'], got['right_contact']] == [True, False]
    assert got['method'] == 'paper'
    assert got['status'] == 1  # STATUS_TIRE_LIFTED


def _run(args, env, **kwargs):
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=60, **kwargs)


def _registered_verbs(env, python):
    code = (
        'import argparse\n'
        'from ntv_tools.cli import build_parser\n'
        'p = build_parser()\n'
        'subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]\n'
        'print(" ".join(sorted(subs[0].choices)) if subs else "")\n')
    res = _run([python, '-c', code], env)
    assert res.returncode == 0, res.stderr
    return res.stdout.split()


def test_ntv_help_lists_the_verbs(ws_env, venv_python):
    # `ntv` is found on PATH through the sourced workspace, as a user would call it.
    res = _run(['ntv', '--help'], ws_env)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith('usage: ntv')
    verbs = _registered_verbs(ws_env, venv_python)
    for verb in verbs:
        assert verb in res.stdout
    # No placeholder or misspelt verbs: each one is a verb the contract names, or one
    # of the listed extras (and an extra is not silently a contract verb).
    assert set(verbs) <= CONTRACT_VERBS | EXTRA_VERBS
    assert not EXTRA_VERBS & CONTRACT_VERBS
    res = _run(['ntv', 'bag', '--help'], ws_env)
    assert res.returncode == 0 and 'repair' in res.stdout, res.stderr


def test_every_verb_has_help(ws_env, venv_python):
    # every verb's help in one interpreter of the workspace (each `ntv` start costs ~3 s;
    # the console script itself is the test above)
    code = (
        'import contextlib, io, sys\n'
        'from ntv_tools import cli\n'
        'for verb in sys.argv[1:]:\n'
        '    out = io.StringIO()\n'
        '    try:\n'
        '        with contextlib.redirect_stdout(out):\n'
        '            code = cli.main([verb, "--help"])\n'
        '    except SystemExit as exc:\n'
        '        code = exc.code\n'
        '    ok = code in (0, None) and out.getvalue().startswith("usage: ntv " + verb)\n'
        '    print(verb, "ok" if ok else f"exit {code}: {out.getvalue()[:200]!r}")\n')
    verbs = _registered_verbs(ws_env, venv_python)
    res = _run([venv_python, '-c', code, *verbs], ws_env)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert len(lines) == len(verbs) and all(line.endswith(' ok') for line in lines), res.stdout


def test_ntv_bad_verb_is_one_line_exit_2(ws_env):
    res = _run(['ntv', 'nonsense'], ws_env)
    assert res.returncode == 2
    assert len(res.stderr.splitlines()) == 1, res.stderr
    assert 'nonsense' in res.stderr
    assert res.stdout == ''
