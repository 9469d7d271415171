"""Flags that ``optimize`` and ``sweep`` share with ``sb3-nfhiql train``, with the same names and meanings."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from sb3_nfhiql.cli_checks import DEFAULT_ENV, add_debug  # noqa: F401 - the same flag and default as `train`


def add_yaml_flags(p: argparse.ArgumentParser) -> None:
    """``-conf``, ``--preset``, ``-params``: where the hyperparameters come from, as for ``train``.

    :param p: a subcommand's parser
    """
    p.add_argument("-conf", "--conf-file", default=None,
                   help="YAML hyperparameters (default zoo_configs/ALGO.yml; sweep: also a folder of ALGO.yml files)")
    p.add_argument("--preset", default=None, help="entry ENV@PRESET of the YAML file (cpu, authors)")
    p.add_argument("-params", "--hyperparams", type=str, nargs="+", default=None,
                   help="key:value overrides of the YAML entry")


def add_eval_flags(p: argparse.ArgumentParser) -> None:
    """The run and evaluation flags of ``train``: ``-f``, ``--device``, ``--threads``, ``--eval-episodes``,
    ``--n-eval-envs``, ``--eval-env-kwargs``, ``-v``, ``--debug``.

    :param p: a subcommand's parser
    """
    p.add_argument("-f", "--log-folder", default="logs", help="root of the runs")
    p.add_argument("--device", default=None, choices=["auto", "cpu", "cuda"], help="torch device")
    p.add_argument("--eval-episodes", type=int, default=None,
                   help="episodes per evaluation task (default: the YAML entry's eval_episodes, else 10)")
    p.add_argument("--n-eval-envs", type=int, default=None,
                   help="envs per evaluation task (default: one per episode, up to 10)")
    p.add_argument("--eval-env-kwargs", type=str, nargs="*", default=None, help="key:value passed to the eval env")
    p.add_argument("-v", "--verbose", type=int, default=1, help="0: quiet, 1: one line per finished trial or run")
    add_debug(p)


def run_standalone(fn: Callable[[], Any], prog: str, debug: bool) -> int:
    """Run a subcommand outside ``sb3-nfhiql`` (``python -m sb3_nfhiql.tune.optimize``) with the CLI's error rule
    (:func:`sb3_nfhiql.cli_checks.run_reporting_errors`): an input error is one line on stderr and exit status 2,
    unless ``--debug`` or ``SB3_NFHIQL_DEBUG`` is set.

    :param fn: the command
    :param prog: program name for the message
    :param debug: re-raise instead
    """
    from sb3_nfhiql.cli_checks import debug_requested, run_reporting_errors

    def command() -> int:
        fn()
        return 0

    return run_reporting_errors(command, prog, debug_requested(debug))


def standalone_main(
    command: str,
    add_parser: Callable[[Any], Any],
    run: Callable[[argparse.Namespace], Any],
    argv: Sequence[str] | None,
) -> int:
    """``python -m sb3_nfhiql.tune.COMMAND FLAGS``: one subcommand on its own, parsed and run as ``sb3-nfhiql``
    would.

    :param command: ``"optimize"`` or ``"sweep"``
    :param add_parser: the module's ``add_parser``
    :param run: the module's ``run``
    :param argv: the flags (default ``sys.argv[1:]``)
    """
    prog = f"python -m sb3_nfhiql.tune.{command}"
    parser = argparse.ArgumentParser(prog=prog)
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args([command, *(sys.argv[1:] if argv is None else argv)])
    return run_standalone(lambda: run(args), prog, getattr(args, "debug", False))
