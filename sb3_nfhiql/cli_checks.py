"""The command line's input checks and one-line errors: a mistake is reported as ``<prog>: error: <message>``
(exit status 2) before any gradient step or file is written."""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import warnings
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

PROG = "sb3-nfhiql"
DEFAULT_ENV = "pointmaze-medium-navigate-v0"
DEFAULT_ALGO = "nfhiql"
#: Set to 1 (or any value but 0) to see the full traceback of an input error, as ``--debug`` does.
DEBUG_ENV_VAR = "SB3_NFHIQL_DEBUG"
TENSORBOARD_INSTALL = 'pip install "sb3-nfhiql[tensorboard]"'


class MissingExtraError(ModuleNotFoundError):
    """An optional dependency that a flag needs is not installed (the message names the extra to install)."""


#: Exceptions that mean "the input is wrong": reported in one line, exit status 2. Anything else is a bug and keeps
#: its traceback. The package's own errors (DatasetError, HyperparamsError, CheckpointError, ManifestError) are
#: ValueError subclasses.
def _user_errors() -> tuple[type[BaseException], ...]:
    from sb3_nfhiql.tune.engines import MissingEngineError  # a command that needs Optuna or Ray without the extra

    return (ValueError, TypeError, KeyError, FileNotFoundError, MissingExtraError, MissingEngineError)


USER_ERRORS: tuple[type[BaseException], ...] = _user_errors()

_T = TypeVar("_T")


# ---- one-line errors ---------------------------------------------------------------------------------------
def add_debug(p: argparse.ArgumentParser, default: Any = argparse.SUPPRESS) -> None:
    """``--debug`` on a parser. It goes on the main parser (``default=False``) and on every subcommand, so that it
    may come before or after the command; SUPPRESS on the subcommands keeps them from overwriting a ``--debug``
    given before the command.

    :param p: the parser
    :param default: False on the main parser, SUPPRESS on subcommands
    """
    p.add_argument("--debug", action="store_true", default=default,
                   help=f"show the full traceback of an input error (or set {DEBUG_ENV_VAR}=1)")


def add_common_arguments(p: argparse.ArgumentParser, default_episodes: str) -> None:
    """The flags of every command that runs an algorithm on an env (``train``, ``enjoy``, ``plot-rollouts``).

    :param p: the command's parser
    :param default_episodes: what the help says ``--eval-episodes`` defaults to
    """
    from sb3_nfhiql.algos import ALGO_PATHS

    p.add_argument("--algo", default=DEFAULT_ALGO, help=f"algorithm name, one of {', '.join(ALGO_PATHS)}")
    p.add_argument("--env", default=None, help=f"env / dataset id (default {DEFAULT_ENV})")
    p.add_argument("-f", "--log-folder", default="logs", help="root of the runs")
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"], help="torch device")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--eval-episodes", type=int, default=None,
                   help=f"episodes per evaluation task (default: {default_episodes})")
    p.add_argument("--n-eval-envs", type=int, default=None,
                   help="envs per evaluation task (default: one per episode, up to 10)")
    p.add_argument("--eval-env-kwargs", type=str, nargs="*", default=None, help="key:value passed to the eval env")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("-v", "--verbose", type=int, default=1, help="0: quiet, 1: log lines and progress")
    add_debug(p, argparse.SUPPRESS)


