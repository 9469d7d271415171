"""How the results record writes a figure: one helper per kind of cell, shared by every table of ``report.py``."""

from __future__ import annotations

import json
import pathlib
import re
import statistics
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_nfhiql.algos import ALGO_PATHS, display_name

TASKS = ("1", "2", "3", "4", "5")
NAMES = {name: display_name(name) for name in ALGO_PATHS}  # how every table names a method


def mean_std(values: Sequence[float], sign: str = "") -> str:
    """``mean ± std`` over seeds, one decimal; a single value alone (a std of 0 would read as no spread, where
    one seed cannot show any); ``sign="+"`` signs the mean."""
    if len(values) == 1:
        return f"{values[0]:{sign}.1f}"
    return f"{statistics.mean(values):{sign}.1f} ± {statistics.stdev(values):.1f}"


def task_cell(fractions: Sequence[float]) -> str:
    """Success per task as whole percentages, ``100/100/5/0/95``."""
    return "/".join(f"{100 * t:.0f}" for t in fractions)


def jsonl(path: pathlib.Path) -> list[dict[str, Any]]:
    """The rows of a ``.jsonl`` file; none when it does not exist (a study not run yet)."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def wall_times(study: pathlib.Path) -> dict[int, float]:
    """``seed -> seconds`` of each run that exited 0, from the study's ``wall_times.txt``."""
    found = re.findall(r"seed (\d+) rc 0 wall ([\d.]+) s", (study / "wall_times.txt").read_text())
    return {int(seed): float(seconds) for seed, seconds in found}


def finished_runs(path: pathlib.Path) -> list[dict[str, Any]]:
    """The latest row of each finished run of a sweep's ``runs.jsonl`` (none when the file is not there)."""
    latest = {(row["algo"], row["env"], row["fraction"], row["seed"]): row for row in jsonl(path)}
    return [r for r in latest.values() if r.get("status") == "ok" and r.get("success")]


def run_figure(row: dict[str, Any]) -> tuple[float, np.ndarray]:
    """A run's figure: the mean of its last three evaluations, overall (%) and per task."""
    return 100 * statistics.mean(row["success"][-3:]), 100 * np.mean(row["task_success_curve"][-3:], axis=0)
