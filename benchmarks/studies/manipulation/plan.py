"""Which of the comparison's remaining runs fit in one session, and the script that runs them.

A run's checkpoints live in its folder under ``--out``, on its machine: a later session finds them only where its
machine kept that disk (some sessions' machines have, others started bare). So a session starts the runs that can
finish before it ends, and a stopped run found under ``--out`` (checkpoints, no final model: what ``sweep`` would
continue) is planned for the steps it has left, before any other. This reads the committed study
(``study.json`` and each env's ``runs.jsonl``), estimates every remaining run from the finished ones (median seconds
of the same method on the same env, runs that did not resume; else the same method on another env; else unknown,
left out) unless ``--estimate`` gives its minutes (another env's runs can mislead: HIQL's tuned scene entry costs
twice its cube one), and packs them onto the cores: stopped runs first, then runs that complete a seed's pair of
fractions (the half-data drop compares paired seeds), then the lowest seeds, each onto the least-loaded core it fits
on. A run still in flight counts as remaining (only the committed rows are read), and as stopped at its last
checkpoint: plan when none is running, or after publishing the ones that finished.

    python benchmarks/studies/manipulation/plan.py --minutes 150                   # the plan
    python benchmarks/studies/manipulation/plan.py --minutes 150 --write plan.sh   # and its script: bash plan.sh
    python benchmarks/studies/manipulation/plan.py --minutes 150 --estimate hiql:scene-play-v0=190

The script runs ``run.sh``'s command per run (its RESULTS, CONF and PRESET, the same defaults as the study's
command, and ``--out`` as its OUT), one core and one torch thread per queue, and publishes after every run; it first
generates a dataset that is not cached (``GENERATE_MINUTES`` of the budget) and restores the committed runs.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shlex
import statistics
import sys
from dataclasses import dataclass

import yaml

from sb3_nfhiql.datasets.cache import default_cache_dir
from sb3_nfhiql.tune.sweep import read_runs

HERE = pathlib.Path(__file__).resolve().parent
TUNED = "benchmarks/studies/manipulation/tuned"  # as run.sh's CONF: the script runs from the repository
OUT = "benchmarks/out/manipulation"  # as run.sh's OUT
# Measured on the 2-core VM: cube-single with one process per core, 16 min; scene with one process on a quiet
# core, ~30 min (two processes would take less: not measured, so the budget keeps 30).
GENERATE_MINUTES = {"cube-single-play-v0": 16.0, "scene-play-v0": 30.0}


@dataclass
class Run:
    algo: str
    env: str
    fraction: float
    seed: int
    minutes: float | None  # the estimate; None when no run of the method has finished anywhere yet
    completes_pair: bool
    estimated_on: str | None = None  # the env whose runs gave the estimate, where it is not this run's
    resumes_from: int | None = None  # the checkpoint's step of a stopped attempt; minutes are then what is left

    def label(self) -> str:
        return f"{self.algo} {self.env} {self.fraction:g} seed {self.seed}"

    def estimate(self) -> str:
        if self.minutes is None:
            return "no estimate: no run of it finished yet"
        where = f", from {self.estimated_on}" if self.estimated_on else ""
        if self.resumes_from is not None:
            return f"~{self.minutes:.0f} min left{where}, resumes from step {self.resumes_from}"
        return f"~{self.minutes:.0f} min{where}"


def entries(conf: pathlib.Path, preset: str) -> set[tuple[str, str]]:
    """``(algo, env)`` of every ``ENV@PRESET`` entry in the zoo files of ``conf``: the runs that can start."""
    found = set()
    for path in conf.glob("*.yml"):
        for key in yaml.safe_load(path.read_text()) or {}:
            env, _, name = key.partition("@")
            if name == preset:
                found.add((path.stem, env))
    return found


def remaining_runs(study: pathlib.Path, startable: set[tuple[str, str]],
                   given: dict[tuple[str, str], float] | None = None) -> list[Run]:
    """Every run of the study that has not finished and has its entry in ``startable``, with its estimate: the
    minutes ``given`` for its ``(algo, env)``, else the finished runs'."""
    meta = json.loads((study / "study.json").read_text())
    rows = [r for env in meta["envs"] for r in read_runs(study / env).values() if r["status"] == "ok"]
    done = {(r["algo"], r["env"], r["fraction"], r["seed"]) for r in rows}
    whole = [r for r in rows if r.get("resumed_at") is None and r.get("seconds")]  # a resumed run's are partial

    def estimate(algo: str, env: str) -> tuple[float | None, str | None]:
        if (algo, env) in (given or {}):
            return given[algo, env], "--estimate"
        for same_env in (True, False):
            found = [r for r in whole if r["algo"] == algo and (r["env"] == env) == same_env]
            if found:
                return statistics.median(r["seconds"] for r in found) / 60, None if same_env else found[0]["env"]
        return None, None

    runs = []
    for env in meta["envs"]:
        for seed in meta["seed_list"]:
            for algo in meta["algos"]:
                for fraction in (1.0, 0.5):
                    if (algo, env, fraction, seed) not in done and (algo, env) in startable:
                        minutes, on = estimate(algo, env)
                        pairs = (algo, env, 1.5 - fraction, seed) in done
                        runs.append(Run(algo, env, fraction, seed, minutes, pairs, on))
    return runs


