"""The tables of the results record (``benchmarks/README.md``), generated from the committed study files.

Each table sits in the record between ``<!-- report:NAME -->`` and ``<!-- /report:NAME -->``, and is printed here
from the files of its study under ``benchmarks/studies/`` (``runs.jsonl``, ``summary.json``, result JSON) with the
study's ``study.json`` (the commit, machine, seeds and command behind it). Nothing in those blocks is typed by hand:
``tests/test_report.py`` checks that the committed record is what this script prints.

    python benchmarks/report.py                 # print every table
    python benchmarks/report.py --write         # rewrite the blocks of benchmarks/README.md and README.md
    python benchmarks/report.py --check         # exit 1 naming each block that differs
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import re
import statistics
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the sibling scripts below, also when the tests import this module

from ogbench_parity import last_three  # noqa: E402
from ogbench_parity import table as parity_table  # noqa: E402
from record_cells import NAMES, finished_runs, jsonl, mean_std, run_figure, task_cell, wall_times  # noqa: E402
from report_main_job import (  # noqa: E402
    averaged_spans,
    averaged_table,
    best_model_table,
    candidate_table,
    faster_steps_table,
    screening_table,
    seeds_table,
)
from report_manipulation import claim_cells, comparison, heads_figures, ranking_cells, tuning_cells  # noqa: E402
from value_reference import corner_margin  # noqa: E402

from compare import _drop, _drop_difference, _interval  # noqa: E402

STUDIES = HERE / "studies"
RECORD = HERE / "README.md"


def _provenance(study: str) -> str:
    meta = json.loads((STUDIES / study / "study.json").read_text())
    return (f"\n*{meta['machine']}; commit `{meta['commit']}`; seeds {meta['seeds']}.* "
            f"Reproduce: `{meta['command']}` ([{study}](studies/{study}/)).")


def _budget_rows() -> list[dict[str, Any]]:
    return jsonl(STUDIES / "time_budget" / "rows.jsonl")


def _value_rows() -> list[dict[str, Any]]:
    return [r for path in sorted((STUDIES / "value_reference").glob("*.jsonl")) for r in jsonl(path)]


def _data_figures(regime: str) -> dict[tuple[str, float], list[float]]:
    """``(algo, fraction) -> each seed's figure`` (in seed order) of one regime of the data study."""
    rows = sorted(finished_runs(STUDIES / "data_efficiency" / regime / "runs.jsonl"), key=lambda r: r["seed"])
    return {(a, f): [run_figure(r)[0] for r in rows if r["algo"] == a and r["fraction"] == f]
            for a in ("nfhiql", "hiql") for f in (1.0, 0.5)}


# ---- the tables ---------------------------------------------------------------------------------------------
def main_job() -> str:
    """``sb3-nfhiql train`` from a fresh clone, one row per seed: the current entry first, then the earlier ones as
    published and re-run, and the studies of what limits it."""
    study = STUDIES / "main_job"

    def seeds(folder: str) -> str:
        return "\n".join(seeds_table(study / folder)[0])

    parts = [
        ("**Today's `@main` (0.10.1): 20k steps at the time-budget search's sizes with the `@cpu` entry's high level, "
         "averaged weights acting**, fresh data cache, nothing else running (`sb3-nfhiql train --seed S`):",
         seeds("steps20k"), "main_job/steps20k"),
        ("**The same runs' best evaluation** (`best_model.zip`: evaluations at 10k and 20k) against their last model, "
         "held out:", "\n".join(best_model_table(study / "steps20k")), "main_job/steps20k"),
        ("**How that entry was chosen: candidates at 20k steps, screened on seeds 10-11** (one core each, each run's "
         "own evaluations):", screening_table(study / "steps20k" / "screening"), "main_job/steps20k/screening"),
        ("**The 3k-step `@main` of 0.4.8-0.10.0, as published (0.4.8-0.4.9 code), fresh data cache:**",
         seeds("."), "main_job"),
        ("**The same command with 0.6.0's code (data cached, so ~1 min less):**",
         seeds("v0.6.0"), "main_job/v0.6.0"),
        ("**0.4.9's own code, re-run on today's machine** (its 22 logged training lines are bit-identical to 0.6.0's "
         "seed 0: the code did not move the figure, the machine's arithmetic did):",
         seeds("v0.4.9_today"), "main_job/v0.4.9_today"),
        ("**Trained to 6k steps, the best of 4 evaluations kept** (`best_model.zip`; the first 3k steps are the main "
         "job's own, step for step):", "\n".join(best_model_table(study / "best_of_6k")), "main_job/best_of_6k"),
        ("**More steps in the same time: a cheaper step, 15 minutes of one core** (selection episodes, env seed "
         "5000; each checkpoint and the final model):", faster_steps_table(study / "faster_steps"),
         "main_job/faster_steps"),
        ("**Averaged weights against the trained ones, the same run** (batch 128, 15 minutes of one core; "
         "selection episodes, env seed 5000):", averaged_table(study / "averaged"), "main_job/averaged"),
        ("**A candidate: 8k steps with averaged weights** (`-n 8000 --eval-freq 4000 -params ema_decay:0.999`, "
         "fresh data cache, 3 seeds: `@main` did not take it):", candidate_table(study / "steps8k_averaged"),
         "main_job/steps8k_averaged"),
    ]
    return "\n\n".join(f"{title}\n\n{table}\n{_provenance(name)}" for title, table, name in parts)


