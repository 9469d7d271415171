"""What limits the main job, across every study of it: which entries hold both far tasks (3 and 4) on every seed.

The target asks >= 85% on every seed with no task at 0%. Tasks 1, 2 and 5 are at 90-100% in nearly every run
below, so a run meets it or not on tasks 3 and 4. This prints, from the studies' committed rows, each entry and
step count with every run's overall success and its tasks 3 and 4, and how many runs meet the bar. Each run's
last model (or the named checkpoint), as the study scored it (held-out or selection episodes, 20 per task).

    python benchmarks/studies/main_job/far_tasks.py
"""

import json
import pathlib
import re
from collections.abc import Callable, Iterator

STUDIES = pathlib.Path(__file__).resolve().parents[1]

Run = tuple[int, float, list[float]]  # seed, overall success, success per task


def _rows(path: str) -> Iterator[dict]:
    with open(STUDIES / path) as f:
        yield from (json.loads(line) for line in f if line.strip())


def _checkpoints(path: str, pattern: str, steps: int) -> list[Run]:
    """Rows of an ablation file whose ``config`` names run ``nfhiql_sS`` and checkpoint ``steps``; where a row was
    scored twice, the one on the run's own env seed (``|seedS``) is kept."""
    runs: dict[int, Run] = {}
    for row in _rows(path):
        match = re.search(pattern.format(steps=steps), row["config"])
        if match:
            seed = int(match.group(1))
            if seed not in runs or row["config"].endswith(f"|seed{seed}"):
                runs[seed] = (seed, row["overall"], row["per_task"])
    return [runs[s] for s in sorted(runs)]


def _selected(path: str, keep: Callable[[dict], bool]) -> list[Run]:
    return [(r["seed"], r["overall"], r["per_task"]) for r in _rows(path) if keep(r)]


def _screened(*names: str) -> list[Run]:
    runs = []
    for name in names:
        final = json.loads((STUDIES / "main_job/steps20k/screening" / name / "summary.json").read_text())["final_eval"]
        per_task = [final["success_by_task"][str(t)] for t in range(1, 6)]
        runs.append((int(name.split("_s")[1]), final["overall_success"], per_task))
    return runs


_CAPACITY = r"capacity/nfhiql_s(\d)_high_kw=[^/]*context_encoder256,256,256/model_{steps}_steps\.zip"
_BF16 = r"precision/nfhiql_s(\d)_precision=bf16/model_{steps}(?:_steps)?\.zip"


def groups() -> list[tuple[str, int, str, list[Run]]]:
    """(entry, batch, steps, runs) for every entry and step count the studies scored."""
    last = "pointmaze-medium-navigate-v0.zip"
    ablations = [(f"`@cpu`, {precision} (ablations, {study})", 256, f"{steps // 1000}k",
                  _checkpoints(f"ablations/{path}", pattern, steps))
                 for precision, study, path, pattern in (("fp32", "capacity", "context_encoder_cpu.jsonl", _CAPACITY),
                                                         ("bf16", "bf16", "bf16_cpu.jsonl", _BF16))
                 for steps in (10000, 15000, 20000)]
    return ablations + [
        ("`@cpu`, bf16, 15 min of one core (time_budget, held out)", 256, "10.4-10.7k",
         _selected("time_budget/rows.jsonl", lambda r: r["run"].startswith("nfhiql"))),
        ("`@cpu`, averaged weights (steps8k_averaged, held out)", 256, "8k",
         _selected("main_job/steps8k_averaged/heldout.jsonl", lambda r: r["model"] == last)),
        ("`@cpu` at batch 128 (faster_steps)", 128, "14.2-14.6k",
         _selected("main_job/faster_steps/rows.jsonl",
                   lambda r: r["candidate"] == "batch 128" and r["model"] == "model_final.zip")),
        ("`@cpu` at batch 128, averaged weights (averaged)", 128, "12.9-13.1k",
         _selected("main_job/averaged/rows.jsonl",
                   lambda r: r["weights"] == "average, decay 0.999" and r["model"] == "ema0.999_final.zip")),
        ("time-budget search's entry, 15 min of one core (held out)", 128, "24.7-27.2k",
         _selected("time_budget/search/rows.jsonl", lambda r: r["algo"] == "nfhiql")),
        ("today's `@main` (steps20k, held out)", 128, "20k",
         _selected("main_job/steps20k/heldout.jsonl", lambda r: r["model"] == last)),
        ("today's `@main` (steps20k/screening)", 128, "20k", _screened("A_s10", "A_s11")),
    ]


def meets_bar(overall: float, per_task: list[float]) -> bool:
    return overall >= 0.85 - 1e-9 and min(per_task) > 0


def table() -> str:
    lines = ["| entry (study) | batch | steps | seed: overall (task 3, task 4) | runs at >= 85%, no task at 0 |",
             "|---|---|---|---|---|"]
    total = {256: [0, 0], 128: [0, 0]}
    for entry, batch, steps, runs in groups():
        cells = ", ".join(f"{s}: {100 * o:.0f} ({100 * t[2]:.0f}, {100 * t[3]:.0f})" for s, o, t in runs)
        met = sum(meets_bar(o, t) for _, o, t in runs)
        total[batch][0] += met
        total[batch][1] += len(runs)
        lines.append(f"| {entry} | {batch} | {steps} | {cells} | {met} of {len(runs)} |")
    for batch, (met, n) in total.items():
        lines.append(f"\nBatch {batch}: {met} of {n} runs meet the bar.")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table())
