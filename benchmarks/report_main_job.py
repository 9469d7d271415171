"""The main job's tables in the results record: ``sb3-nfhiql train`` per seed (as published, re-run), and the
studies of what limits it (the best of 6k steps, a cheaper step, averaged weights, the 8k- and 20k-step
candidates and the screening of the 20k one).

Every function reads one folder of ``benchmarks/studies/main_job/`` (passed in, so that a test can point it at a
copy) and returns markdown lines or a table.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np
from record_cells import TASKS, jsonl, mean_std, task_cell, wall_times


def seeds_table(study: pathlib.Path) -> tuple[list[str], list[float]]:
    """One row per seed of a main-job run: the whole run's wall time, the final evaluation overall and per task, and
    the final model (not ``best_model.zip``) on held-out episodes (``heldout.jsonl``, when there); the lines and
    each seed's success."""
    walls = wall_times(study)
    held = {r["seed"]: r for r in jsonl(study / "heldout.jsonl") if r.get("model") != "best_model.zip"}
    lines = ["| seed | whole run | success | per task (1-5) | held-out episodes |", "|---|---|---|---|---|"]
    overall, minutes = [], []
    for seed in sorted(walls):
        final = json.loads((study / f"seed{seed}" / "summary.json").read_text())["final_eval"]
        overall.append(100 * final["overall_success"])
        minutes.append(walls[seed] / 60)
        per_task = task_cell([final["success_by_task"][t] for t in TASKS])
        h = held.get(seed)
        held_cell = f"{100 * h['overall']:.0f} ({task_cell(h['per_task'])})" if h else "-"
        lines.append(f"| {seed} | {minutes[-1]:.1f} min | {overall[-1]:.0f} | {per_task} | {held_cell} |")
    lines.append(f"| mean ± std | {sum(minutes) / len(minutes):.1f} min | {mean_std(overall)} | | |")
    return lines, overall


def best_model_table(study: pathlib.Path) -> list[str]:
    """The main job trained longer with its best model kept: per seed, the wall time, the best of the run's
    evaluations (its step), and the best and the last model on held-out episodes (``heldout.jsonl``)."""
    walls = wall_times(study)
    held = {(r["seed"], r["model"] == "best_model.zip"): r for r in jsonl(study / "heldout.jsonl")}
    lines = ["| seed | whole run | best evaluation (step) | held out: best model | per task (1-5) "
             "| held out: last model |", "|---|---|---|---|---|---|"]
    scores, last = [], []
    for seed in sorted(walls):
        best = json.loads((study / f"seed{seed}" / "summary.json").read_text())["best_eval"]
        h = held[seed, True]
        scores.append(100 * h["overall"])
        last.append(100 * held[seed, False]["overall"])
        lines.append(f"| {seed} | {walls[seed] / 60:.1f} min | {100 * best['success']:.0f} ({best['timestep']:,}) | "
                     f"**{scores[-1]:.0f}** | {task_cell(h['per_task'])} | {last[-1]:.0f} |")
    minutes = sum(walls.values()) / len(walls) / 60
    lines.append(f"| mean ± std | {minutes:.1f} min | | {mean_std(scores)} | | {mean_std(last)} |")
    return lines


