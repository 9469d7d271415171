"""Write the best trial of each tuning study (``tune.sh``) into one zoo file per algorithm, as ``ENV@tuned`` with
the steps, evaluation frequency and evaluation episodes of the ``ENV@cpu`` entry it was tuned from (a trial is
shorter than a comparison run), so that ``run.sh`` with ``CONF=FOLDER PRESET=tuned`` trains the tuned entries.

    python benchmarks/studies/manipulation/assemble.py TUNING_OUT CONF_FOLDER [--envs ENV ...] [--trials N]

A study with fewer than N finished trials (its trials.csv; default 1) is left out, with a line that says so: a
tuned entry written from a study that is still running would look final.
"""

import argparse
import csv
import pathlib
import sys

import yaml

from sb3_nfhiql.algos import ALGO_PATHS
from sb3_nfhiql.hyperparams import default_config_path

KEPT_FROM_CPU = ("n_timesteps", "eval_freq", "eval_episodes")
REPO = pathlib.Path(__file__).resolve().parents[3]

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("tuning", type=pathlib.Path, help="tune.sh's OUT (holds optuna/ALGO-ENV/best.yml)")
parser.add_argument("conf", type=pathlib.Path, help="the folder of ALGO.yml files to write")
parser.add_argument("--envs", nargs="+", default=["cube-single-play-v0", "scene-play-v0"])
parser.add_argument("--trials", type=int, default=1, help="finished trials a study needs to be assembled")
args = parser.parse_args()


def finished_trials(study: pathlib.Path) -> int:
    table = study / "trials.csv"
    if not table.exists():
        return 0
    with table.open(newline="") as f:
        return sum(row["state"] == "COMPLETE" for row in csv.DictReader(f))


def shown(path: pathlib.Path) -> pathlib.Path:
    """``path`` from the repository's root when it is inside it: the header does not change with the checkout."""
    try:
        return path.resolve().relative_to(REPO)
    except ValueError:
        return path


args.conf.mkdir(parents=True, exist_ok=True)
for algo in ALGO_PATHS:
    entries = {}
    for env in args.envs:
        study = args.tuning / "optuna" / f"{algo}-{env}"
        done = finished_trials(study)
        if done < args.trials:
            if study.exists():
                print(f"{algo} on {env}: {done} of {args.trials} trials finished, left out", file=sys.stderr)
            continue
        best = study / "best.yml"
        (entry,) = yaml.safe_load(best.read_text()).values()
        shipped = yaml.safe_load(default_config_path(algo).read_text())[f"{env}@cpu"]
        for key in KEPT_FROM_CPU:
            if key in shipped:
                entry[key] = shipped[key]
            else:
                entry.pop(key, None)
        entries[f"{env}@tuned"] = entry
    if entries:
        header = (f"# {algo}: each env's best tuning trial ({shown(args.tuning)}), with the steps and evaluations"
                  " of ENV@cpu.\n")
        (args.conf / f"{algo}.yml").write_text(header + yaml.safe_dump(entries, sort_keys=True, width=10**6))
        print(f"{args.conf / f'{algo}.yml'}: {', '.join(entries)}")
