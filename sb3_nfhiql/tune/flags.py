"""Flags that ``optimize`` and ``sweep`` share with ``sb3-nfhiql train``, with the same names and meanings."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Callable

DEFAULT_ENV = "pointmaze-medium-navigate-v0"  # sb3_nfhiql.cli.DEFAULT_ENV, the main job's env


def add_debug(p: argparse.ArgumentParser) -> None:
    """``--debug`` after the subcommand; SUPPRESS so that it does not overwrite one given before it (cli.py's rule).

    :param p: a subcommand's parser
    """
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show the full traceback of an input error (or set SB3_NFHIQL_DEBUG=1)")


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
    """Run a subcommand outside ``sb3-nfhiql`` (``python -m sb3_nfhiql.tune.optimize``) with the CLI's error rule:
    an input error is one line on stderr and exit status 2, unless ``--debug`` or ``SB3_NFHIQL_DEBUG`` is set.

    :param fn: the command
    :param prog: program name for the message
    :param debug: re-raise instead
    """
    try:
        fn()
    except (ValueError, TypeError, KeyError, FileNotFoundError) as exc:
        if debug or os.environ.get("SB3_NFHIQL_DEBUG", "").strip() not in ("", "0"):
            raise
        message = " ".join(str(exc.args[0] if isinstance(exc, KeyError) and exc.args else exc).split())
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2
    return 0