def candidate_table(study: pathlib.Path) -> str:
    """A main-job candidate per seed: the wall time, the run's evaluations, and its final model on held-out
    episodes with the averaged and with the trained weights acting."""
    held = {(r["seed"], r["weights"]): r for name in ("heldout.jsonl", "heldout_trained.jsonl")
            for r in jsonl(study / name)}
    lines = ["| seed | whole run | evaluations (steps) | held out, averaged weights (per task) "
             "| held out, trained weights (per task) |", "|---|---|---|---|---|"]
    for seed, seconds in sorted(wall_times(study).items()):
        curve = np.load(study / f"seed{seed}" / "evaluations.npz")
        evals = ", ".join(f"{100 * np.mean(v):.0f} ({t / 1000:g}k)"
                          for t, v in zip(curve["timesteps"], curve["successes"]))
        cells = [f"{100 * h['overall']:.0f} ({task_cell(h['per_task'])})"
                 if (h := held.get((seed, w))) else "-" for w in ("averaged", "trained")]
        lines.append(f"| {seed} | {seconds / 60:.1f} min | {evals} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def averaged_table(study: pathlib.Path) -> str:
    """Per seed and weights (trained, each average): the success at every checkpoint of the run."""
    rows = jsonl(study / "rows.jsonl")
    checkpoints = sorted({r["steps"] for r in rows if r["model"].split("_")[-1] != "final.zip"})
    lines = ["| seed | weights | " + " | ".join(f"{s / 1000:g}k" for s in checkpoints)
             + " | final (steps) | final per task (1-5) | largest drop |",
             "|---|---|" + "---|" * (len(checkpoints) + 3)]
    order = sorted({(r["seed"], r["weights"]) for r in rows}, key=lambda k: (k[0], k[1] != "trained", k[1]))
    for seed, weights in order:
        mine = {r["model"].split("_")[-1]: r for r in rows if (r["seed"], r["weights"]) == (seed, weights)}
        final = mine["final.zip"]
        curve = [100 * mine[f"{s}.zip"]["overall"] for s in checkpoints]
        points = [*curve, 100 * final["overall"]]
        drop = max(max(a - b for a, b in zip(points, points[1:])), 0)
        lines.append(f"| {seed} | {weights} | " + " | ".join(f"{v:.0f}" for v in curve)
                     + f" | **{100 * final['overall']:.0f}** ({final['steps']:,}) | {task_cell(final['per_task'])} | "
                     f"{drop:.0f} |")
    return "\n".join(lines)


def averaged_spans(study: pathlib.Path) -> str:
    """Each seed's range of success over its checkpoints from 5k steps on, trained weights against the average
    (decay 0.999): the README summary's figure."""
    rows = [r for r in jsonl(study / "rows.jsonl") if r["steps"] >= 5000]
    spans = []
    for weights in ("trained", "average, decay 0.999"):
        per_seed = []
        for seed in sorted({r["seed"] for r in rows}):
            values = [100 * r["overall"] for r in rows if (r["seed"], r["weights"]) == (seed, weights)]
            per_seed.append(f"{min(values):.0f}-{max(values):.0f}")
        spans.append(f"{weights.split(',')[0]} {' / '.join(per_seed)}")
    return "success from 5k steps on, per seed: " + "; ".join(spans)


def faster_steps_table(study: pathlib.Path) -> str:
    """Per candidate and seed: the steps reached in the budget and the success at each checkpoint."""
    rows = jsonl(study / "rows.jsonl")
    lines = ["| candidate | seed | steps in 15 min | 5k | 10k | 15k | final | final per task (1-5) |",
             "|---|---|---|---|---|---|---|---|"]
    for cand, seed in sorted({(r["candidate"], r["seed"]) for r in rows}):
        mine = {r["model"]: r for r in rows if (r["candidate"], r["seed"]) == (cand, seed)}
        final = mine["model_final.zip"]
        cells = [f"{100 * mine[f'model_{k}_steps.zip']['overall']:.0f}" if f"model_{k}_steps.zip" in mine else "-"
                 for k in (5000, 10000, 15000)]
        lines.append(f"| {cand} | {seed} | {final['steps']:,} | " + " | ".join(cells)
                     + f" | **{100 * final['overall']:.0f}** | {task_cell(final['per_task'])} |")
    return "\n".join(lines)


def screening_table(study: pathlib.Path) -> str:
    """Per screened candidate and seed (``CAND_sSEED/``): the run's evaluations at each checkpoint, the last one
    per task, and the best of them (what ``best_model.zip`` holds)."""
    lines = ["| candidate | seed | 5k | 10k | 15k | 20k | 20k per task (1-5) | best (step) |",
             "|---|---|---|---|---|---|---|---|"]
    for run in sorted(p for p in study.iterdir() if (p / "evaluations.npz").exists()):
        cand, _, seed = run.name.rpartition("_s")
        curve = np.load(run / "evaluations.npz")
        by_step = {int(t): v for t, v in zip(curve["timesteps"], curve["successes"])}
        cells = [f"{100 * np.mean(by_step[k]):.0f}" if k in by_step else "-" for k in (5000, 10000, 15000, 20000)]
        last = curve["task_successes"][int(np.argmax(curve["timesteps"]))]
        best = json.loads((run / "summary.json").read_text())["best_eval"]
        lines.append(f"| {cand} | {seed} | " + " | ".join(cells) + f" | {task_cell(list(last))} | "
                     f"{100 * best['success']:.0f} ({best['timestep'] / 1000:g}k) |")
    return "\n".join(lines)
