"""How far one gradient step of a zoo entry is from its own arithmetic: GFLOP per step, the GEMM rate, the limit
(FLOPs / GEMM rate), ms per step and the ratio, per thread count and precision, measured turn by turn in one
process.

    python benchmarks/step_limit.py --entry pointmaze-medium-navigate-v0@cpu
    python benchmarks/step_limit.py --entry pointmaze-medium-navigate-v0@cpu --algos nfhiql hiql \\
        --threads 1 2 --precisions fp32 bf16 --rounds 5 --steps 20 --out benchmarks/out/step_limit.json
    python benchmarks/step_limit.py --entry cube-single-play-v0 --algos nfhiql --compile off   # reference sizes
    python benchmarks/step_limit.py --entry scene-play-v0@tuned -conf benchmarks/studies/manipulation/tuned \
        --algos hiql nfhiql --threads 1 --precisions fp32   # a study's tuned entries

- GFLOP per step: ``torch.utils.flop_counter.FlopCounterMode`` around one eager float32 step (matmuls only;
  elementwise work is not counted, so the limit is a floor).
- The GEMM rate: a float32 (and bfloat16) 256x256 @ 256x256 product at the configuration's thread count, timed
  right before each round's steps; the limit is GFLOP / the float32 rate, and "x limit" the median over rounds of
  each round's ms / its own limit. A bf16 row's ratio is to the same float32 limit, so that it reads as a speed-up
  against the float32 floor.
- ms per step: ``model.train_step()`` (sampling, losses, backward, Adam, target update) on synthetic data of the
  env's widths with the entry's batch, networks and ``compile_losses`` (``--compile on|off`` overrides it). Every
  configuration runs ``--steps`` steps per round, configurations in turn, ``--rounds`` rounds; the figure is the
  median of the round medians, with the range of the round medians beside it. Time only on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import statistics
import sys
import warnings
from collections.abc import Callable
from typing import Any

import torch as th
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from sb3_nfhiql.algos import get_algo  # noqa: E402
from sb3_nfhiql.common.nn.precision import PRECISIONS, bf16_unsupported  # noqa: E402
from sb3_nfhiql.hyperparams import config_path, read_hyperparams  # noqa: E402

from speed import print_table, synthetic_dataset, timed  # noqa: E402

CPU = th.device("cpu")

# Observation and action widths of the envs the zoo files name (OGBench's), so that no env is built. The synthetic
# data's goals are its observations, as in OGBench's goal-conditioned agents.
WIDTHS = {"pointmaze": (2, 2), "antmaze": (29, 8), "antsoccer": (42, 8), "cube-single": (28, 5), "scene": (40, 5)}


def env_widths(env_id: str) -> tuple[int, int]:
    """``(observation, action)`` widths of ``env_id``, by its family."""
    for family, widths in WIDTHS.items():
        if env_id.startswith(family):
            return widths
    raise ValueError(f"--entry: expected an env id of {sorted(WIDTHS)}, found {env_id!r}")


def gemm_gflops(dtype: th.dtype, n: int = 256, iters: int = 200) -> float:
    """GFLOP/s of an ``n x n @ n x n`` product at the current thread count (median of ``iters`` calls)."""
    a, b = th.randn(n, n, dtype=dtype), th.randn(n, n, dtype=dtype)
    return 2 * n**3 / statistics.median(timed(lambda: a @ b, iters, 10, CPU)) / 1e9


def build(algo: str, entry: str, precision: str, compile_losses: str, conf: str | None = None) -> Any:
    """The entry's model on synthetic data of its env's widths, warmed up (compiled where the entry compiles)."""
    env_id, _, preset = entry.partition("@")
    cls = get_algo(algo)
    path = config_path(algo, conf)
    if not path.is_file():
        raise SystemExit(f"step_limit.py: error: -conf: expected a folder holding {algo}.yml, found no {path}")
    hp = read_hyperparams(path, env_id, cls, preset or None)
    kwargs = dict(hp.algo_kwargs)
    kwargs.pop("dataset_kwargs", None)
    if compile_losses != "entry":
        kwargs["compile_losses"] = compile_losses == "on"
    obs_dim, act_dim = env_widths(env_id)
    model = cls(hp.policy, dataset=synthetic_dataset(obs_dim, act_dim), seed=0, device="cpu", precision=precision,
                **kwargs)
    model.learn(2)  # sets up the loss function (compiled where the entry says so) and the allocator
    model.policy.set_training_mode(True)
    return model


def step_gflop(model: Any) -> float:
    """Matmul GFLOP of one eager float32 step (the model's own settings restored afterwards)."""
    loss_fn, precision = model._loss_fn, model.precision
    model._loss_fn, model.precision = None, "fp32"
    try:
        with FlopCounterMode(display=False) as counter:
            model.train_step()
    finally:
        model._loss_fn, model.precision = loss_fn, precision
    return counter.get_total_flops() / 1e9


def median_ms(fn: Callable[[], Any], steps: int) -> float:
    return 1000 * statistics.median(timed(fn, steps, 0, CPU))


def measure(
    entry: str, algos: list[str], threads: list[int], precisions: list[str], rounds: int, steps: int,
    compile_losses: str, warmup: int = 10, conf: str | None = None,
) -> tuple[list[dict[str, Any]], dict[tuple[str, str], Any]]:
    """One row per (algo, threads, precision), see the module docstring; and the models, by (algo, precision)."""
    configs = [(a, t, p) for a in algos for t in threads for p in precisions]
    models: dict[tuple[str, str], Any] = {}
    gflop: dict[str, float] = {}
    for algo in algos:
        for precision in precisions:
            th.set_num_threads(threads[0])
            models[(algo, precision)] = build(algo, entry, precision, compile_losses, conf)
        gflop[algo] = step_gflop(models[(algo, precisions[0])])
    for t in threads:
        th.set_num_threads(t)
        for model in models.values():
            for _ in range(warmup):  # compiles, if it recompiles for this thread count, and warms the caches
                model.train_step()
    # Each configuration's steps right after their own GEMM calibration: this VM's speed drifts within seconds, and
    # only a ratio taken in the same seconds holds.
    ms: dict[tuple[str, int, str], list[float]] = {c: [] for c in configs}
    rates: dict[tuple[str, int, str], list[tuple[float, float]]] = {c: [] for c in configs}
    for _ in range(rounds):
        for algo, t, precision in configs:
            th.set_num_threads(t)
            rates[(algo, t, precision)].append((gemm_gflops(th.float32, iters=50), gemm_gflops(th.bfloat16, iters=50)))
            ms[(algo, t, precision)].append(median_ms(models[(algo, precision)].train_step, steps))
    rows = []
    for algo, t, precision in configs:
        key = (algo, t, precision)
        model = models[(algo, precision)]
        ratios = [step / (1000 * gflop[algo] / fp32) for step, (fp32, _) in zip(ms[key], rates[key])]
        fp32_rate = statistics.median(r[0] for r in rates[key])
        rows.append({
            "entry": entry, "algo": algo, "threads": t, "precision": precision,
            "compiled": model._loss_fn is not None, "batch_size": model.batch_size,
            "params": sum(p.numel() for p in model.policy.parameters() if p.requires_grad),
            "gflop_per_step": gflop[algo], "gemm_gflops_fp32": fp32_rate,
            "gemm_gflops_bf16": statistics.median(r[1] for r in rates[key]),
            "limit_ms": 1000 * gflop[algo] / fp32_rate, "ms_per_step": statistics.median(ms[key]),
            "ms_min": min(ms[key]), "ms_max": max(ms[key]), "x_limit": statistics.median(ratios),
            "x_limit_min": min(ratios), "x_limit_max": max(ratios), "rounds": rounds, "steps": steps,
        })
    for row in rows:
        base = [r for r in rows if (r["algo"], r["threads"], r["precision"]) == (row["algo"], row["threads"], "fp32")]
        if row["precision"] != "fp32" and base:
            row["speedup_vs_fp32"] = base[0]["ms_per_step"] / row["ms_per_step"]
    return rows, models


# torch.profiler's operator names -> what a step's time is spent on (self time; the rest is "other").
CATEGORIES = {
    "matmuls": ("aten::addmm", "aten::mm", "aten::bmm", "aten::baddbmm"),
    "GELU (fwd + bwd)": ("aten::gelu", "aten::gelu_backward"),
    "LayerNorm (fwd + bwd)": ("aten::native_layer_norm", "aten::native_layer_norm_backward"),
    "casts and copies": ("aten::copy_", "aten::_to_copy", "aten::clone", "aten::empty_strided"),
    "Adam and target update": ("aten::_fused_adam_", "Optimizer.step#Adam.step", "Optimizer.zero_grad#Adam.zero_grad",
                               "aten::lerp_", "aten::_foreach_lerp_"),
}


def profile_breakdown(model: Any, steps: int) -> dict[str, float]:
    """ms per step by :data:`CATEGORIES` (operators' self time under ``torch.profiler``, which adds its own
    overhead per operator), plus ``"other"`` and the operator count, of eager steps (a compiled step's fused
    kernels have no operator names to sort by)."""
    from torch.profiler import ProfilerActivity, profile

    loss_fn, model._loss_fn = model._loss_fn, None
    try:
        for _ in range(3):
            model.train_step()
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(steps):
                model.train_step()
    finally:
        model._loss_fn = loss_fn
    out = dict.fromkeys([*CATEGORIES, "other"], 0.0)
    calls = 0
    for event in prof.key_averages():
        if event.key.startswith("aten::"):
            calls += event.count
        name = next((c for c, ops in CATEGORIES.items() if event.key in ops), "other")
        out[name] += event.self_cpu_time_total / 1000 / steps
    out["aten calls"] = calls / steps
    return out


def table(rows: list[dict[str, Any]]) -> None:
    print_table(
        ["algo", "threads", "precision", "compiled", "GFLOP/step", "GEMM GFLOP/s (fp32 / bf16)", "limit (ms)",
         "ms/step (range)", "x limit (range)", "x fp32"],
        [[r["algo"], r["threads"], r["precision"], "yes" if r["compiled"] else "no", f"{r['gflop_per_step']:.2f}",
          f"{r['gemm_gflops_fp32']:.0f} / {r['gemm_gflops_bf16']:.0f}", f"{r['limit_ms']:.1f}",
          f"{r['ms_per_step']:.1f} ({r['ms_min']:.1f}-{r['ms_max']:.1f})",
          f"{r['x_limit']:.2f} ({r['x_limit_min']:.2f}-{r['x_limit_max']:.2f})",
          f"{r['speedup_vs_fp32']:.2f}" if "speedup_vs_fp32" in r else ""] for r in rows],
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--entry", default="pointmaze-medium-navigate-v0@cpu", help="ENV or ENV@PRESET of the zoo files"
    )
    parser.add_argument("--algos", nargs="+", default=["nfhiql"], help="registry names (each reads its zoo file)")
    parser.add_argument("-conf", "--conf", default=None, metavar="FOLDER",
                        help="read each algo's entry from FOLDER/ALGO.yml instead of the package's zoo files")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--precisions", nargs="+", default=list(PRECISIONS), choices=PRECISIONS)
    parser.add_argument("--rounds", type=int, default=5, help="rounds of every configuration in turn")
    parser.add_argument("--steps", type=int, default=20, help="timed steps per configuration and round")
    parser.add_argument("--compile", default="entry", choices=["entry", "on", "off"],
                        help="compile_losses: the entry's, or forced on / off")
    parser.add_argument("--out", default=None, help="write the rows as JSON here")
    parser.add_argument("--profile", type=int, default=0, metavar="N",
                        help="then profile N eager steps of each algo x precision at the first thread count: ms per "
                        "step by kind of operator (matmuls, GELU, LayerNorm, casts, Adam, other)")
    args = parser.parse_args(argv)
    if "bf16" in args.precisions and bf16_unsupported(th.device("cpu")):
        parser.error(f"--precisions bf16: {bf16_unsupported(th.device('cpu'))}")
    warnings.filterwarnings("ignore", category=UserWarning)  # the synthetic dataset's degenerate-data warnings
    rows, models = measure(args.entry, args.algos, args.threads, args.precisions, args.rounds, args.steps,
                           args.compile, conf=args.conf)
    print(f"{args.entry}, torch {th.__version__}, {platform.processor() or platform.machine()}")
    table(rows)
    if args.profile:
        th.set_num_threads(args.threads[0])
        breakdown = {f"{a} {p}": profile_breakdown(m, args.profile) for (a, p), m in models.items()}
        for row in rows:
            first = row["threads"] == args.threads[0]
            row["profile"] = breakdown[f"{row['algo']} {row['precision']}"] if first else None
        kinds = [*CATEGORIES, "other"]
        print(f"\nWhere an eager step goes ({args.threads[0]} thread(s), torch.profiler self time, ms per step):")
        print_table(["config", *kinds, "total", "aten calls"],
                    [[k, *(f"{b[c]:.1f}" for c in kinds), f"{sum(b[c] for c in kinds):.1f}", f"{b['aten calls']:.0f}"]
                     for k, b in breakdown.items()])
    if args.out:
        out = pathlib.Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"torch": th.__version__, "machine": platform.processor() or platform.machine(),
                                   "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
