"""Score trained models on pointmaze-medium episodes no choice was made on, one JSON row per model appended to
a jsonl; a model already there (same seed, run folder and zip) is skipped, so a re-run finishes what is missing.

    python benchmarks/heldout.py ROWS.jsonl MODEL.zip [MODEL.zip ...] [--seed S] [--env-seed 1000] [--episodes 20]
    python benchmarks/heldout.py ROWS.jsonl --finished RUNS_FOLDER     # every RUN/model_final.zip in it
    python benchmarks/heldout.py ROWS.jsonl MODEL.zip --weights trained  # a model with ema_decay: its last weights

Task k's episodes come from env seed ``--env-seed + 1000 k`` (as ``enjoy --seed`` evaluates), 20 per task,
deterministic actions; 1000 is the held-out seed, 5000 the selection seed of the studies that choose between
models. The algorithm is read from each zip's manifest. A row holds the run folder's name, the zip's name, the
algorithm, the training seed (``--seed``, or the ``_sS`` of the run's name), the steps, the success overall and per
task and the seconds it took; next to a ``model_final.zip``, what ``budget.json`` or ``run.json`` says (the
budget, the steps reached, the GEMM rate) is copied into its row. ``--weights trained`` scores the trained weights
of a model that acts with averaged ones (``ema_decay``); the row's ``weights`` says which acted.
"""

import argparse
import json
import pathlib
import re
import time

import torch as th

from sb3_nfhiql.algos import algo_name_of_zip, load_model
from sb3_nfhiql.evaluation import evaluate_goal_reaching

ENV = "pointmaze-medium-navigate-v0"


def score(path: pathlib.Path, env_seed: int, episodes: int, weights: str = "acting") -> dict:
    """One model's row: algorithm, weights, steps, success overall and per task, seconds."""
    algo = algo_name_of_zip(path)
    if algo is None:
        raise SystemExit(f"heldout.py: error: {path}: expected a model zip with a manifest, found none")
    model = load_model(algo, path, device="cpu")
    if weights == "trained":
        model.averaged_policy = None  # the trained weights act
    acted = "averaged" if getattr(model, "averaged_policy", None) is not None else "trained"
    start = time.perf_counter()
    result = evaluate_goal_reaching(model, ENV, episodes_per_task=episodes, n_envs=10, seed=env_seed)
    return {"algo": algo, "weights": acted, "steps": int(model.num_timesteps), "env_seed": env_seed,
            "overall": float(result.overall_success), "per_task": [float(x) for x in result.task_success_rates],
            "seconds": time.perf_counter() - start}


def run_metadata(path: pathlib.Path) -> dict:
    """What the run's ``budget.json`` / ``run.json`` says, for its final model only."""
    if path.name != "model_final.zip":
        return {}
    meta = next((path.parent / n for n in ("budget.json", "run.json") if (path.parent / n).exists()), None)
    return json.loads(meta.read_text()) if meta else {}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rows", type=pathlib.Path)
    parser.add_argument("models", type=pathlib.Path, nargs="*")
    parser.add_argument("--finished", type=pathlib.Path, help="score every RUN/model_final.zip of this folder")
    parser.add_argument("--seed", type=int, help="the training seed (default: the _sS of the run folder's name)")
    parser.add_argument("--env-seed", type=int, default=1000)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--weights", choices=["acting", "trained"], default="acting",
                        help="the weights that act: the model's own (default), or its trained ones")
    args = parser.parse_args()
    models = list(args.models) + (sorted(args.finished.glob("*/model_final.zip")) if args.finished else [])
    rows = [json.loads(line) for line in args.rows.read_text().splitlines()] if args.rows.exists() else []
    done = {(r.get("seed"), r.get("run"), r.get("model"), r.get("env_seed"), r.get("asked", "acting")) for r in rows}
    th.set_num_threads(1)
    for path in models:
        found = re.search(r"_s(\d+)", path.parent.name)
        seed = args.seed if args.seed is not None else (int(found.group(1)) if found else None)
        if seed is None:
            raise SystemExit(f"heldout.py: error: --seed: expected a seed for {path} (its folder has no _sS)")
        if (seed, path.parent.name, path.name, args.env_seed, args.weights) in done:
            continue
        row = {"run": path.parent.name, "model": path.name, "seed": seed, **run_metadata(path),
               **score(path, args.env_seed, args.episodes, args.weights), "asked": args.weights}
        with args.rows.open("a") as f:
            f.write(json.dumps(row) + "\n")
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
