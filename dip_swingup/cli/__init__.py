"""The ``dip-swingup`` command line: thin wrappers over the package's functions.

One module per command group (:mod:`~dip_swingup.cli.info`, :mod:`~dip_swingup.cli.solve`,
:mod:`~dip_swingup.cli.bench`, :mod:`~dip_swingup.cli.rl`). Each subcommand has an
``_add_<name>_parser(subparsers)`` that declares its arguments and a ``_run_<name>(args) -> int``
that does the work and returns the exit code. Heavy imports happen inside the runners so ``dip-swingup --help`` is
quick.
"""

from __future__ import annotations

import argparse
import os
import sys

from dip_swingup.cli.bench import (_add_robustness_parser, _add_track_parser, _run_robustness,
                                   _run_track)
from dip_swingup.cli.info import (_add_controllers_parser, _add_info_parser, _run_controllers,
                                  _run_info)
from dip_swingup.cli.rl import _add_eval_rl_parser, _add_train_rl_parser, _run_eval_rl, _run_train_rl
from dip_swingup.cli.solve import (_add_library_parser, _add_solve_parser, _add_sweep_parser,
                                   _run_library, _run_solve, _run_sweep)

__all__ = ["main", "build_parser"]


_COMMANDS = {
    "info": (_add_info_parser, _run_info),
    "controllers": (_add_controllers_parser, _run_controllers),
    "track": (_add_track_parser, _run_track),
    "robustness": (_add_robustness_parser, _run_robustness),
    "solve": (_add_solve_parser, _run_solve),
    "sweep": (_add_sweep_parser, _run_sweep),
    "library": (_add_library_parser, _run_library),
    "train-rl": (_add_train_rl_parser, _run_train_rl),
    "eval-rl": (_add_eval_rl_parser, _run_eval_rl),
}


def build_parser() -> argparse.ArgumentParser:
    """The ``dip-swingup`` argument parser, one subcommand per entry of the command groups."""
    parser = argparse.ArgumentParser(
        prog="dip-swingup",
        description="Optimal swing-up of a double inverted pendulum on a cart.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add_parser, _ in _COMMANDS.values():
        add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Run ``dip-swingup`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    args = build_parser().parse_args(argv)
    _, run = _COMMANDS[args.command]
    try:
        return run(args)
    except BrokenPipeError:
        # The reader (e.g. `| head`) left early: stop quietly, as Unix tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
