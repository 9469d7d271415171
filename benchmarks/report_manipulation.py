"""The manipulation study's tables in the results record: the comparison on cube-single and scene (every method at
100% and 50% of the episodes, per task, the drop), the paper's half-data claim read from it, and the runs that
chose NF-HIQL's settings on cube-single.

Every function reads ``benchmarks/studies/manipulation/`` (passed in, so that a test can point it at a copy).
"""

from __future__ import annotations

import csv
import json
import pathlib
import statistics
from typing import Any

import numpy as np
from record_cells import NAMES, finished_runs, mean_std, run_figure

from compare import _drop, _drop_difference, _interval, bootstrap_interval

TUNING_TRIALS = 5  # tune.sh's budget per study: a study with fewer finished trials is still running


def _figures(rows: list[dict[str, Any]], algo: str) -> dict[float, list[tuple[float, np.ndarray]]]:
    """``fraction -> each seed's figure`` (seed order) of one method."""
    return {f: [run_figure(r) for r in sorted(rows, key=lambda r: r["seed"])
                if r["algo"] == algo and r["fraction"] == f] for f in (1.0, 0.5)}


def _paired(rows: list[dict[str, Any]], algo: str) -> tuple[list[float], list[float]]:
    """One method's figures at 100% and 50% over the seeds that finished both (a drop compares like with like)."""
    by = {(r["fraction"], r["seed"]): run_figure(r)[0] for r in rows if r["algo"] == algo}
    seeds = sorted(s for f, s in by if f == 1.0 and (0.5, s) in by)
    return [by[1.0, s] for s in seeds], [by[0.5, s] for s in seeds]


def half_data_claim(rows: list[dict[str, Any]]) -> tuple[str, str] | None:
    """The paper's claim on one env (with half the episodes NF-HIQL loses much less than HIQL), as an answer and
    its figure; ``None`` until both methods have a seed at both fractions. The verdict needs 2+ seeds each and a
    95% bootstrap interval of (HIQL's drop - NF-HIQL's) that excludes 0."""
    (nf_full, nf_half), (hi_full, hi_half) = _paired(rows, "nfhiql"), _paired(rows, "hiql")
    if not (nf_full and hi_full):
        return None
    groups = [hi_full, hi_half, nf_full, nf_half]
    gap = float(_drop_difference(*map(np.asarray, groups)))
    figure = (f"drops (100% -> 50%): NF-HIQL {statistics.mean(nf_full) - statistics.mean(nf_half):+.1f} "
              f"(n={len(nf_full)}), HIQL {statistics.mean(hi_full) - statistics.mean(hi_half):+.1f} "
              f"(n={len(hi_full)}); HIQL's - NF-HIQL's {gap:+.1f} {_interval(groups, _drop_difference)} points")
    if min(len(g) for g in groups) < 2:
        return f"no verdict yet ({min(len(nf_full), len(hi_full))} seed)", figure
    lo, hi = bootstrap_interval(groups, _drop_difference)
    if lo > 0:
        answer = "holds: NF-HIQL loses less than HIQL"
    elif hi < 0:
        answer = "reversed: NF-HIQL loses more than HIQL"
    else:
        answer = "not measurable here: the drops differ by less than the seeds' spread"
    return answer, figure