def error_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (a KeyError's message without the quotes ``str`` adds).

    :param exc: the exception
    """
    if isinstance(exc, KeyError) and len(exc.args) == 1 and isinstance(exc.args[0], str):
        text = exc.args[0]
    else:
        text = str(exc)
    text = " ".join(part.strip() for part in text.splitlines() if part.strip())
    return text or type(exc).__name__


def debug_requested(flag: bool = False) -> bool:
    """Whether input errors should show their traceback: ``--debug`` or ``SB3_NFHIQL_DEBUG`` set (not to 0).

    :param flag: the value of ``--debug``
    """
    return bool(flag) or os.environ.get(DEBUG_ENV_VAR, "").strip() not in ("", "0")


def run_reporting_errors(fn: Callable[[], _T], prog: str, debug: bool) -> _T | int:
    """Run ``fn``; an input error (:data:`USER_ERRORS`) prints ``<prog>: error: <message>`` on stderr and gives 2.

    :param fn: the command
    :param prog: the program name to print
    :param debug: re-raise instead, so that Python prints the traceback
    :return: what ``fn`` returns, or 2 after an input error
    """
    try:
        return fn()
    except USER_ERRORS as exc:
        if debug:
            raise
        print(f"{prog}: error: {error_line(exc)}", file=sys.stderr)
        return 2


def quiet_third_party_notices() -> None:
    """Drop gymnasium-robotics' import-time notice about its Adroit hand envs, which this package never makes: it
    is printed on stderr at the first env creation and would precede every one-line error about an env."""
    try:
        import farama_notifications
    except ImportError:
        return
    notices = farama_notifications.notifications.get("gymnasium_robotics") or {}
    for version in [v for v, text in notices.items() if "AdroitHand" in str(text)]:
        del notices[version]


# ---- checks ------------------------------------------------------------------------------------------------
def _check_int(flag: str, value: int | None, minimum: int) -> None:
    # argparse has made it an int; what it cannot know is the range (a 0 would otherwise be read as "unset").
    if value is not None and value < minimum:
        raise ValueError(f"{flag}: expected an integer >= {minimum}, found {value}")


def _check_device(device: str) -> None:
    if device == "cuda":
        import torch as th

        if not th.cuda.is_available():
            raise ValueError("--device: expected 'auto' or 'cpu' on this machine, found 'cuda' (no CUDA device)")


def _check_folder(flag: str, folder: str) -> None:
    # The folder is made only when training starts: a file in its place would fail there, after the dataset load.
    path = pathlib.Path(folder)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                raise ValueError(f"{flag}: expected a folder, found a file at {str(p)!r}")
            return


def _set_threads(threads: int | None) -> None:
    _check_int("--threads", threads, 1)
    if threads is not None:
        import torch as th

        th.set_num_threads(threads)


def _kv(items: list[str] | None, flag: str) -> dict[str, Any]:
    from sb3_nfhiql.hyperparams import HyperparamsError, parse_overrides

    for item in items or []:
        if ":" not in item:  # parse_overrides would name -params whatever flag the pair came from
            raise HyperparamsError(f"{flag}: expected key:value, found {item!r}")
    return parse_overrides(items)


def require_tensorboard(folder: str) -> None:
    """Raise :class:`MissingExtraError` when TensorBoard logging cannot work (SB3's writer needs tensorboard).

    :param folder: the ``-tb`` folder, for the message
    """
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401  (what SB3's TensorBoard writer imports)
    except ImportError as exc:
        raise MissingExtraError(
            f"-tb/--tensorboard-log {folder!r}: expected the tensorboard package, found it not installed; "
            f"install it with: {TENSORBOARD_INSTALL}"
        ) from exc


def _space_width(space: Any, key: str | None = None) -> int | None:
    from gymnasium import spaces

    if key is not None:
        if not isinstance(space, spaces.Dict) or key not in space.spaces:
            return None
        space = space[key]
    shape = getattr(space, "shape", None)
    return int(np.prod(shape)) if shape else None


def goal_env_widths(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, int | None]:
    """The observation, goal and action widths of the goal env ``env_id`` (made once, then closed).

    :param env_id: goal env id
    :param env_kwargs: arguments of :func:`sb3_nfhiql.envs.make_goal_env`, as the evaluation will pass them
    :return: ``{"observation": ..., "goal": ..., "action": ...}``
    """
    import gymnasium as gym

    from sb3_nfhiql.envs import make_goal_env

    # A probe: the warnings of building the env (gymnasium's float32 casts of the cube envs' bounds, raised when
    # action_space is first read) come again when the evaluation builds it; here they would only bury the error.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            env = make_goal_env(env_id, **env_kwargs)
        except gym.error.Error as exc:  # gymnasium's own errors (unregistered id, bad version) are no ValueError
            raise ValueError(f"--env: cannot make the goal env {env_id!r} with {env_kwargs}: {exc}") from exc
        try:
            return {
                "observation": _space_width(env.observation_space, "observation"),
                "goal": _space_width(env.observation_space, "desired_goal"),
                "action": _space_width(env.action_space),
            }
        finally:
            env.close()


def check_widths(kind: str, what: str, found: dict[str, int | None], env_id: str,
                 env: dict[str, int | None]) -> None:
    """Raise ``ValueError`` naming every width of ``what`` (a dataset or a model) that differs from the env's.

    :param kind: ``"dataset"`` or ``"model"``, as the message names the found widths
    :param what: the thing checked, as the message names it (``dataset 'x.npz' (x)``)
    :param found: its observation, goal and action widths
    :param env_id: the env's id
    :param env: the env's widths (:func:`goal_env_widths`)
    """
    wrong = [
        f"{key} width: expected {env[key]} (the env's), found {found[key]} (the {kind}'s)"
        for key in ("observation", "goal", "action")
        if env.get(key) is not None and found.get(key) != env[key]
    ]
    if not wrong:
        return
    hint = "train on a dataset recorded in that env, or pass --env with the env the dataset was recorded in"
    if kind == "model":
        hint = "pass --env with the env the model was trained on"
    elif all(w.startswith("goal") for w in wrong):
        hint += " (dataset_kwargs: goal_indices in the YAML entry chooses the goal columns of the observation)"
    raise ValueError(f"{what} does not fit the env {env_id!r}: {'; '.join(wrong)}; {hint}")


