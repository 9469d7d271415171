"""The paper's comparison: algorithms x tasks x data fraction x seeds, in the OGBench protocol.

    python benchmarks/compare.py --config cpu --seeds 0 1 2 --workers 2          # sized for a 2-core CPU
    python benchmarks/compare.py --config full --gpus-per-run 0.5 --seeds 0 1 2 3 4   # the paper's protocol (1M steps)
    python benchmarks/compare.py --config full --address auto ...                 # the same on a Ray cluster
    python benchmarks/compare.py --report-only --out benchmarks/out/compare       # table and plots from raw results
    python benchmarks/compare.py --config cpu --max-episodes 100 --out benchmarks/out/scarce  # 100 vs 50 episodes

The runs are a sweep (:func:`sb3_nfhiql.tune.sweep.sweep`, one Ray task per run, Ray embedded on this machine
unless ``--address`` names a cluster): each is ``sb3-nfhiql train`` with the config's preset, into
``OUT/ALGO/ENV_N``, with ``fraction`` a seeded random half of the episodes (the seed of the split is the run's
seed), evaluated on the 5 tasks at regular points. The figure of a run is the mean of its last three evaluations
(OGBench: 800k, 900k, 1M). Raw results go to ``OUT/runs.jsonl`` (re-running skips finished runs and retries failed
ones); ``table.md`` has the paper's form (mean +- std over seeds, and each seed's value), the drop from the
larger to the smaller fraction with a bootstrap 95% interval, and the difference of two algorithms' drops (the
paper's claim is that NF-HIQL's is smaller than HIQL's); ``curves.png`` and ``fractions.png`` the plots.
"""

from __future__ import annotations

import argparse
import itertools
import pathlib
import statistics
import sys
from collections.abc import Iterator
from typing import Any

from record_cells import mean_std, task_cell

from sb3_nfhiql.algos import ALGO_PATHS, display_name

CONFIGS: dict[str, dict[str, Any]] = {
    # zoo_configs' ENV@cpu entries, a few evaluations with few episodes: fits a 2-core CPU.
    "cpu": dict(
        preset="cpu", algos=["nfhiql", "hiql"], tasks=["pointmaze-medium-navigate-v0"], fractions=[1.0, 0.5],
        n_timesteps=None, n_evals=4, episodes_per_task=10,
    ),
    # The paper's / OGBench's protocol: reference entries, 1M steps, evaluations every 100k, 50 episodes per task.
    "full": dict(
        preset="reference", algos=["nfhiql", "hiql", "gciql", "nfgciql", "gcbc"],
        tasks=["pointmaze-medium-navigate-v0", "pointmaze-large-navigate-v0", "antmaze-medium-navigate-v0",
               "antsoccer-medium-navigate-v0", "antsoccer-arena-navigate-v0", "cube-single-play-v0", "scene-play-v0"],
        fractions=[1.0, 0.5], n_timesteps=1_000_000, n_evals=10, episodes_per_task=50,
    ),
}


def report_rows(out: pathlib.Path) -> list[dict[str, Any]]:
    """The finished runs of ``out/runs.jsonl`` (the latest row of each), with ``task`` and ``final`` (the mean of
    the last three evaluations); rows written before compare.py ran on the sweep already carry both.

    :param out: the comparison's folder
    """
    from sb3_nfhiql.tune.sweep import read_runs

    rows = []
    for row in read_runs(out).values():
        if row.get("status") != "ok" or not row.get("success"):
            continue
        rows.append({**row, "task": row.get("task", row["env"]),
                     "final": row.get("final", statistics.mean(row["success"][-3:]))})
    return rows


def evaluated_run_folders(out: pathlib.Path) -> Iterator[tuple[pathlib.Path, dict[str, Any], float]]:
    """Each run folder ``out/ALGO/ENV_N`` that has an ``evaluations.npz``, with its ``ENV/args.yml`` and data
    fraction, finished or not (folders without ``args.yml`` are skipped).

    :param out: the comparison's folder
    """
    from sb3_nfhiql.run_files import read_run_file

    for evals in sorted(out.glob("*/*/evaluations.npz")):
        args_files = sorted(evals.parent.glob("*/args.yml"))
        if args_files:
            args = read_run_file(args_files[0])
            yield evals.parent, args, float(args.get("dataset_fraction") or 1.0)


