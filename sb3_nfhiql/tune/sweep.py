"""``sb3-nfhiql sweep``: a grid of ``sb3-nfhiql train`` runs (algorithms x envs x data fractions x seeds) on Ray.

    sb3-nfhiql sweep --algos nfhiql hiql --envs pointmaze-medium-navigate-v0 --fractions 1.0 0.5 --seeds 0 1 2
    ray start --head                      # on a cluster: once on the head node, `ray start --address HEAD:6379` on
    sb3-nfhiql sweep ... --address auto   # the others; then the same command with --address

Every run is one Ray task (``--cpus-per-run`` CPUs, ``--gpus-per-run`` GPUs) that trains exactly as
``sb3-nfhiql train`` does (the same function, with the same flags), into the usual folder ``LOG/ALGO/ENV_N``.
Without ``--address`` Ray runs embedded on this machine's cores; nothing needs to be started. The driver appends
one row per finished run to ``LOG/runs.jsonl`` (status, final success, per-task success, the learning curve,
seconds, run folder); running the same command again skips the finished runs and queues the failed ones again.
Runs checkpoint every ``--save-freq`` steps (default: at each evaluation), and a run that was stopped (a killed
driver, a lost node, the end of a session) continues from its latest checkpoint in its own folder
(``train --resume-from``), bit-identical to a run that never stopped. Built-in datasets are generated once,
before the runs start.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import itertools
import json
import os
import pathlib
import shutil
import socket
import sys
import time
import traceback
from collections.abc import Sequence
from typing import Any

from sb3_nfhiql.tune.engines import require

RUNS_FILE = "runs.jsonl"
LOGS_DIR = "sweep_logs"
_KEY = ("algo", "env", "fraction", "seed")


def run_key(row: dict[str, Any]) -> tuple[str, str, float, int]:
    """``(algo, env, fraction, seed)``: what identifies a run in ``runs.jsonl``.

    :param row: a row or a run spec
    """
    return str(row["algo"]), str(row["env"]), float(row["fraction"]), int(row["seed"])


def read_runs(log_folder: str | os.PathLike) -> dict[tuple[str, str, float, int], dict[str, Any]]:
    """The latest row of each run in ``LOG/runs.jsonl`` (a re-queued failure is followed by its new row).

    :param log_folder: the sweep's ``-f`` folder
    """
    path = pathlib.Path(log_folder) / RUNS_FILE
    latest: dict[tuple[str, str, float, int], dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:  # blank, or cut short by a killed driver: that run is run again
                continue
            # Rows of benchmarks/compare.py before it ran on this module: finished runs keyed by "task".
            row.setdefault("env", row.get("task"))
            row.setdefault("status", "ok")
            latest[run_key(row)] = row
    return latest


# ---- one run (a Ray task) ----------------------------------------------------------------------------------
def _results(run_dir: pathlib.Path) -> dict[str, Any]:
    import numpy as np

    out: dict[str, Any] = {"final_success": None, "task_success": None, "timesteps": [], "success": [],
                           "task_success_curve": []}
    summary = run_dir / "summary.json"
    if summary.exists():
        final = json.loads(summary.read_text()).get("final_eval") or {}
        out["final_success"] = final.get("overall_success")
        out["task_success"] = final.get("success_by_task")
    evaluations = run_dir / "evaluations.npz"
    if evaluations.exists():
        with np.load(evaluations, allow_pickle=False) as data:
            tasks = np.asarray(data["task_successes"], float)
            out["timesteps"] = [int(t) for t in data["timesteps"]]
            out["success"] = [float(s) for s in tasks.mean(axis=1)]  # OGBench: mean over tasks of per-task success
            out["task_success_curve"] = tasks.tolist()
    if out["final_success"] is None and out["success"]:
        out["final_success"] = out["success"][-1]
    return out


def stopped_run(spec: dict[str, Any]) -> pathlib.Path | None:
    """The folder of an earlier attempt at this run that stopped after a checkpoint and before its final model:
    a run folder of the same algorithm and env whose saved ``train`` flags (``args.yml``) are this run's.

    :param spec: a run spec of :func:`plan_runs`
    """
    import yaml

    from sb3_nfhiql.runs import latest_checkpoint

    wanted = {**spec["flags"], "resume_from": None}
    root = pathlib.Path(wanted["log_folder"]) / spec["algo"]
    for saved in sorted(root.glob(f"{spec['env']}_*/{spec['env']}/args.yml")):
        run_dir = saved.parent.parent
        if (run_dir / f"{spec['env']}.zip").exists() or latest_checkpoint(run_dir) is None:
            continue
        args = {k: v for k, v in (yaml.safe_load(saved.read_text()) or {}).items() if k in wanted}
        if {**args, "resume_from": None} == wanted:
            return run_dir
    return None


def _failed_row(spec: dict[str, Any]) -> dict[str, Any]:
    # Threads and device are not settings (a run keeps its row on another machine), but they are part of what
    # reproduces it: the same seed on 1 and 2 torch threads gives different numbers.
    return {**{k: spec[k] for k in _KEY}, "status": "failed", "threads": spec["threads"], "device": spec["device"],
            "settings": spec["settings"]}


def run_one(spec: dict[str, Any]) -> dict[str, Any]:
    """Train one run as ``sb3-nfhiql train`` does (its job, from the run's flags), its output into a log file; the
    row for ``runs.jsonl``. A failure is caught and returned as a row (status ``failed``, the error and its
    traceback).

    :param spec: the key fields, ``flags`` (:class:`~sb3_nfhiql.run_config.TrainFlags` as plain data), ``log``
        (the log file) and ``settings``
    """
    from sb3_nfhiql.runs import latest_checkpoint

    started = time.time()
    row = {**_failed_row(spec), "error": None, "host": socket.gethostname(), "resumed_at": None}
    log = pathlib.Path(spec["log"])
    log.parent.mkdir(parents=True, exist_ok=True)
    run_dir: pathlib.Path | None = None
    try:
        # Line-buffered, so that `tail -f` on a run's log follows it (an NF-HIQL run fills a block in ~30 min).
        with open(log, "a", buffering=1) as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
            from sb3_nfhiql import training
            from sb3_nfhiql.run_config import TrainFlags

            flags = TrainFlags(**spec["flags"])
            stopped = stopped_run(spec)
            if stopped is not None:
                flags = dataclasses.replace(flags, resume_from=str(stopped))
                # The row's seconds are this process's: without the step it started at, a resumed run's seconds
                # would read as the cost of the whole run.
                row["resumed_at"] = latest_checkpoint(stopped)[1]
            print(flags.command_line(), flush=True)
            try:
                run_dir = training.train(flags)
            except BaseException:
                traceback.print_exc()
                raise
        row.update(_results(run_dir), status="ok")
        shutil.move(str(log), run_dir / "train.log")  # beside the model it describes
        log = run_dir / "train.log"
    except Exception as exc:
        row["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:2000]
    row.update(seconds=round(time.time() - started, 1), run_dir=None if run_dir is None else str(run_dir),
               log=str(log))
    return row


# ---- the grid ----------------------------------------------------------------------------------------------
def _check(name: str, value: Any, ok: bool, expected: str) -> None:
    if not ok:
        raise ValueError(f"{name}: expected {expected}, found {value!r}")


def plan_runs(
    algos: Sequence[str], envs: Sequence[str], fractions: Sequence[float], seeds: Sequence[int], *,
    preset: str, n_timesteps: int | None, eval_freq: int | None, eval_episodes: int | None,
    dataset: str | None, dataset_episodes: int | None, data_dir: str | None, conf_file: str | None,
    log_folder: pathlib.Path, threads: int, device: str, params: Sequence[str] | None,
    save_freq: int | None = None,
) -> tuple[list[dict[str, Any]], set[str]]:
    """Every run's spec, and the built-in dataset names they use, after checking every flag and YAML entry.

    :param algos: see :func:`sweep`
    :param envs: see :func:`sweep`
    :param fractions: see :func:`sweep`
    :param seeds: see :func:`sweep`
    :param preset: see :func:`sweep`
    :param n_timesteps: see :func:`sweep`
    :param eval_freq: see :func:`sweep`
    :param eval_episodes: see :func:`sweep`
    :param dataset: see :func:`sweep`
    :param dataset_episodes: see :func:`sweep`
    :param data_dir: see :func:`sweep`
    :param conf_file: see :func:`sweep`
    :param log_folder: the absolute ``-f`` folder
    :param threads: torch threads of each run
    :param device: torch device of each run
    :param params: see :func:`sweep`
    :param save_freq: see :func:`sweep`
    :return: ``(specs, built-in dataset names)``; a spec holds the key fields, the run's ``train`` flags as plain
        data (``flags``, :meth:`~sb3_nfhiql.run_config.TrainFlags.as_dict`), its log file (``log``), its torch
        ``threads`` and ``device``, and the settings recorded with its row
    """
    from sb3_nfhiql.datasets import BUILTIN_DATASETS
    from sb3_nfhiql.hyperparams import config_path
    from sb3_nfhiql.run_config import RunConfig, TrainFlags

    for name, values in (("algos", algos), ("envs", envs), ("fractions", fractions), ("seeds", seeds)):
        _check(name, values, len(values) > 0, "at least one value")
    for f in fractions:
        _check("fractions", f, isinstance(f, (int, float)) and 0.0 < f <= 1.0, "numbers in (0, 1]")
    _check("dataset", dataset, dataset is None or len(envs) == 1, "one env with --dataset (a dataset has one env)")
    _check("dataset", dataset, dataset is None or data_dir is None, "either --dataset or --data-dir")
    for name, value in (("n_timesteps", n_timesteps), ("eval_episodes", eval_episodes),
                        ("dataset_episodes", dataset_episodes)):
        _check(name, value, value is None or value >= 1, "None or an integer >= 1")
    builtins: set[str] = set()
    specs = []
    for algo, env in itertools.product(algos, envs):
        conf = config_path(algo, conf_file)
        base = TrainFlags(algo=algo, env=env, log_folder=str(log_folder), preset=preset, threads=threads,
                          device=device, no_progress=True, conf_file=str(conf.resolve()), dataset=dataset,
                          dataset_episodes=dataset_episodes, n_timesteps=n_timesteps, eval_freq=eval_freq,
                          eval_episodes=eval_episodes, hyperparams=list(params) if params else None)
        # Every entry and flag, before any run; the device is the workers' (a driver may have no GPU).
        entry_dataset = RunConfig.resolve(dataclasses.replace(base, device="cpu")).hp.dataset
        source = dataset or entry_dataset
        if source is None and data_dir is not None and env not in BUILTIN_DATASETS:
            source = str(pathlib.Path(data_dir).expanduser() / f"{env}.npz")
        if source is not None and str(source) not in BUILTIN_DATASETS:
            source = str(pathlib.Path(source).expanduser().resolve())  # workers may run in another folder
            _check("dataset", source, pathlib.Path(source).exists(), "an existing path or a built-in name")
        base = dataclasses.replace(base, dataset=source)
        config = RunConfig.resolve(dataclasses.replace(base, device="cpu"))
        if config.source in BUILTIN_DATASETS:
            builtins.add(config.source)
        # A run that never evaluates (period <= 0) still checkpoints, or a stopped one could not resume.
        period = save_freq or (config.eval_freq if config.eval_freq > 0 else max(config.n_timesteps // 4, 1))
        settings = {"preset": preset, "n_timesteps": config.n_timesteps, "eval_freq": eval_freq,
                    "eval_episodes": eval_episodes, "dataset": source,
                    "dataset_episodes": dataset_episodes, "conf": str(conf), "params": list(params or [])}
        for fraction, seed in itertools.product(fractions, seeds):
            flags = dataclasses.replace(base, seed=int(seed), save_freq=period,
                                        dataset_fraction=None if float(fraction) == 1.0 else float(fraction))
            name = f"{algo}-{env}-f{float(fraction):g}-s{seed}"
            specs.append({"algo": algo, "env": env, "fraction": float(fraction), "seed": int(seed),
                          "flags": flags.as_dict(), "log": str(log_folder / LOGS_DIR / f"{name}.log"),
                          "threads": threads, "device": device, "settings": settings})
    return specs, builtins


def _describe(row: dict[str, Any]) -> str:
    return f"{row['algo']} {row['env']} {100 * float(row['fraction']):g}% seed {row['seed']}"


def sweep(
    algos: Sequence[str],
    envs: Sequence[str],
    fractions: Sequence[float] = (1.0,),
    seeds: Sequence[int] = (0,),
    preset: str = "cpu",
    n_timesteps: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int | None = None,
    dataset: str | None = None,
    address: str | None = None,
    cpus_per_run: float = 1,
    gpus_per_run: float = 0,
    log_folder: str = "logs",
    conf_file: str | None = None,
    *,
    dataset_episodes: int | None = None,
    data_dir: str | None = None,
    device: str | None = None,
    num_cpus: int | None = None,
    params: Sequence[str] | None = None,
    verbose: int = 1,
    save_freq: int | None = None,
) -> list[dict[str, Any]]:
    """Run every (algo, env, fraction, seed) not yet finished in ``log_folder`` as a Ray task; the rows of the grid.

    :param algos: algorithm names
    :param envs: goal env ids (also the YAML keys and the default dataset names)
    :param fractions: shares of the episodes to train on (1.0: all)
    :param seeds: seeds (model, episode choice and evaluation)
    :param preset: entry ``ENV@PRESET`` (``"reference"``: the ``ENV`` entry)
    :param n_timesteps: gradient steps of every run (default: each entry's)
    :param eval_freq: evaluate every this many steps (default: a quarter of the run)
    :param eval_episodes: episodes per task at each evaluation (default: each entry's)
    :param dataset: dataset path or name, for one env only
    :param address: Ray cluster to join (``"auto"``, ``"HEAD:6379"``, ``"ray://HEAD:10001"``); None: Ray embedded on
        this machine
    :param cpus_per_run: CPUs of each run's task, also its torch thread count
    :param gpus_per_run: GPUs of each run's task (fractions share a GPU); > 0 trains on CUDA
    :param log_folder: root of the run folders and of ``runs.jsonl``
    :param conf_file: YAML file for every algorithm, or a folder of ``ALGO.yml`` files (default ``zoo_configs/``)
    :param dataset_episodes: episodes of generated built-in datasets (the first episodes of the default file)
    :param data_dir: folder of OGBench ``ENV.npz`` files for envs without a built-in generator
    :param device: torch device (default: ``cuda`` with ``gpus_per_run > 0``, else ``cpu``)
    :param num_cpus: CPUs of the embedded Ray (default: all of this machine's)
    :param params: ``key:value`` overrides of every entry, as ``-params``
    :param verbose: 0 silent, 1 one line per finished run
    :param save_freq: checkpoint every this many steps, which a stopped run resumes from (default: ``eval_freq``
        when it is > 0, else a quarter of the run)
    """
    _check("save_freq", save_freq, save_freq is None or save_freq >= 1, "None or an integer >= 1")
    _check("cpus_per_run", cpus_per_run, cpus_per_run > 0, "a number > 0")
    _check("gpus_per_run", gpus_per_run, gpus_per_run >= 0, "a number >= 0")
    _check("num_cpus", num_cpus, num_cpus is None or num_cpus >= 1, "None or an integer >= 1")
    # Ray would queue a task wanting more CPUs than it has forever, and a cluster's size is set by `ray start`.
    _check("num_cpus", num_cpus, num_cpus is None or num_cpus >= cpus_per_run, f">= cpus_per_run ({cpus_per_run})")
    _check("num_cpus", num_cpus, num_cpus is None or address is None, "None when joining a cluster (address)")
    device = device or ("cuda" if gpus_per_run > 0 else "cpu")
    # Ray hides every GPU (CUDA_VISIBLE_DEVICES="") from a task that reserves none.
    _check("device", device, device != "cuda" or gpus_per_run > 0, "cpu or auto with gpus_per_run=0 (cuda needs > 0)")
    root = pathlib.Path(log_folder).expanduser().resolve()
    # Each run's torch threads match the CPUs Ray reserved for it, so runs sharing a node do not oversubscribe it.
    threads = max(1, int(cpus_per_run))
    specs, builtins = plan_runs(
        algos, envs, fractions, seeds, preset=preset, n_timesteps=n_timesteps, eval_freq=eval_freq,
        eval_episodes=eval_episodes, dataset=dataset, dataset_episodes=dataset_episodes, data_dir=data_dir,
        conf_file=conf_file, log_folder=root, threads=threads, device=device, params=params, save_freq=save_freq,
    )
    done = read_runs(root)
    pending = [s for s in specs if done.get(run_key(s), {}).get("status") != "ok"]
    if verbose:
        changed = [s for s in specs if run_key(s) in done and s not in pending
                   and done[run_key(s)].get("settings") != s["settings"]]
        print(f"Sweep: {len(specs)} runs, {len(specs) - len(pending)} finished in {root / RUNS_FILE}, "
              f"{len(pending)} to run" + (f" ({len(changed)} finished with other settings: kept; use another -f "
                                          "folder to run them again)" if changed else ""), flush=True)
    if pending:
        ray = require("ray", "sb3-nfhiql sweep")
        from sb3_nfhiql.datasets import builtin_dataset_path
        from sb3_nfhiql.datasets.cache import FIRST_USE_WORKERS

        for name in sorted(builtins):  # once here, not by each worker racing for the same file
            builtin_dataset_path(name, num_episodes=dataset_episodes, n_workers=FIRST_USE_WORKERS,
                                 verbose=verbose)
        _run_on_ray(ray, pending, root, address, cpus_per_run, gpus_per_run, num_cpus, verbose)
    done = read_runs(root)
    return [done[run_key(s)] for s in specs if run_key(s) in done]


def _run_on_ray(ray: Any, pending: list[dict[str, Any]], root: pathlib.Path, address: str | None,
                cpus_per_run: float, gpus_per_run: float, num_cpus: int | None, verbose: int) -> None:
    started_ray = not ray.is_initialized()
    if started_ray:
        if address is None:
            ray.init(num_cpus=num_cpus or os.cpu_count(), include_dashboard=False)
        else:
            ray.init(address=address)
    options: dict[str, Any] = {"num_cpus": cpus_per_run, "num_gpus": gpus_per_run}
    if os.environ.get("SB3_NFHIQL_DATA_DIR"):  # the dataset cache the driver filled (a shared disk on a cluster)
        options["runtime_env"] = {"env_vars": {"SB3_NFHIQL_DATA_DIR": os.environ["SB3_NFHIQL_DATA_DIR"]}}
    task = ray.remote(run_one).options(**options)
    refs = {task.remote(spec): spec for spec in pending}
    started, finished = time.time(), 0
    root.mkdir(parents=True, exist_ok=True)
    path = root / RUNS_FILE
    if path.exists() and path.stat().st_size and not path.read_bytes().endswith(b"\n"):
        with open(path, "a") as out:  # a row cut short by a killed driver must not swallow the next one
            out.write("\n")
    try:
        with open(path, "a") as out:
            while refs:
                (ref,), _ = ray.wait(list(refs), num_returns=1)
                spec = refs.pop(ref)
                try:
                    row = ray.get(ref)
                except Exception as exc:  # the worker died (out of memory, a lost node): the run failed
                    row = {**_failed_row(spec), "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:2000],
                           "log": spec["log"]}
                out.write(json.dumps(row) + "\n")
                out.flush()
                finished += 1
                if verbose:
                    elapsed = time.time() - started
                    eta = elapsed / finished * len(refs)
                    result = (f"success {100 * row['final_success']:.1f}%" if row.get("final_success") is not None
                              else "ok") if row["status"] == "ok" else f"FAILED: {row['error']} (log: {row['log']})"
                    print(f"[{finished}/{len(pending)}] {_describe(row)}: {result} ({row.get('seconds', 0):.0f} s); "
                          f"elapsed {elapsed:.0f} s, ETA {eta:.0f} s", flush=True)
    except KeyboardInterrupt:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started_ray:
            ray.shutdown()


# ---- command line ------------------------------------------------------------------------------------------
def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to ``sb3-nfhiql``'s subparsers.

    :param subparsers: what ``ArgumentParser.add_subparsers`` returned
    :return: the subcommand's parser
    """
    from sb3_nfhiql.tune.flags import DEFAULT_ENV, add_debug, add_yaml_flags

    p = subparsers.add_parser("sweep", help="train a grid of runs (algos x envs x fractions x seeds) on Ray",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algos", nargs="+", default=["nfhiql", "hiql"], help="algorithm names")
    p.add_argument("--envs", nargs="+", default=[DEFAULT_ENV], help="goal env / dataset ids")
    p.add_argument("--fractions", nargs="+", type=float, default=[1.0], help="shares of the episodes to train on")
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds")
    add_yaml_flags(p)
    p.set_defaults(preset="cpu")
    p.add_argument("-n", "--n-timesteps", type=int, default=None,
                   help="gradient steps of every run (default: the YAML's)")
    p.add_argument("--eval-freq", type=int, default=None, help="evaluate every N steps (default: 4 per run)")
    p.add_argument("--eval-episodes", type=int, default=None, help="episodes per evaluation task (default: the YAML's)")
    p.add_argument("--save-freq", type=int, default=None,
                   help="checkpoint every N steps; a stopped run resumes from its latest (default: --eval-freq)")
    p.add_argument("--dataset", default=None, help="dataset path or built-in name (one env only)")
    p.add_argument("--dataset-episodes", type=int, default=None, help="episodes of the generated built-in datasets")
    p.add_argument("--data-dir", default=None, help="folder of OGBench ENV.npz files for envs without a generator")
    p.add_argument("--address", default=None, help="Ray cluster to join: auto, HEAD:6379, ray://HEAD:10001 "
                   "(default: Ray embedded on this machine)")
    p.add_argument("--cpus-per-run", type=float, default=1, help="CPUs per run, also its torch threads")
    p.add_argument("--num-cpus", type=int, default=None,
                   help="CPUs the embedded Ray may use, which caps the runs at once (default: all of this machine's)")
    p.add_argument("--gpus-per-run", type=float, default=0, help="GPUs per run (0.5: two runs per GPU)")
    p.add_argument("--device", default=None, choices=["auto", "cpu", "cuda"],
                   help="torch device (default: cuda with --gpus-per-run > 0, else cpu)")
    p.add_argument("-f", "--log-folder", default="logs", help="root of the runs and of runs.jsonl")
    p.add_argument("-v", "--verbose", type=int, default=1, help="0: quiet, 1: one line per finished run")
    add_debug(p)
    return p


def run(args: argparse.Namespace) -> list[dict[str, Any]]:
    """``sb3-nfhiql sweep``: :func:`sweep` from parsed flags (a missing Ray raises MissingEngineError, which the
    command line reports in one line with exit status 2, like every input error).

    :param args: the parsed flags
    """
    return sweep(
        args.algos, args.envs, args.fractions, args.seeds, preset=args.preset, n_timesteps=args.n_timesteps,
        eval_freq=args.eval_freq, eval_episodes=args.eval_episodes, dataset=args.dataset, address=args.address,
        cpus_per_run=args.cpus_per_run, gpus_per_run=args.gpus_per_run, log_folder=args.log_folder,
        conf_file=args.conf_file, dataset_episodes=args.dataset_episodes, data_dir=args.data_dir,
        device=args.device, num_cpus=args.num_cpus, params=args.hyperparams, verbose=args.verbose,
        save_freq=args.save_freq,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sb3_nfhiql.tune.sweep FLAGS``: the subcommand on its own.

    :param argv: the flags (default ``sys.argv[1:]``)
    """
    from sb3_nfhiql.tune.flags import standalone_main

    return standalone_main("sweep", add_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
