"""The `ntv` command line: argparse subcommands, one error boundary at the top.

A verb lives in its own module that exposes ``add_parser(subparsers)``; that function
adds its subparser and calls ``set_defaults(func=run)`` where ``run(args) -> int``
returns the exit code. To add a verb, add it to ``VERBS`` with its module and the
one-line help its ``add_parser`` gives.

Start-up: the verb modules import numpy, scipy and numba (about 3 s), so ``main`` imports
only the module of the verb on its command line; the others appear in ``ntv --help``
from ``VERBS`` alone. ``build_parser()`` without a verb imports them all (tests check
that each one's help is the one listed here).
"""
import argparse
import importlib
import sys

# verb -> (module that registers it, its one-line help in `ntv --help`)
VERBS: dict[str, tuple[str, str]] = {
    'equilibrium': ('ntv_tools.verb_equilibrium', 'static equilibrium of a vehicle model'),
    'sim': ('ntv_tools.verb_sim',
            'simulate a seed vehicle through a scenario and write a bag'),
    'forces': ('ntv_tools.verb_forces', 'estimate the ground forces on each tire over a bag'),
    'compare': ('ntv_tools.verb_compare',
                "the paper's verification: model roll from measured inputs vs measured roll"),
    'bench': ('ntv_tools.verb_bench', 'performance figures with same-run baselines'),
    'record': ('ntv_tools.verb_record', 'record topics from the ROS graph into a bag'),
    'replay': ('ntv_tools.verb_replay',
               'publish a bag on the ROS graph with its original timing'),
    'rollover': ('ntv_tools.verb_rollover',
                 'quasi-static rollover thresholds a_l/g, seed 000 Appendix A'),
    'gap': ('ntv_tools.verb_gap', 'sim-to-real gap diagnosis'),
    'check': ('ntv_tools.verb_check',
              'can forces, compare and gap diagnose use this recording?'),
    'sweep': ('ntv_tools.verb_sweep',
              'many simulations over a grid of parameters, one metric each'),
    'bag': ('ntv_tools.verb_bag', 'bag maintenance (repair)'),
}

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


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """The parser with every verb of VERBS registered by its module, or, given ``verb``,
    that one by its module and the others by name and help only (module docstring)."""
    parser = _OneLineErrorParser(
        prog='ntv',
        description='Narrow tilting vehicle stack: simulate, estimate ground forces, '
                    'control tilt, replay and record bags, diagnose the sim-to-real gap.')
    subparsers = parser.add_subparsers(
        dest='verb', required=True, parser_class=_OneLineErrorParser)
    for name, (module_name, help_text) in VERBS.items():
        if verb is None or name == verb:
            importlib.import_module(module_name).add_parser(subparsers)
        else:
            subparsers.add_parser(name, help=help_text)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script `ntv`; returns the process exit code."""
    argv = sys.argv[1:] if argv is None else argv
    # the top-level parser has no options but --help, so a verb is the first argument
    verb = argv[0] if argv and argv[0] in VERBS else ''
    parser = build_parser(verb)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KNOWN_ERRORS as exc:
        print(f'ntv {args.verb}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