def resume_point(run: Run, out: pathlib.Path, conf: pathlib.Path, preset: str) -> tuple[int, int] | None:
    """``(the step it resumes from, its steps)`` of a stopped attempt at ``run`` in ``out``: the folder that
    ``sweep`` would continue, found by sweep itself from the flags the plan's script gives it; None without one.

    :param run: a remaining run
    :param out: the script's OUT (each env's sweep folder under it)
    :param conf: the zoo files the script trains (``-conf``)
    :param preset: the entry it trains (``ENV@PRESET``)
    """
    if not (out / run.env / run.algo).is_dir():
        return None  # no attempt of this method here (and a method without its entry has no spec to build)
    from sb3_nfhiql.runs import latest_checkpoint
    from sb3_nfhiql.tune.sweep import plan_runs, stopped_run

    # As the script's `sweep --cpus-per-run 1 -f OUT/ENV` builds it: the same flags find the same folder.
    (spec,), _ = plan_runs([run.algo], [run.env], [run.fraction], [run.seed], preset=preset, n_timesteps=None,
                           eval_freq=None, eval_episodes=None, dataset=None, dataset_episodes=None, data_dir=None,
                           conf_file=str(conf), log_folder=(out / run.env).resolve(), threads=1, device="cpu",
                           params=None)
    stopped = stopped_run(spec)
    return None if stopped is None else (latest_checkpoint(stopped)[1], spec["settings"]["n_timesteps"])


def with_resume_points(runs: list[Run], out: pathlib.Path, conf: pathlib.Path, preset: str) -> list[Run]:
    """``runs``, each stopped one with its step and the minutes of its steps left (its estimate scaled)."""
    for run in runs:
        found = resume_point(run, out, conf, preset)
        if found is not None:
            run.resumes_from, steps = found
            if run.minutes is not None:
                run.minutes *= max(0.0, 1.0 - run.resumes_from / steps)
    return runs


def pack(runs: list[Run], cores: int, minutes: float, margin: float) -> tuple[list[list[Run]], list[Run]]:
    """``(runs per core, left out)``: each run, stopped ones, then pair-completing ones and low seeds first, onto
    the least-loaded core where ``margin`` x its estimate still fits in ``minutes``."""
    queues: list[list[Run]] = [[] for _ in range(cores)]
    load = [0.0] * cores
    left = []
    first = sorted(runs, key=lambda r: (r.resumes_from is None, not r.completes_pair, r.seed, -(r.minutes or 0)))
    for run in first:
        core = min(range(cores), key=load.__getitem__)
        if run.minutes is None or load[core] + margin * run.minutes > minutes:
            left.append(run)
            continue
        queues[core].append(run)
        load[core] += margin * run.minutes
    return queues, left


def script(queues: list[list[Run]], generate: list[str], conf: pathlib.Path, preset: str,
           out: pathlib.Path = pathlib.Path(OUT)) -> str:
    """The bash script of a plan: datasets, restore, then one background queue per core."""
    lines = ["#!/usr/bin/env bash", "# Written by benchmarks/studies/manipulation/plan.py; run from the repository.",
             "set -uo pipefail",
             f'out={shlex.quote(str(out))}; results=${{RESULTS:-benchmarks/studies/manipulation}}',
             f"conf={shlex.quote(str(conf))}; preset={shlex.quote(preset)}",
             "export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1", 'mkdir -p "$out"']
    lines += [f"sb3-nfhiql generate --env {env} --n-workers {len(queues)} || exit 1" for env in generate]
    envs = sorted({run.env for queue in queues for run in queue})
    lines += [f'python benchmarks/publish_study.py restore "$out/{env}" "$results/{env}"' for env in envs]
    for core, queue in enumerate(queues):
        if not queue:
            continue
        steps = []
        for run in queue:
            env = shlex.quote(run.env)
            steps.append(f'taskset -c {core} sb3-nfhiql sweep --algos {run.algo} --envs {env} '
                         f'--fractions {run.fraction} --seeds {run.seed} --preset "$preset" -conf "$conf" '
                         f'--cpus-per-run 1 --num-cpus 1 -f "$out/{env}"; '
                         f'python benchmarks/compare.py --report-only --out "$out/{env}" > /dev/null; '
                         f'python benchmarks/publish_study.py publish "$out/{env}" "$results/{env}"')
        lines.append(f'( {"; ".join(steps)} ) >> "$out.core{core}.log" 2>&1 &')
    lines += ['echo "queues started (logs: $out.coreN.log)"', "wait"]
    return "\n".join(lines) + "\n"