def comparison(study: pathlib.Path) -> str:
    """Per env: every method at 100% and 50% over the seeds that finished, the drop with its bootstrap interval,
    per task at 100%, the half-data claim, and what has not run yet."""
    meta = json.loads((study / "study.json").read_text())
    n_seeds = len(meta["seed_list"])
    lines = []
    for env in meta["envs"]:
        rows = finished_runs(study / env / "runs.jsonl")
        lines += [f"**{env}** (success %, mean of the last three evaluations; mean ± std over seeds, n seeds)", ""]
        if rows:
            lines += ["| method | 100% | 50% | drop [95%] | task 1 | task 2 | task 3 | task 4 | task 5 |",
                      "|---|---|---|---|---|---|---|---|---|"]
        missing = []
        for algo in meta["algos"]:
            figures = _figures(rows, algo)
            done = {f: len(figures[f]) for f in figures}
            if done[1.0] < n_seeds or done[0.5] < n_seeds:
                missing.append(f"{NAMES[algo]} ({done[1.0]} + {done[0.5]} of {n_seeds} + {n_seeds})")
            if not figures[1.0]:
                continue
            full = [o for o, _ in figures[1.0]]
            half = [o for o, _ in figures[0.5]]
            drop = (f"{statistics.mean(full) - statistics.mean(half):+.1f} {_interval([full, half], _drop)}"
                    if half else "-")
            per_task = " | ".join(f"{v:.0f}" for v in np.mean([t for _, t in figures[1.0]], axis=0))
            lines.append(f"| {NAMES[algo]} | {mean_std(full)} (n={len(full)}) | "
                         + (f"{mean_std(half)} (n={len(half)})" if half else "-") + f" | {drop} | {per_task} |")
        claim = half_data_claim(rows)
        if claim:
            lines.append(f"\nThe paper's half-data claim: {claim[0]}; {claim[1]}.")
        if missing:
            lines.append(("\n" if rows else "") + f"Still to run (finished runs at 100% + 50%): {', '.join(missing)}.")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def ranking_cells(study: pathlib.Path) -> list[tuple[str, str, str]]:
    """The package README's row for each env with a finished run at 100%: the methods in the order of their mean
    over seeds (an order, not a verdict: the figure gives each spread), and which are still short of their seeds."""
    meta = json.loads((study / "study.json").read_text())
    n_seeds = len(meta["seed_list"])
    cells = []
    for env in meta["envs"]:
        rows = finished_runs(study / env / "runs.jsonl")
        full = {a: [o for o, _ in _figures(rows, a)[1.0]] for a in meta["algos"]}
        ranked = sorted((a for a in full if full[a]), key=lambda a: statistics.mean(full[a]), reverse=True)
        if not ranked:
            continue
        short = [f"{NAMES[a]} {len(full[a])} of {n_seeds} seeds" for a in ranked if len(full[a]) < n_seeds]
        short += [f"{NAMES[a]} not run" for a in full if not full[a]]
        answer = "by mean: " + ", ".join(NAMES[a] for a in ranked) + (f" (so far: {'; '.join(short)})" if short else "")
        cells.append((f"The methods on {env}, all the episodes (tuned `@cpu` entries, 50k steps)", answer,
                      ", ".join(f"{NAMES[a]} {mean_std(full[a])} (n={len(full[a])})" for a in ranked)))
    return cells


def claim_cells(study: pathlib.Path) -> list[tuple[str, str, str]]:
    """The package README's rows for the half-data claim, one per env that has an answer: question, answer,
    figure."""
    meta = json.loads((study / "study.json").read_text())
    cells = []
    for env in meta["envs"]:
        claim = half_data_claim(finished_runs(study / env / "runs.jsonl"))
        if claim:
            cells.append((f"Half the episodes on {env} (tuned `@cpu` entries, 50k steps): the paper's claim", *claim))
    return cells


def tuning_cells(study: pathlib.Path) -> list[tuple[str, str, str]]:
    """The package README's row for each env whose tuning studies (``tuning/optuna/ALGO-ENV/trials.csv``) have all
    finished their trials: the methods ranked by their best trial, on the tuning episodes (the objective, not a
    held-out figure)."""
    meta = json.loads((study / "study.json").read_text())
    cells = []
    for env in meta["envs"]:
        tables = [study / "tuning" / "optuna" / f"{algo}-{env}" / "trials.csv" for algo in meta["algos"]]
        if not all(t.exists() for t in tables):
            continue
        done = {}
        for algo, table in zip(meta["algos"], tables):
            with table.open(newline="") as f:
                done[algo] = [100 * float(r["success"]) for r in csv.DictReader(f) if r["state"] == "COMPLETE"]
        if min(len(v) for v in done.values()) < TUNING_TRIALS:
            continue
        ranked = sorted(done, key=lambda a: max(done[a]), reverse=True)
        cells.append((f"The best of an equal search on {env} ({TUNING_TRIALS} trials of 20k steps each, one seed, the "
                      "tuning episodes)", " > ".join(NAMES[a] for a in ranked),
                      ", ".join(f"{NAMES[a]} {max(done[a]):.0f}%" for a in ranked)))
    return cells


def heads_figures(study: pathlib.Path) -> str | None:
    """Success at 10k / 20k of the cube-single runs that compare NF-HIQL's settings (``heads/``)."""
    runs = {"NF-HIQL, the authors' settings": "nfhiql_authors_settings", "NF-HIQL, HIQL's": "nfhiql",
            "HIQL's entry": "hiql"}
    cells = []
    for label, name in runs.items():
        found = sorted((study / "heads" / name).glob("**/evaluations.npz"))
        if not found:
            return None
        data = np.load(found[-1])
        at = {int(t): 100 * float(s.mean()) for t, s in zip(data["timesteps"], data["task_successes"])}
        cells.append(f"{label} {at.get(10000, float('nan')):.0f} / {at.get(20000, float('nan')):.0f}%")
    return "; ".join(cells) + " at 10k / 20k"
