"""Carry a sweep study between machines: its results folder in the repository holds what a fresh machine needs.

A study's run folders (checkpoints of ~18 MB per NF-HIQL run) stay out of git, so a study that spans several
machines keeps its finished runs in a committed folder instead: ``runs.jsonl`` (every finished run's whole curve,
which the sweep reads to skip it and the report reads to draw it), the report, and each run's
``evaluations.npz`` as ``evaluations/ALGO_fFRACTION_sSEED.npz``.

    python benchmarks/publish_study.py restore OUT/REGIME RESULTS/REGIME   # before the sweep
    python benchmarks/publish_study.py publish OUT/REGIME RESULTS/REGIME   # after the report

``restore`` merges the committed ``runs.jsonl`` into the working one (rows already there win), so a re-run skips
what another machine finished. ``publish`` copies the working ``runs.jsonl``, ``table.md``, ``curves.png`` and
``fractions.png`` and the evaluations of every run folder that has them (finished or not) into the results
folder; evaluations already published from another machine are kept.
"""
import argparse
import json
import pathlib
import shutil
import sys

from sb3_nfhiql.tune.sweep import read_runs

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # benchmarks/, for compare.py
from compare import evaluated_run_folders  # noqa: E402


def restore(out: pathlib.Path, results: pathlib.Path) -> None:
    working = read_runs(out)
    missing = [row for key, row in read_runs(results).items() if key not in working and row["status"] == "ok"]
    if missing:
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "runs.jsonl", "a") as f:
            f.writelines(json.dumps(row) + "\n" for row in missing)
    print(f"restore: {len(missing)} finished run(s) from {results} into {out / 'runs.jsonl'}")


def publish(out: pathlib.Path, results: pathlib.Path) -> None:
    (results / "evaluations").mkdir(parents=True, exist_ok=True)
    for name in ("runs.jsonl", "table.md", "curves.png", "fractions.png"):
        if (out / name).exists():
            shutil.copy2(out / name, results / name)
    copied = 0
    for run_dir, args, fraction in evaluated_run_folders(out):
        target = results / "evaluations" / f"{args['algo']}_f{fraction:g}_s{args['seed']}.npz"
        shutil.copy2(run_dir / "evaluations.npz", target)
        copied += 1
    print(f"publish: report and {copied} run(s)' evaluations from {out} into {results}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=["restore", "publish"])
    parser.add_argument("out", type=pathlib.Path, help="the sweep's folder of one regime")
    parser.add_argument("results", type=pathlib.Path, help="the committed folder of the same regime")
    args = parser.parse_args()
    if args.action == "publish" and not args.out.is_dir():
        sys.exit(f"publish_study.py: error: out: expected a sweep folder, found no folder at {args.out}")
    (restore if args.action == "restore" else publish)(args.out, args.results)
