"""Run folders in rl-zoo's layout (``LOG/ALGO/ENV_N``): claiming, discarding, finding the latest with a model,
resuming, the success table and the learning-curve plot."""

from __future__ import annotations

import argparse
import os
import pathlib
import shutil
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_nfhiql.run_files import read_run_file

# ---- run folders -------------------------------------------------------------------------------------------

def _run_ids(root: pathlib.Path, env_id: str) -> list[int]:
    return sorted(
        int(p.name.rsplit("_", 1)[1])
        for p in root.glob(f"{env_id}_*")
        if p.is_dir() and p.name.rsplit("_", 1)[1].isdigit() and p.name.rsplit("_", 1)[0] == env_id
    )


def next_run_dir(log_folder: str, algo: str, env_id: str) -> pathlib.Path:
    """rl-zoo's ``LOG/ALGO/ENV_N`` with N one more than the latest (not created here)."""
    root = pathlib.Path(log_folder) / algo
    return root / f"{env_id}_{max(_run_ids(root, env_id), default=0) + 1}"


def claim_run_dir(log_folder: str, algo: str, env_id: str) -> tuple[pathlib.Path, list[pathlib.Path]]:
    """Create the next run folder; ``(folder, the parent folders created for it)``.

    :param log_folder: root of the runs
    :param algo: algorithm name
    :param env_id: env id
    """
    while True:
        run = next_run_dir(log_folder, algo, env_id)
        created = [p for p in (run.parent, *run.parent.parents) if not p.exists()]
        try:
            # exist_ok=False: two runs started at once must not share a folder; the loser takes the next number.
            run.mkdir(parents=True, exist_ok=False)
        except FileExistsError:
            if run.is_dir():
                continue
            raise  # a file where a folder should be: trying the next number would not help
        return run, created


def latest_checkpoint(run_dir: pathlib.Path) -> tuple[pathlib.Path, int] | None:
    """The run folder's ``rl_model_N_steps.zip`` of largest N, and N; None when it holds none.

    :param run_dir: a run folder
    """
    found = []
    for path in run_dir.glob("rl_model_*_steps.zip"):
        steps = path.name[len("rl_model_"):-len("_steps.zip")]
        if steps.isdigit() and path.is_file():
            found.append((int(steps), path))
    return (max(found)[1], max(found)[0]) if found else None


def resume_point(flag: str, run_dir: pathlib.Path, algo: str, env_id: str) -> tuple[pathlib.Path, int]:
    """The checkpoint ``train --resume-from`` continues from, after checking that the folder is a run of the same
    algorithm and env; a ``ValueError`` naming ``flag`` otherwise.

    :param flag: the flag to name in errors
    :param run_dir: the run folder
    :param algo: algorithm name of this invocation
    :param env_id: env id of this invocation
    """
    if not run_dir.is_dir():
        raise ValueError(f"{flag}: expected a run folder, found no folder at {str(run_dir)!r}")
    saved = run_dir / env_id / "args.yml"
    if not saved.is_file():
        found = sorted(p.parent.name for p in run_dir.glob("*/args.yml"))
        raise ValueError(f"{flag}: expected a run of env {env_id!r} ({env_id}/args.yml), found runs of {found}")

    saved_algo = (read_run_file(saved) or {}).get("algo")
    if saved_algo != algo:
        raise ValueError(f"{flag}: expected a run of --algo {algo!r}, found a run of {saved_algo!r} in {run_dir}")
    point = latest_checkpoint(run_dir)
    if point is None:
        raise ValueError(f"{flag}: expected rl_model_N_steps.zip checkpoints (train with --save-freq) in "
                         f"{run_dir}, found none")
    return point


def with_resumed_flags(args: argparse.Namespace, argv: Sequence[str], parser: Any) -> argparse.Namespace:
    """``train --resume-from RUN_DIR`` continues the run as it was started: every flag that ``argv`` does not give
    is taken from the run's saved ``args.yml``. The given ones are kept, and checked against the run as before
    (``-n`` may extend it; another algorithm or hyperparameters are refused).

    :param args: the parsed command line (returned as it is for any other command)
    :param argv: the command line it was parsed from
    :param parser: the ``sb3-nfhiql`` parser, whose ``train_parser`` is ``train``'s
    """
    if getattr(args, "command", None) != "train" or args.resume_from is None:
        return args

    # argparse fills in a default only where the namespace lacks the name: what keeps the mark was not given.
    unset = object()
    probe = argparse.Namespace(**{k: unset for k in vars(args)})
    parser.train_parser.parse_args(list(argv)[list(argv).index("train") + 1:], namespace=probe)
    given = {k for k, v in vars(probe).items() if v is not unset}
    run_dir = pathlib.Path(args.resume_from)
    saved = sorted(run_dir.glob(f"{args.env}/args.yml" if "env" in given else "*/args.yml"))
    if len(saved) > 1:
        found = [p.parent.name for p in saved]
        raise ValueError(f"--resume-from: expected one env's run in {run_dir} (or --env ENV), found {found}")
    if not saved:
        return args  # resume_point names what is missing
    merged = dict(vars(args))
    actions = {action.dest: action for action in parser.train_parser._actions}
    for key, value in (read_run_file(saved[0]) or {}).items():
        if key in merged and key not in given and key not in ("command", "resume_from", "debug"):
            if key in actions:
                _check_saved_flag(saved[0], key, value, actions[key])
            merged[key] = value
    return argparse.Namespace(**merged)


