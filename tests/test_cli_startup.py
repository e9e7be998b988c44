"""`ntv` imports only the module of the verb it runs (ntv_tools.cli: start-up time)."""
import argparse
import subprocess
import sys

from ntv_tools import cli


def _helps(parser: argparse.ArgumentParser) -> dict[str, str]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {c.dest: c.help for c in sub._choices_actions}


def test_listed_help_is_each_verb_modules_own():
    # `ntv --help` shows VERBS' lines; with every module imported it shows theirs
    assert _helps(cli.build_parser()) == {v: h for v, (_, h) in cli.VERBS.items()}
    assert _helps(cli.build_parser('')) == _helps(cli.build_parser())


def _imported_after(argv: list[str]) -> set[str]:
    code = ('import sys\nfrom ntv_tools import cli\n'
            f'try:\n    cli.main({argv!r})\nexcept SystemExit:\n    pass\n'
            'print(" ".join(sorted(sys.modules)))')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120, check=True)
    return set(res.stdout.split())


def test_help_imports_no_verb_module_and_a_verb_only_its_own():
    mods = _imported_after(['--help'])
    assert not {m for m in mods if m.startswith('ntv_tools.verb_')}
    assert not {'numpy', 'scipy', 'numba'} & mods
    mods = _imported_after(['bag', '--help'])
    assert {m for m in mods if m.startswith('ntv_tools.verb_')} == {'ntv_tools.verb_bag'}
