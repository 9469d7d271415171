"""Why NF-HIQL was behind HIQL on cube-single: each level's head swapped, then the settings, one seed, the
tuning's budget.

Every run is ``sb3-nfhiql train --env cube-single-play-v0 --preset cpu`` at 20k steps, evaluated at 10k and 20k
on its own episodes (10 per task), training seed 100 (the tuning's), one thread; the runs differ only in what
``RUNS`` names, NF-HIQL's over the 0.10.1 entry (``ENTRY_0_10_1``). The value function and the batches do not
depend on the actors, so every NF-HIQL and HIQL run that keeps the entry's value settings sees the same advantages
step for step: what differs is the model of each level's policy (or, for the last three runs, what the levels are
asked to model).

    python benchmarks/studies/manipulation/heads.py run OUT [NAME ...]   # trains what OUT lacks, in turn
    python benchmarks/studies/manipulation/heads.py table OUT            # the table, from OUT/NAME/**/evaluations.npz

A run whose ``evaluations.npz`` reaches 20k steps is skipped by ``run``. ``table`` also gives the high level's
share of AWR weights at the clip over the run's last 5k steps (``train/high_actor/weight_clipped`` of ``progress.csv``).
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import subprocess
import sys

import numpy as np

ENV, STEPS = "cube-single-play-v0", 20000
VALUE = "value_hidden=(256, 256, 256)"
FLOW = "dict(n_couplings=4, hidden=(128, 128))"  # the @cpu entry's flows
GAUSSIAN = "dict(hidden=(256, 256, 256))"  # HIQL's @cpu actors
NFGCBC_FLOW = ("dict(n_couplings=6, hidden=(256, 256), permutation='lu', layer_norm=True, "
               "context_encoder=(512, 512, 512, 512), context_features=64, noise_std=0.1)")
# NF-HIQL's cube entry as these runs started from (0.10.1: HIQL's OGBench settings), pinned under every NF-HIQL run
# so that the runs stay what they were after the entry took the paper authors' settings.
ENTRY_0_10_1 = ["expectile:0.7", "high_alpha:3.0", "low_alpha:3.0", "subgoal_steps:10", "subgoal_space:rep"]
# The paper authors' settings but for their subgoal space (state), which the runs below take or leave.
AUTHORS = ["expectile:0.9", "high_alpha:0.3", "low_alpha:0.3", "subgoal_steps:40"]
# name: (algo, -params over the entry, what it is)
RUNS: dict[str, tuple[str, list[str], str]] = {
    "hiql": ("hiql", [], "HIQL's `@cpu` entry (Gaussian actors at both levels)"),
    "nfhiql": ("nfhiql", [], "NF-HIQL's `@cpu` entry of 0.10.1 (flows at both levels, HIQL's settings)"),
    "nfhiql_high_gaussian": ("nfhiql", [
        f"policy_kwargs:dict({VALUE}, high_actor_head='gaussian', high_actor_kwargs={GAUSSIAN}, "
        f"low_actor_kwargs={FLOW})"], "NF-HIQL, HIQL's Gaussian at the high level"),
    "nfhiql_low_gaussian": ("nfhiql", [
        f"policy_kwargs:dict({VALUE}, high_actor_kwargs={FLOW}, low_actor_head='gaussian', "
        f"low_actor_kwargs={GAUSSIAN})"], "NF-HIQL, HIQL's Gaussian at the low level"),
    "nfhiql_high_encoder": ("nfhiql", [
        f"policy_kwargs:dict({VALUE}, high_actor_kwargs=dict(n_couplings=4, hidden=(128, 128), "
        f"context_encoder=(256, 256, 256)), low_actor_kwargs={FLOW})"],
        "NF-HIQL, a 3x256 context encoder on the high level's flow (as pointmaze's `@cpu`)"),
    "nfhiql_high_alpha0.3": ("nfhiql", ["high_alpha:0.3"], "NF-HIQL, high-level temperature 0.3 (entry: 3)"),
    "nfhiql_low_nfgcbc_flow": ("nfhiql", [
        f"policy_kwargs:dict({VALUE}, high_actor_kwargs={FLOW}, low_actor_kwargs={NFGCBC_FLOW})"],
        "NF-HIQL, NF-GCBC's flow at the low level"),
    # The runs below change what the levels are asked to model, not only their heads.
    "nfhiql_state_subgoals": ("nfhiql", ["subgoal_space:state"],
                              "NF-HIQL, subgoals in the standardised state (the paper authors' code) instead of phi"),
    # Expectile and subgoal steps change the value function and the batches: not the same advantages as above.
    "nfhiql_authors_settings": ("nfhiql", ["subgoal_space:state", *AUTHORS],
        "NF-HIQL, the authors' settings at the `@cpu` sizes: state subgoals, expectile 0.9, temperatures 0.3, "
        "subgoal steps 40"),
    "nfhiql_authors_settings_phi": ("nfhiql", AUTHORS,
                                    "NF-HIQL, the authors' settings but subgoals in phi (the entry's)"),
}


def command(name: str, out: pathlib.Path) -> list[str]:
    algo, params, _ = RUNS[name]
    params = (ENTRY_0_10_1 if algo == "nfhiql" else []) + params  # a later key:value wins
    cmd = ["sb3-nfhiql", "train", "--algo", algo, "--env", ENV, "--preset", "cpu", "-n", str(STEPS),
           "--eval-freq", str(STEPS // 2), "--eval-episodes", "10", "--seed", "100", "--threads", "1",
           "--no-progress", "-f", str(out / name)]
    return cmd + (["-params", *params] if params else [])


def evaluations(folder: pathlib.Path) -> dict[int, np.ndarray] | None:
    """Per-task success at each evaluated step of the run under ``folder``."""
    found = sorted(folder.glob("**/evaluations.npz"))
    if not found:
        return None
    data = np.load(found[-1])
    return {int(t): data["task_successes"][i] for i, t in enumerate(data["timesteps"])}


def weight_clipped(folder: pathlib.Path) -> float | None:
    found = sorted(folder.glob("**/progress.csv"))
    if not found:
        return None
    with found[-1].open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("train/high_actor/weight_clipped")]
    if not rows:
        return None
    last = max(int(r["train/n_updates"]) for r in rows)
    return float(np.mean([float(r["train/high_actor/weight_clipped"]) for r in rows
                          if int(r["train/n_updates"]) > last - 5000]))


def table(out: pathlib.Path) -> str:
    lines = ["| run | what | 10k | 20k | per task at 20k | high weights at the clip |", "|---|---|---|---|---|---|"]
    for name, (_, _, what) in RUNS.items():
        evals = evaluations(out / name) or {}
        cells = [f"{100 * evals[t].mean():.0f}" if t in evals else "-" for t in (STEPS // 2, STEPS)]
        tasks = " / ".join(f"{100 * s:.0f}" for s in evals[STEPS]) if STEPS in evals else "-"
        clipped = weight_clipped(out / name)
        lines.append(f"| {name} | {what} | {cells[0]} | {cells[1]} | {tasks} | "
                     f"{'-' if clipped is None else f'{100 * clipped:.0f}%'} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("action", choices=["run", "table"])
    parser.add_argument("out", type=pathlib.Path, help="the folder of the runs (one sub-folder per name)")
    parser.add_argument("names", nargs="*", help=f"runs to train (default: all of {', '.join(RUNS)})")
    args = parser.parse_args()
    unknown = sorted(set(args.names) - set(RUNS))
    if unknown:
        parser.error(f"names: expected some of {', '.join(RUNS)}, found {', '.join(unknown)}")
    if args.action == "table":
        print(table(args.out))
        return
    for name in args.names or RUNS:
        if STEPS in (evaluations(args.out / name) or {}):
            print(f"{name}: done, skipped")
            continue
        print(f"{name}: {' '.join(command(name, args.out))}", flush=True)
        if subprocess.run(command(name, args.out)).returncode != 0:
            sys.exit(f"heads.py: error: the run {name} failed")


if __name__ == "__main__":
    main()