def learning() -> str:
    """Success per task and method at 100% of the data (the data study's 50k-step runs)."""
    lines = ["| data | method | success | task 1 | task 2 | task 3 | task 4 | task 5 |",
             "|---|---|---|---|---|---|---|---|"]
    for regime, label in (("full1000", "1000 episodes"), ("scarce100", "100 episodes")):
        rows = [r for r in finished_runs(STUDIES / "data_efficiency" / regime / "runs.jsonl") if r["fraction"] == 1.0]
        for algo in ("nfhiql", "hiql"):
            figures = [run_figure(r) for r in rows if r["algo"] == algo]
            per_task = np.mean([t for _, t in figures], axis=0)
            cells = " | ".join(f"{v:.0f}" for v in per_task)
            lines.append(f"| {label} | {NAMES[algo]} | {mean_std([o for o, _ in figures])} | {cells} |")
    return "\n".join(lines) + "\n" + _provenance("data_efficiency")


def data_question() -> str:
    """The paper's question: how much each method loses when the data is halved, with bootstrap intervals."""
    lines = ["| data (100% -> 50%) | NF-HIQL 100% / 50% | its drop | HIQL 100% / 50% | its drop | "
             "HIQL's drop - NF-HIQL's |", "|---|---|---|---|---|---|"]
    for regime, label in (("full1000", "1000 -> 500 episodes"), ("scarce100", "100 -> 50 episodes")):
        groups = _data_figures(regime)
        cells = []
        for algo in ("nfhiql", "hiql"):
            full, half = groups[algo, 1.0], groups[algo, 0.5]
            drop = statistics.mean(full) - statistics.mean(half)
            cells += [f"{statistics.mean(full):.1f} / {statistics.mean(half):.1f}",
                      f"{drop:+.1f} {_interval([full, half], _drop)}"]
        difference = (statistics.mean(groups["hiql", 1.0]) - statistics.mean(groups["hiql", 0.5])) - (
            statistics.mean(groups["nfhiql", 1.0]) - statistics.mean(groups["nfhiql", 0.5]))
        four = [groups["hiql", 1.0], groups["hiql", 0.5], groups["nfhiql", 1.0], groups["nfhiql", 0.5]]
        cells.append(f"{difference:+.1f} {_interval(four, _drop_difference)}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n" + _provenance("data_efficiency")


def speed() -> str:
    """ms per gradient step against the step's own limit (GFLOP / the GEMM rate measured in the same round)."""
    data = json.loads((STUDIES / "speed" / "v0.5_step_limit_cpu.json").read_text())
    lines = ["| entry | method | threads | precision | ms per step | limit (ms) | x limit |",
             "|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        lines.append(f"| {r['entry']} | {NAMES[r['algo']]} | {r['threads']} | {r['precision']} | "
                     f"{r['ms_per_step']:.1f} | {r['limit_ms']:.1f} | {r['x_limit']:.2f} |")
    ref = json.loads((STUDIES / "speed" / "v0.5_ogbench_reference.json").read_text())
    lines += ["", "| OGBench's sizes: ours / OGBench's JAX HIQL update (median over rounds) | 1 thread | 2 threads |",
              "|---|---|---|"]
    ours = [r for r in ref["rows"] if r["side"] == "ours-torch"]
    for algo, precision in dict.fromkeys((r["algo"], r["precision"]) for r in ours):
        ratio = {r["threads"]: r["ratio_to_jax_update"]["median"] for r in ours
                 if (r["algo"], r["precision"]) == (algo, precision)}
        lines.append(f"| {NAMES[algo]} {precision} | {ratio.get(1, float('nan')):.2f} | "
                     f"{ratio.get(2, float('nan')):.2f} |")
    return "\n".join(lines) + "\n" + _provenance("speed")


def value_reference() -> str:
    """The value's dead-end error on task 3: ours against OGBench's JAX HIQL, same data, sizes and steps."""
    rows = _value_rows()
    if not rows:
        return "*Not measured yet.*\n" + _provenance("value_reference")
    sides = [("ours", "hiql", "ours, HIQL"), ("ours", "nfhiql", "ours, NF-HIQL"),
             ("ogbench", "hiql", "OGBench JAX HIQL"), ("ogbench-std", "hiql", "OGBench JAX HIQL, standardised inputs")]
    steps = sorted({r["step"] for r in rows})
    lines = ["| corner - better exit (per seed) | " + " | ".join(f"{s // 1000}k steps" for s in steps) + " |",
             "|---|" + "---|" * len(steps)]
    for side, algo, label in sides:
        cells = []
        for step in steps:
            margins = [corner_margin(r["values"]) for r in sorted(rows, key=lambda r: r["seed"])
                       if (r["side"], r["algo"], r["step"]) == (side, algo, step)]
            each = ", ".join(f"{m:+.1f}" for m in margins)
            cells.append(f"{mean_std(margins, '+')} ({each})" if margins else "-")
        if any(c != "-" for c in cells):
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n" + _provenance("value_reference")


def _held_out_by_method(rows: list[dict[str, Any]]) -> dict[str, list[float]]:
    """``algo -> each run's held-out success (%)`` for NF-HIQL and HIQL, in the rows' order."""
    return {a: [100 * r["overall"] for r in rows if r["algo"] == a] for a in ("nfhiql", "hiql")}


def _budget_table(rows: list[dict[str, Any]]) -> list[str]:
    """Per method: the steps each seed reached in its minutes, its final model on held-out episodes, and the gap
    NF-HIQL - HIQL with its bootstrap interval."""
    lines = ["| method | minutes | steps reached (per seed) | success, held out (per seed) | mean ± std | "
             "per task (mean) |", "|---|---|---|---|---|---|"]
    for algo in ("nfhiql", "hiql"):
        mine = sorted((r for r in rows if r["algo"] == algo), key=lambda r: r["seed"])
        if not mine:
            continue
        minutes = ", ".join(sorted({f"{r['minutes']:g}" for r in mine}))
        steps = ", ".join(f"{r['steps']:,}" for r in mine)
        success = [100 * r["overall"] for r in mine]
        per_task = task_cell(np.mean([r["per_task"] for r in mine], axis=0))
        lines.append(f"| {NAMES[algo]} | {minutes} | {steps} | {', '.join(f'{v:.0f}' for v in success)} | "
                     f"{mean_std(success)} | {per_task} |")
    groups = list(_held_out_by_method(rows).values())
    if all(groups):
        gap = statistics.mean(groups[0]) - statistics.mean(groups[1])
        lines.append(f"\nNF-HIQL - HIQL: {gap:+.1f} points {_interval(groups, _drop)} (bootstrap 95% over seeds).")
    return lines


def time_budget() -> str:
    """NF-HIQL and HIQL, each its shipped entry, after the same minutes of training, one core each."""
    rows = _budget_rows()
    if not rows:
        return "*Not measured yet.*\n" + _provenance("time_budget")
    return "\n".join(_budget_table(rows)) + "\n" + _provenance("time_budget")


def budget_search() -> str:
    """The same under a search per method with the time objective: each study's trials, its best trial, and that
    entry trained on the comparison seeds and scored on held-out episodes."""
    folder = STUDIES / "time_budget" / "search"
    lines = ["| method | trials: success on tuning episodes (steps) | best trial | what it drew |", "|---|---|---|---|"]
    for algo in ("nfhiql", "hiql"):
        path = folder / algo / "trials.csv"
        if not path.exists():
            continue
        with path.open() as f:
            trials = [t for t in csv.DictReader(f) if t["state"] == "COMPLETE"]
        best = max(trials, key=lambda t: float(t["success"]))
        drawn = ", ".join(f"{k.removeprefix('param:')} {_short(v)}" for k, v in best.items() if k.startswith("param:"))
        each = ", ".join(f"{100 * float(t['success']):.0f} ({int(t['steps']) / 1000:.1f}k)" for t in trials)
        lines.append(f"| {NAMES[algo]} | {each} | {best['trial']} | {drawn} |")
    rows = jsonl(folder / "rows.jsonl")
    lines += ["", "Each best entry trained again on seeds 0-2 for the same minutes, held-out episodes:", "",
              *(_budget_table(rows) if rows else ["*Not run yet.*"])]
    return "\n".join(lines) + "\n" + _provenance("time_budget/search")


def _short(value: str) -> str:
    """A sampled value as the table prints it: numbers to 3 significant digits."""
    try:
        number = float(value)
    except ValueError:
        return value
    return f"{number:.3g}"


def parity() -> str:
    """Ours beside OGBench's JAX agents on the manipulation tasks: same data, sizes, settings, steps, episodes."""
    folders = sorted(path.parent for path in (STUDIES / "ogbench_parity").glob("*/runs.jsonl"))
    lines = []
    for folder in folders:
        lines += [*parity_table(jsonl(folder / "runs.jsonl"), jsonl(folder / "other_runs.jsonl")), ""]
    if not lines:
        return "*Not measured yet.*\n" + _provenance("ogbench_parity")
    return "\n".join(lines).rstrip() + "\n" + _provenance("ogbench_parity")


def manipulation() -> str:
    """The comparison on the manipulation tasks: every method at 100% and 50% of the episodes, per task at 100%,
    the drop with its bootstrap interval and the half-data claim; what has not run yet is named."""
    return comparison(STUDIES / "manipulation") + _provenance("manipulation")


def parity_cells(parity_runs: list[dict], study_link: str) -> list[tuple[str, str, str, str]]:
    """The summary's rows of the parity study: one per env, method and number of updates run by both sides, with
    its verdict (at parity when the gap of the means is within the seeds' spread; none on fewer than 2 seeds)."""
    cells = []
    # By steps too: a longer run of one side (where an env's tasks open) is no seed of the equal-steps comparison.
    for env, algo, steps in dict.fromkeys((r["env"], r["algo"], r["steps"]) for r in parity_runs):
        finals = {side: [last_three(r["curve"]) for r in parity_runs
                         if (r["env"], r["algo"], r["steps"], r["side"]) == (env, algo, steps, side)]
                  for side in ("ours", "ogbench")}
        if not (finals["ours"] and finals["ogbench"]):
            continue
        gap = statistics.mean(finals["ours"]) - statistics.mean(finals["ogbench"])
        spread = max(max(v) - min(v) for v in finals.values())
        if min(len(v) for v in finals.values()) < 2:
            answer = f"no verdict yet: {'within' if abs(gap) <= 10 else 'beyond'} 10 points on too few seeds"
        else:
            answer = ("at parity: the gap is within the seeds' spread" if abs(gap) <= spread
                      else f"ours {'ahead' if gap > 0 else 'behind'} by more than the seeds' spread")
        cells.append((f"{NAMES[algo]} on {env} beside OGBench's JAX {NAMES[algo]} (same data, sizes, {steps // 1000}k "
                      "steps, episodes)", answer,
                      f"last three evaluations: ours {mean_std(finals['ours'])} (n={len(finals['ours'])}), "
                      f"OGBench {mean_std(finals['ogbench'])} (n={len(finals['ogbench'])})",
                      study_link))
    return cells


def summary() -> str:
    """The package README's one table: each question's current figure, with a link to its study."""
    link = "[{0}](benchmarks/studies/{0}/)".format
    cells = []
    figures = {(regime, *key): values for regime in ("full1000", "scarce100")
               for key, values in _data_figures(regime).items()}
    mean = statistics.mean
    cells.append(("Success at 50k steps, 1000 episodes", "NF-HIQL ahead",
                  f"NF-HIQL {mean_std(figures['full1000', 'nfhiql', 1.0])}, "
                  f"HIQL {mean_std(figures['full1000', 'hiql', 1.0])}", link("data_efficiency")))
    drops = {(r, a): mean(figures[r, a, 1.0]) - mean(figures[r, a, 0.5])
             for r in ("full1000", "scarce100") for a in ("nfhiql", "hiql")}
    cells.append(("Half the data (1000 -> 500 / 100 -> 50 episodes): the paper's claim",
                  "neither method loses measurably at this budget",
                  f"drops: NF-HIQL {drops['full1000', 'nfhiql']:+.1f} / {drops['scarce100', 'nfhiql']:+.1f}, "
                  f"HIQL {drops['full1000', 'hiql']:+.1f} / {drops['scarce100', 'hiql']:+.1f} points",
                  link("data_efficiency")))
    rows = _budget_rows()
    if rows:
        by = _held_out_by_method(rows)
        steps = {a: mean(r["steps"] for r in rows if r["algo"] == a) for a in by if by[a]}
        if by["nfhiql"] and by["hiql"]:
            ahead = "NF-HIQL" if mean(by["nfhiql"]) > mean(by["hiql"]) else "HIQL"
            cells.append(("15 minutes of training each, one core", f"{ahead} ahead",
                          f"NF-HIQL {mean_std(by['nfhiql'])} ({steps['nfhiql']:,.0f} steps), "
                          f"HIQL {mean_std(by['hiql'])} ({steps['hiql']:,.0f} steps)", link("time_budget")))
    by = _held_out_by_method(jsonl(STUDIES / "time_budget" / "search" / "rows.jsonl"))
    if by["nfhiql"] and by["hiql"]:
        gap = mean(by["nfhiql"]) - mean(by["hiql"])
        cells.append(("The same, each method's entry the best of an equal search under the time objective",
                      f"{'NF-HIQL' if gap > 0 else 'HIQL'} ahead by {abs(gap):.0f} points "
                      f"{_interval([by['nfhiql'], by['hiql']], _drop)}",
                      f"NF-HIQL {mean_std(by['nfhiql'])}, HIQL {mean_std(by['hiql'])} (held out, seeds 0-2)",
                      link("time_budget/search")))
    _, before = seeds_table(STUDIES / "main_job" / "v0.6.0")
    _, today = seeds_table(STUDIES / "main_job" / "steps20k")
    minutes = [w / 60 for w in wall_times(STUDIES / "main_job" / "steps20k").values()]
    cells.append(("Averaged weights (`ema_decay`) against the trained ones, NF-HIQL, one run per seed",
                  "fewer collapses between checkpoints; the far task and the main job's dip stay",
                  averaged_spans(STUDIES / "main_job" / "averaged"), link("main_job/averaged")))
    cells.append((f"The main job, `sb3-nfhiql train` ({min(minutes):.1f}-{max(minutes):.1f} minutes, 20k steps)",
                  "target (>= 85% on every seed, no task at 0) not met on this machine: task 3 at 0-10%; only "
                  "`@cpu` at batch 256 from 15k steps holds it on every seed (6 of 6 runs), ~23 minutes here",
                  f"{mean_std(today)} ({len(today)} seeds; the 3k-step job it replaces: {mean_std(before)})",
                  link("main_job")))
    rows = _value_rows()
    if rows:
        last = max(r["step"] for r in rows)
        margin = {side: [corner_margin(r["values"]) for r in rows if r["side"] == side and r["step"] == last
                         and r["algo"] == "hiql"] for side in ("ours", "ogbench")}
        if margin["ours"] and margin["ogbench"]:
            cells.append(("Task 3's dead-end corner: our bug or the method's?", "the method's: OGBench's HIQL "
                          "learns the same value error", f"corner - better exit at {last // 1000}k steps: ours "
                          f"{mean_std(margin['ours'], '+')}, OGBench {mean_std(margin['ogbench'], '+')}",
                          link("value_reference")))
    parity_runs = [r for path in sorted((STUDIES / "ogbench_parity").glob("*/runs.jsonl")) for r in jsonl(path)]
    cells += parity_cells(parity_runs, link("ogbench_parity"))
    for run in (r for path in sorted((STUDIES / "ogbench_parity").glob("*/other_runs.jsonl")) for r in jsonl(path)):
        curve = ", ".join(f"{p['overall']:.0f}% at {p['step'] // 1000}k" for p in run["curve"])
        cells.append((f"{NAMES[run['algo']]} on {run['env']} (`{run['entry']}`, one seed)", "a first run, not a study",
                      curve, link("ogbench_parity")))
    cells += [(q, a, f, link("manipulation")) for q, a, f in
              tuning_cells(STUDIES / "manipulation") + ranking_cells(STUDIES / "manipulation")
              + claim_cells(STUDIES / "manipulation")]
    heads = heads_figures(STUDIES / "manipulation")
    if heads:
        cells.append(("NF-HIQL on cube-single-play-v0 at 20k steps: HIQL's settings or the paper authors'? (one seed)",
                      "the authors': NF-HIQL's `@cpu` entry has them since 0.10.1", heads,
                      link("manipulation")))
    speed_rows = json.loads((STUDIES / "speed" / "v0.5_step_limit_cpu.json").read_text())["rows"]
    nf = [r["x_limit"] for r in speed_rows if r["algo"] == "nfhiql"]
    cells.append(("An NF-HIQL step against its arithmetic limit (`@cpu` sizes)", "1.4x at best (bf16, 1 thread)"
                  if min(nf) < 1.5 else "above 1.5x", f"{min(nf):.2f}-{max(nf):.2f}x the limit", link("speed")))
    lines = ["| question | answer | figure | study |", "|---|---|---|---|"]
    lines += [f"| {q} | {a} | {f} | {s} |" for q, a, f, s in cells]
    return "\n".join(lines)


SECTIONS: dict[str, Callable[[], str]] = {
    "main_job": main_job, "learning": learning, "data": data_question, "budget": time_budget,
    "budget_search": budget_search, "value": value_reference, "speed": speed, "parity": parity,
    "manipulation": manipulation, "summary": summary,
}
# Which blocks each committed file holds.
RECORDS = {RECORD: ["main_job", "learning", "data", "budget", "budget_search", "value", "parity", "manipulation",
                    "speed"],
           HERE.parent / "README.md": ["summary"]}


# ---- the record ---------------------------------------------------------------------------------------------
def _block(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- report:{name} -->\n)(.*?)(<!-- /report:{name} -->)", re.S)


def _targets(record: pathlib.Path | None) -> dict[pathlib.Path, list[str]]:
    return RECORDS if record is None else {record: list(SECTIONS)}


def stale_blocks(record: pathlib.Path | None = None) -> list[str]:
    """The blocks that differ from what this script prints (or are missing): every committed file's, or every
    section's in ``record``."""
    stale = []
    for path, names in _targets(record).items():
        text = path.read_text()
        for name in names:
            match = _block(name).search(text)
            if match is None or match.group(2) != SECTIONS[name]() + "\n":
                stale.append(name)
    return stale


def write(record: pathlib.Path | None = None) -> list[str]:
    """Rewrite the blocks (every committed file's, or every section's in ``record``); the names that changed."""
    changed = []
    for path, names in _targets(record).items():
        text = path.read_text()
        for name in names:
            pattern = _block(name)
            if pattern.search(text) is None:
                raise SystemExit(f"{path}: expected a block <!-- report:{name} --> ... <!-- /report:{name} -->, "
                                 "found none")
            new = pattern.sub(lambda m, body=SECTIONS[name](): m.group(1) + body + "\n" + m.group(3), text)
            if new != text:
                changed.append(name)
            text = new
        path.write_text(text)
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", action="store_true", help="rewrite the blocks of the record")
    group.add_argument("--check", action="store_true", help="exit 1 when a block differs from the files")
    parser.add_argument("--record", type=pathlib.Path, default=None,
                        help="one file holding every block (default: benchmarks/README.md and the package README)")
    args = parser.parse_args(argv)
    if args.write:
        print("rewrote:", ", ".join(write(args.record)) or "nothing (up to date)")
    elif args.check:
        stale = stale_blocks(args.record)
        if stale:
            print(f"{args.record or 'the record'}: out of date: {', '.join(stale)} "
                  "(python benchmarks/report.py --write)", file=sys.stderr)
            return 1
    else:
        for name, make in SECTIONS.items():
            print(f"<!-- report:{name} -->\n{make()}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