def _check_saved_flag(path: pathlib.Path, key: str, value: Any, action: argparse.Action) -> None:
    """A value of ``args.yml`` gets the checks its flag gets on the command line: its type, its choices."""
    flag = max(action.option_strings, key=len) if action.option_strings else key
    if value is None:
        return
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        kind, ok = "true or false", isinstance(value, bool)
    else:
        item_type = action.type or str
        kind = {int: "an integer", float: "a number", str: "a string"}.get(item_type, "a value")

        def fits(v: Any) -> bool:
            if item_type is float:
                return isinstance(v, (int, float)) and not isinstance(v, bool)
            return isinstance(v, item_type) and not (item_type is int and isinstance(v, bool))

        if action.nargs in ("*", "+"):
            kind, ok = f"a list of {kind.split(' ', 1)[1]}s", isinstance(value, list) and all(map(fits, value))
        else:
            ok = fits(value)
        if ok and action.choices is not None:
            values = value if isinstance(value, list) else [value]
            kind, ok = f"one of {list(action.choices)}", all(v in action.choices for v in values)
    if not ok:
        raise ValueError(f"--resume-from: {path}: {key}: expected {kind} (as {flag} takes), found {value!r}")


# What may change between a run and its resumption: its length and how it reports.
RESUMABLE_CHANGES = ("n_timesteps", "log_interval", "set_by_cli", "tensorboard_log")


def check_resumed_config(flag: str, saved: pathlib.Path, config: dict[str, Any]) -> None:
    """Refuse to resume a run with other settings than it was started with (``config.yml``): the checkpoint's
    hyperparameters would win, and the new ones would be silently ignored.

    :param flag: the flag to name in errors
    :param saved: the run's ``config.yml``
    :param config: what this invocation would write there
    """

    before = read_run_file(saved) or {}
    changed = sorted(k for k in set(before) | set(config)
                     if k not in RESUMABLE_CHANGES and _plain(before.get(k)) != _plain(config.get(k)))
    if changed:
        diff = "; ".join(f"{k}: {before.get(k)!r} -> {config.get(k)!r}" for k in changed)
        raise ValueError(f"{flag}: expected the settings the run was started with ({saved}), found {diff}")


def holds_saved_model(run_dir: pathlib.Path) -> bool:
    """Whether the run folder holds a model zip (final, best or checkpoint): then a failed run keeps its folder."""
    return any(p.is_file() for p in run_dir.glob("*.zip"))


def _discard_run_dir(run_dir: pathlib.Path, created: Sequence[pathlib.Path]) -> None:
    shutil.rmtree(run_dir, ignore_errors=True)
    for folder in created:  # deepest first; only the ones this run created, and only while empty
        try:
            folder.rmdir()
        except OSError:
            break


def model_file_name(env_id: str, load_best: bool = False, load_checkpoint: int | None = None) -> str:
    """The zip ``enjoy`` loads from a run folder: ``ENV.zip``, ``best_model.zip`` or ``rl_model_N_steps.zip``."""
    if load_checkpoint is not None:
        return f"rl_model_{load_checkpoint}_steps.zip"
    return "best_model.zip" if load_best else f"{env_id}.zip"


def find_run_dir(
    log_folder: str, algo: str, env_id: str, exp_id: int = 0, model_file: str | None = None
) -> pathlib.Path:
    """The run folder ``LOG/ALGO/ENV_<exp_id>``, or with ``exp_id`` 0 the latest one holding ``model_file``.

    :param log_folder: root of the runs
    :param algo: algorithm name
    :param env_id: env id
    :param exp_id: run number, 0 for the latest
    :param model_file: the zip that must be in the run (None: any run folder will do)
    """
    root = pathlib.Path(log_folder) / algo
    ids = _run_ids(root, env_id)
    if exp_id > 0:
        run = root / f"{env_id}_{exp_id}"
        if not run.is_dir():
            raise FileNotFoundError(
                f"--exp-id: expected a run folder {run}, found none (runs there: {[f'{env_id}_{i}' for i in ids]})"
            )
        if model_file is not None and not (run / model_file).is_file():
            zips = sorted(p.name for p in run.glob("*.zip"))
            raise FileNotFoundError(f"--exp-id {exp_id}: expected {run / model_file}, found no such file "
                                    f"(the run holds {zips or 'no model zip'})")
        return run
    for i in reversed(ids):
        run = root / f"{env_id}_{i}"
        if model_file is None or (run / model_file).is_file():
            return run
    what = f"{root}/{env_id}_N" + (f"/{model_file}" if model_file else "")
    found = f"run folders without it: {[f'{env_id}_{i}' for i in ids]}" if ids else "no run folder"
    raise FileNotFoundError(f"--log-folder {log_folder!r}: expected a run {what}, found {found}")