def _planned_steps(run_dir: pathlib.Path, args: dict[str, Any]) -> int | None:
    """The steps a run was started for: ``-n`` when given, else its entry's ``n_timesteps`` (``config.yml``, the
    resolved hyperparameters; ``args.yml`` holds ``None`` when the command left ``-n`` out)."""
    from sb3_nfhiql.run_files import read_run_file

    if args.get("n_timesteps") is not None:
        return int(args["n_timesteps"])
    for config in sorted(run_dir.glob("*/config.yml")):
        steps = (read_run_file(config) or {}).get("n_timesteps")
        if steps is not None:
            return int(steps)
    return None


def unfinished_runs(out: pathlib.Path, finished: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Run folders ``out/ALGO/ENV_N`` with evaluations but no finished row: a stopped or still running study's
    progress, which its next run resumes from the latest checkpoint.

    :param out: the comparison's folder
    :param finished: :func:`report_rows`
    """
    import numpy as np

    from sb3_nfhiql.tune.sweep import run_key

    # By the run's key, not its folder: a row restored from another machine names a folder there, which here may
    # hold another run.
    done = {run_key(r) for r in finished}
    runs = []
    for run_dir, args, fraction in evaluated_run_folders(out):
        if run_key({**args, "fraction": fraction}) in done:
            continue
        with np.load(run_dir / "evaluations.npz") as data:
            tasks = np.asarray(data["task_successes"], float)
            runs.append({"algo": args["algo"], "task": args["env"], "fraction": fraction,
                         "seed": args["seed"], "n_timesteps": _planned_steps(run_dir, args), "run_dir": str(run_dir),
                         "timesteps": [int(t) for t in data["timesteps"]], "success": tasks.mean(axis=1).tolist()})
    return runs


def bootstrap_interval(samples: list[list[float]], statistic: Any, n: int = 10_000, seed: int = 0,
                       level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic(*resampled)``: each list of ``samples`` is resampled with
    replacement on its own (seeds are independent runs; with 3 seeds the interval is crude, and says so by its width).

    :param samples: one list of per-seed values per group
    :param statistic: a function of the resampled groups (numpy arrays of shape ``(n, len(group))``) to ``(n,)``
    :param n: bootstrap draws
    :param seed: the draws' seed (the interval is reproducible)
    :param level: coverage
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    draws = [np.asarray(g, dtype=float)[rng.integers(0, len(g), size=(n, len(g)))] for g in samples]
    values = statistic(*draws)
    tail = 100 * (1 - level) / 2
    return float(np.percentile(values, tail)), float(np.percentile(values, 100 - tail))


def _drop(full: Any, half: Any) -> Any:
    return full.mean(axis=-1) - half.mean(axis=-1)


def _drop_difference(base_full: Any, base_half: Any, flow_full: Any, flow_half: Any) -> Any:
    return _drop(base_full, base_half) - _drop(flow_full, flow_half)


def _interval(groups: list[list[float]], statistic: Any) -> str:
    # Resampling one seed gives that seed back: a zero-width interval that would read as certainty.
    if min(len(g) for g in groups) < 2:
        return "[no interval: 1 seed]"
    lo, hi = bootstrap_interval(groups, statistic)
    return f"[{lo:+.1f}, {hi:+.1f}]"


def _last_three_per_task(row: dict[str, Any]) -> Any:
    import numpy as np

    return np.mean(row["task_success_curve"][-3:], axis=0)


def _steps(t: int) -> str:
    return f"{t // 1000}k" if t >= 1000 else str(t)


def _each_run(rows: list[dict[str, Any]], tasks: list[str], algos: list[str], fractions: list[float]) -> list[str]:
    # The per-seed values behind every mean, with what reproduces a run (its threads) and what it cost.
    lines = ["\n**Each run** (success % at each evaluation; the figure is the mean of the last three)\n",
             "| task | algorithm | fraction | seed | success at each evaluation | figure | per task, last three "
             "| threads | seconds (of a resumed run: from its checkpoint on) |",
             "|---|---|---|---|---|---|---|---|---|"]
    order = {key: i for i, key in enumerate(itertools.product(tasks, algos, fractions))}
    for r in sorted(rows, key=lambda r: (order[r["task"], r["algo"], r["fraction"]], r["seed"])):
        curve = ", ".join(f"{_steps(t)}: {100 * v:.0f}" for t, v in zip(r["timesteps"], r["success"]))
        per_task = task_cell(_last_three_per_task(r)) if r.get("task_success_curve") else "-"
        seconds = f"{r['seconds']:.0f}" if r.get("seconds") is not None else "-"
        if r.get("resumed_at"):  # the seconds of the last process only
            seconds += f" (from {_steps(r['resumed_at'])})"
        lines.append(f"| {r['task']} | {display_name(r['algo'])} | {int(100 * r['fraction'])}% | {r['seed']} | "
                     f"{curve} | {100 * r['final']:.1f} | {per_task} | {r.get('threads', '-')} | {seconds} |")
    return lines


def report(out: pathlib.Path) -> str:
    """Markdown table (mean +- std over seeds of the final success, %) and plots, from ``runs.jsonl``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = report_rows(out)
    if not rows:
        raise SystemExit(f"{out / 'runs.jsonl'}: expected finished runs, found none")
    algos = sorted({r["algo"] for r in rows}, key=list(ALGO_PATHS).index)  # the registry's order
    tasks = sorted({r["task"] for r in rows})
    fractions = sorted({r["fraction"] for r in rows}, reverse=True)

    def cell(algo: str, task: str, fraction: float) -> tuple[list[float], str]:
        vals = [100 * r["final"] for r in rows if (r["algo"], r["task"], r["fraction"]) == (algo, task, fraction)]
        if not vals:
            return vals, "-"
        seeds = ": " + ", ".join(f"{v:.0f}" for v in vals) if len(vals) > 1 else ""  # one seed: its value is the mean
        return vals, f"{mean_std(vals)} (n={len(vals)}{seeds})"

    lines = []
    for fraction in fractions:
        lines.append(f"\n**{int(100 * fraction)}% of the dataset** (success %, mean ± std over seeds)\n")
        lines.append("| task | " + " | ".join(display_name(a) for a in algos) + " |")
        lines.append("|---" * (len(algos) + 1) + "|")
        for task in tasks:
            lines.append(f"| {task} | " + " | ".join(cell(a, task, fraction)[1] for a in algos) + " |")
    if len(fractions) == 2:
        lines.append(f"\n**Drop from {int(100 * fractions[0])}% to {int(100 * fractions[1])}% of the data** "
                     "(percentage points, mean over seeds [bootstrap 95% interval]; lower is better)\n")
        lines.append("| task | " + " | ".join(display_name(a) for a in algos) + " |")
        lines.append("|---" * (len(algos) + 1) + "|")
        for task in tasks:
            cells = []
            for a in algos:
                full, half = cell(a, task, fractions[0])[0], cell(a, task, fractions[1])[0]
                if full and half:
                    cells.append(f"{statistics.mean(full) - statistics.mean(half):+.1f} "
                                 + _interval([full, half], _drop))
                else:
                    cells.append("-")
            lines.append(f"| {task} | " + " | ".join(cells) + " |")
        pairs = [(a, b) for a, b in (("hiql", "nfhiql"), ("gciql", "nfgciql"), ("gcbc", "nfgcbc"))
                 if a in algos and b in algos]
        for base, flow in pairs:
            lines.append(f"\n**{display_name(base)}'s drop minus {display_name(flow)}'s** (points [bootstrap 95% "
                         f"interval]; above 0: {display_name(flow)} loses less)\n")
            lines.append("| task | difference |")
            lines.append("|---|---|")
            for task in tasks:
                groups = [cell(a, task, f)[0] for a in (base, flow) for f in fractions]
                if not all(groups):
                    lines.append(f"| {task} | - |")
                    continue
                diff = _drop_difference(*map(np.asarray, groups))
                lines.append(f"| {task} | {float(diff):+.1f} {_interval(groups, _drop_difference)} |")
    lines.append("\n**Per task** (success %, mean over seeds of each run's last three evaluations; "
                 "tasks 1-5 of each env)\n")
    lines.append("| task | algorithm | fraction | seeds | per task |")
    lines.append("|---|---|---|---|---|")
    for task, algo, fraction in itertools.product(tasks, algos, fractions):
        runs = [r for r in rows if (r["algo"], r["task"], r["fraction"]) == (algo, task, fraction)
                and r.get("task_success_curve")]
        if runs:
            per_task = np.mean([_last_three_per_task(r) for r in runs], axis=0)
            lines.append(f"| {task} | {display_name(algo)} | {int(100 * fraction)}% | {len(runs)} | "
                         f"{task_cell(per_task)} |")
    lines += _each_run(rows, tasks, algos, fractions)
    unfinished = unfinished_runs(out, rows)
    if unfinished:
        lines.append("\n**Not finished** (left out above; a re-run of the sweep resumes each from its latest "
                     "checkpoint)\n")
        lines.append("| task | algorithm | fraction | seed | steps so far | success so far (%) |")
        lines.append("|---|---|---|---|---|---|")
        for r in unfinished:
            curve = ", ".join(f"{t // 1000}k: {100 * v:.0f}" for t, v in zip(r["timesteps"], r["success"]))
            lines.append(f"| {r['task']} | {display_name(r['algo'])} | {int(100 * r['fraction'])}% | {r['seed']} | "
                         f"{r['timesteps'][-1] if r['timesteps'] else 0} of {r['n_timesteps'] or '?'} | {curve} |")
    table = "\n".join(lines)
    (out / "table.md").write_text(table + "\n")

    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for algo, fraction in itertools.product(algos, fractions):
            runs = [r for r in rows if (r["algo"], r["task"], r["fraction"]) == (algo, task, fraction)]
            if not runs:
                continue
            curve = 100 * np.mean([r["success"] for r in runs], axis=0)
            ax.plot(runs[0]["timesteps"], curve, marker="o", linestyle="-" if fraction == 1.0 else "--",
                    label=f"{algo} {int(100 * fraction)}%")
        ax.set_title(task)
        ax.set_xlabel("gradient steps")
        ax.set_ylabel("success (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
    width = 0.8 / max(len(fractions), 1)
    for ax, task in zip(axes[0], tasks):
        for i, fraction in enumerate(fractions):
            means, sds = [], []
            for a in algos:
                vals = cell(a, task, fraction)[0] or [0.0]
                means.append(statistics.mean(vals))
                sds.append(statistics.stdev(vals) if len(vals) > 1 else 0.0)
            ax.bar(
                np.arange(len(algos)) + i * width, means, width, yerr=sds, capsize=3, label=f"{int(100 * fraction)}%"
            )
        ax.set_xticks(np.arange(len(algos)) + width * (len(fractions) - 1) / 2, [display_name(a) for a in algos])
        ax.set_ylabel("success (%)")
        ax.set_title(task)
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fractions.png", dpi=110)
    plt.close(fig)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="cpu", choices=list(CONFIGS))
    parser.add_argument("--algos", nargs="+", default=None)
    parser.add_argument("--tasks", nargs="+", default=None)
    parser.add_argument("--fractions", nargs="+", type=float, default=None)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("-n", "--n-timesteps", type=int, default=None, help="override the steps of every run")
    parser.add_argument("--workers", type=int, default=None,
                        help="runs in parallel on this machine (default: as many as the cores allow)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (and Ray CPUs) per run")
    parser.add_argument("--gpus-per-run", type=float, default=0, help="GPUs per run (0.5: two runs per GPU)")
    parser.add_argument("--device", default=None, choices=["auto", "cpu", "cuda"],
                        help="torch device (default: cuda with --gpus-per-run > 0, else cpu)")
    parser.add_argument("--address", default=None, help="Ray cluster to join (auto, HEAD:6379); default: this machine")
    parser.add_argument("--data-dir", default=str(pathlib.Path("~/.ogbench/data").expanduser()),
                        help="folder of OGBench .npz files for tasks without a built-in generator")
    parser.add_argument("--max-episodes", type=int, default=None,
                        help="the first N episodes as the 100%% dataset (a scarce-data regime; built-in datasets)")
    parser.add_argument("--out", default="benchmarks/out/compare")
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        from sb3_nfhiql.tune.sweep import sweep

        cfg = CONFIGS[args.config]
        steps = args.n_timesteps or cfg["n_timesteps"]
        gpus = args.gpus_per_run if args.gpus_per_run or args.device != "cuda" else 1  # Ray hides GPUs otherwise
        sweep(
            args.algos or cfg["algos"], args.tasks or cfg["tasks"], args.fractions or cfg["fractions"], args.seeds,
            preset=cfg["preset"], n_timesteps=steps,
            # Without a step count, each entry's own: train's default of a quarter of the run is 4 evaluations.
            eval_freq=max(steps // cfg["n_evals"], 1) if steps else None,
            eval_episodes=cfg["episodes_per_task"], address=args.address, cpus_per_run=args.threads,
            gpus_per_run=gpus, log_folder=str(out), data_dir=args.data_dir, dataset_episodes=args.max_episodes,
            device=args.device, num_cpus=args.workers * args.threads if args.workers else None,
        )
    print(report(out))


if __name__ == "__main__":
    sys.exit(main())