def parse_estimate(text: str) -> tuple[str, str, float] | None:
    """``ALGO:ENV=MINUTES`` as ``(algo, env, minutes)``; None when a part is missing or MINUTES is not > 0."""
    key, _, minutes = text.partition("=")
    algo, _, env = key.partition(":")
    try:
        value = float(minutes)
    except ValueError:
        return None
    return (algo, env, value) if algo and env and value > 0 else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, required=True, help="time left for runs, per core")
    parser.add_argument("--cores", type=int, default=2, help="queues side by side, one core each")
    parser.add_argument("--margin", type=float, default=1.1, help="each estimate times this (default 1.1)")
    parser.add_argument("--study", type=pathlib.Path, default=HERE, help="the committed study folder")
    parser.add_argument("-conf", "--conf", type=pathlib.Path, default=pathlib.Path(TUNED),
                        help=f"the folder of zoo files the runs train (default: {TUNED})")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path(OUT),
                        help=f"the runs' folder (each env's sweep folder under it), where stopped runs are found "
                             f"(default: {OUT})")
    parser.add_argument("--preset", default="tuned", help="the entry of each env the runs train (ENV@PRESET)")
    parser.add_argument("--write", type=pathlib.Path, help="also write the plan's bash script here")
    parser.add_argument("--estimate", action="append", default=[], metavar="ALGO:ENV=MINUTES",
                        help="a run's minutes, over what the finished runs say (repeatable)")
    args = parser.parse_args(argv)
    for name in ("minutes", "cores", "margin"):
        if getattr(args, name) <= 0:
            print(f"plan.py: error: --{name}: expected a positive number, found {getattr(args, name)}",
                  file=sys.stderr)
            return 2
    if not (args.study / "study.json").exists():
        print(f"plan.py: error: --study: expected a folder with study.json, found {args.study}", file=sys.stderr)
        return 2
    given = {}
    for text in args.estimate:
        parsed = parse_estimate(text)
        if parsed is None:
            print(f"plan.py: error: --estimate: expected ALGO:ENV=MINUTES with MINUTES > 0, found {text!r}",
                  file=sys.stderr)
            return 2
        algo, env, given[algo, env] = parsed
    meta = json.loads((args.study / "study.json").read_text())
    startable = entries(args.conf, args.preset)
    runs = with_resume_points(remaining_runs(args.study, startable, given), args.out, args.conf, args.preset)
    envs = sorted({run.env for run in runs if run.minutes is not None})
    generate = [env for env in envs if not (default_cache_dir() / f"{env}.npz").exists()]
    budget = args.minutes - sum(GENERATE_MINUTES.get(env, 30.0) for env in generate)
    queues, left = pack(runs, args.cores, budget, args.margin)
    if generate:
        print(f"datasets to generate first: {', '.join(generate)} (budget for runs: {budget:.0f} min)")
    for core, queue in enumerate(queues):
        total = sum(run.minutes for run in queue)
        print(f"core {core} (~{total:.0f} min): "
              + ("; ".join(f"{r.label()} ({r.estimate()})" for r in queue) or "nothing fits"))
    for run in left:
        # A run longer than the whole budget fits no later session either: it needs its checkpoints to outlive one.
        where = ("longer than the budget itself, so it runs across sessions on a machine that keeps its checkpoints"
                 if run.minutes is not None and args.margin * run.minutes > budget else "left for a later session")
        print(f"{where}: {run.label()} ({run.estimate()})")
    missing = [f"{algo} on {env}" for env in meta["envs"] for algo in meta["algos"] if (algo, env) not in startable]
    if missing:
        print(f"not startable, no {args.preset!r} entry in {args.conf}: " + ", ".join(missing))
    if args.write:
        if not any(queues):
            print("plan.py: error: --write: no run fits in the budget, nothing to write", file=sys.stderr)
            return 1
        planned = [env for env in generate if any(r.env == env for q in queues for r in q)]
        args.write.write_text(script(queues, planned, args.conf, args.preset, args.out))
        print(f"wrote {args.write}: bash {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