def success_table(result: Any) -> str:
    """Per-task success as a small markdown table."""
    lines = ["| task | success | mean length |", "|---|---|---|"]
    for t, s, n in zip(result.task_ids, result.task_success_rates, result.task_mean_lengths):
        lines.append(f"| {t} | {100 * s:.1f}% | {n:.0f} |")
    lines.append(f"| **overall** | **{100 * result.overall_success:.1f}%** | |")
    return "\n".join(lines)


def check_model_source(args: argparse.Namespace) -> None:
    """The numeric flags of a command that loads a trained model (``enjoy``, ``plot-rollouts``), checked before
    any folder is searched; torch's threads set."""
    from sb3_nfhiql.cli_checks import _check_device, _check_int, _set_threads

    _check_int("--eval-episodes", args.eval_episodes, 1)
    _check_int("--n-eval-envs", args.n_eval_envs, 1)
    _check_int("--exp-id", args.exp_id, 0)
    _check_int("--load-checkpoint", args.load_checkpoint, 1)
    _check_device(args.device)
    _set_threads(args.threads)


def load_run_model(args: argparse.Namespace, env_id: str) -> tuple[Any, pathlib.Path, dict[str, Any]]:
    """The model ``enjoy`` evaluates: ``--model``, else the run's (``-f``, ``--algo``, ``--exp-id``,
    ``--load-best`` / ``--load-checkpoint``), checked against the env; with the env kwargs the run was evaluated
    with, ``--eval-env-kwargs`` applied over them.

    :return: ``(model, its path, env kwargs)``
    """
    from sb3_nfhiql.algos import get_algo, load_model
    from sb3_nfhiql.cli_checks import _kv, _space_width, check_widths, goal_env_widths

    get_algo(args.algo)  # an unknown name is refused before any folder is searched
    cli_env_kwargs = _kv(args.eval_env_kwargs, "--eval-env-kwargs")
    env_kwargs: dict[str, Any] = {}
    if args.model:
        path = pathlib.Path(args.model)
    else:
        model_file = model_file_name(env_id, args.load_best, args.load_checkpoint)
        run = find_run_dir(args.log_folder, args.algo, env_id, args.exp_id, model_file)
        path = run / model_file
        from sb3_nfhiql.run_files import run_env_kwargs

        env_kwargs = run_env_kwargs(run / env_id / "config.yml")
    env_kwargs.update(cli_env_kwargs)
    model = load_model(args.algo, path, device=args.device, allow_pickle=args.allow_pickle)
    widths = {
        "observation": _space_width(model.observation_space, "observation"),
        "goal": _space_width(model.observation_space, "desired_goal"),
        "action": _space_width(model.action_space),
    }
    check_widths("model", f"model {str(path)!r}", widths, env_id, goal_env_widths(env_id, env_kwargs))
    return model, path, env_kwargs


def plot_runs(
    runs: Sequence[os.PathLike | str], output: os.PathLike | str, title: str | None = None
) -> pathlib.Path:
    """Success rate vs gradient steps from each run's ``evaluations.npz`` into a PNG."""
    paths = [pathlib.Path(run) / "evaluations.npz" for run in runs]
    for path in paths:  # every input is checked before matplotlib is imported or anything is drawn
        if not path.is_file():
            raise FileNotFoundError(f"runs: expected {path}, found no file")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for run, path in zip(runs, paths):
        data = np.load(path, allow_pickle=False)
        success = 100 * np.asarray(data["successes"], float).mean(axis=1)
        ax.plot(data["timesteps"], success, marker="o", label=pathlib.Path(run).name)
    ax.set_xlabel("gradient steps")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or "success vs gradient steps")
    fig.tight_layout()
    output = pathlib.Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(output, dpi=120)
    finally:
        plt.close(fig)
    return output


def _plain(value: Any) -> Any:
    """``value`` as YAML plain data: ``-params`` may give classes (``nn.ReLU``), which ``safe_dump`` refuses."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)
