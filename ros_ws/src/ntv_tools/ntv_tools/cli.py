"""The `ntv` command line: argparse subcommands, one error boundary at the top.

A verb lives in its own module that exposes ``add_parser(subparsers)``; that function
adds its subparser and calls ``set_defaults(func=run)`` where ``run(args) -> int``
returns the exit code. To add a verb, append its module name to ``VERB_MODULES``.
"""
import argparse
import importlib
import sys

# Modules that register verbs (see the module docstring). Empty until verbs land.
VERB_MODULES: tuple[str, ...] = (
    'ntv_tools.verb_equilibrium', 'ntv_tools.verb_sim', 'ntv_tools.verb_forces',
    'ntv_tools.verb_compare', 'ntv_tools.verb_bench',
    'ntv_tools.verb_record', 'ntv_tools.verb_replay', 'ntv_tools.verb_rollover',
    'ntv_tools.verb_gap', 'ntv_tools.verb_check', 'ntv_tools.verb_sweep',
    'ntv_tools.verb_bag')

# Errors that mean bad input or a bad file, not a bug: one line on stderr, exit 2.
# (python-control's and the project's own errors subclass ValueError.)
KNOWN_ERRORS = (ValueError, OSError)


class _OneLineErrorParser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line on stderr and exit status 2.

    argparse prints the whole usage block before the message; the contract asks for a
    one-line reason, which scripts and tests can read.
    """

    def error(self, message: str):
        self.exit(2, f'{self.prog}: error: {message}\n')


def build_parser() -> argparse.ArgumentParser:
    """Return the parser with every verb of VERB_MODULES registered."""
    parser = _OneLineErrorParser(
        prog='ntv',
        description='Narrow tilting vehicle stack: simulate, estimate ground forces, '
                    'control tilt, replay and record bags, diagnose the sim-to-real gap.')
    subparsers = parser.add_subparsers(
        dest='verb', required=True, parser_class=_OneLineErrorParser)
    for module_name in VERB_MODULES:
        importlib.import_module(module_name).add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script `ntv`; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KNOWN_ERRORS as exc:
        print(f'ntv {args.verb}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
