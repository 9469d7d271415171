"""Speed of the policy heads: training step (log_prob + backward + Adam) and single-sample latency.

    python benchmarks/flows_speed.py [--threads 1] [--quick] [--out benchmarks/out/flows_speed.json]

Prints a markdown table and writes json. Times are medians over ``--iters`` timed iterations per head (after
``--warmup`` untimed ones), spread round-robin over ``--rounds`` rounds so that load from other processes on a
shared machine hits every head alike.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
from sb3_nfhiql.common.nn.flows import ConditionalRealNVP
from sb3_nfhiql.common.nn.heads import ConditionalHead, DiagGaussianHead


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def timed(fn: Callable[[], object], n: int) -> list[float]:
    times = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def prepare(name: str, head: ConditionalHead, args: argparse.Namespace) -> dict:
    """The timed closures of one head: a training step at ``--batch`` and batch-1 ``deterministic()``."""
    torch.manual_seed(0)
    x = torch.randn(args.batch, head.dim).clamp(-1, 1)
    context = torch.randn(args.batch, head.context_dim)
    optimizer = torch.optim.Adam(head.parameters(), lr=3e-4)

    def step() -> None:
        head.train()
        loss = -head.log_prob(x, context).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def act(strategy: str) -> Callable[[], object]:
        def run() -> None:
            head.eval()
            with torch.no_grad():
                head.deterministic(context[:1], strategy)

        return run

    return {
        "name": name,
        "head": head,
        "fns": {"step": step, "latency_zero": act("zero"), "latency_best_of_n": act("best_of_n")},
        "times": {"step": [], "latency_zero": [], "latency_best_of_n": []},
    }


def run_interleaved(benches: list[dict], args: argparse.Namespace) -> None:
    """Round-robin over the heads, a few iterations each per round: load from other processes on a shared
    machine then hits every head alike instead of whichever ran during a busy minute."""
    for b in benches:
        for fn in b["fns"].values():
            timed(fn, args.warmup)
    for r in range(args.rounds):
        for b in benches:
            b["times"]["step"] += timed(b["fns"]["step"], math.ceil(args.iters / args.rounds))
            for key in ("latency_zero", "latency_best_of_n"):
                b["times"][key] += timed(b["fns"][key], math.ceil(args.latency_iters / args.rounds))
        print(f"  round {r + 1}/{args.rounds}", flush=True)


def configs(args: argparse.Namespace) -> list[tuple[str, Callable[[int], ConditionalHead]]]:
    c = args.context_dim
    out: list[tuple[str, Callable[[int], ConditionalHead]]] = [
        ("Gaussian 3x512", lambda d: DiagGaussianHead(d, c, hidden=(512, 512, 512))),
    ]
    ks, hiddens = ((4,), ((256, 256),)) if args.quick else ((4, 6, 8), ((256, 256), (512, 512)))
    for k in ks:
        for hidden in hiddens:
            label = f"RealNVP K={k} {len(hidden)}x{hidden[0]}"
            out.append((label, lambda d, k=k, h=hidden: ConditionalRealNVP(d, c, n_couplings=k, hidden=h)))
    if not args.quick:
        # the paper authors' design: LU mixing, 320-256 nets with LayerNorm, 4x512 -> 64 context encoder
        out.append((
            "authors K=6 LU 320-256 LN enc 4x512->64",
            lambda d: ConditionalRealNVP(
                d, c, n_couplings=6, hidden=(320, 256), permutation="lu", layer_norm=True,
                context_encoder=(512,) * 4, context_features=64,
            ),
        ))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="one flow config, one dim, few iterations")
    parser.add_argument("--out", default="benchmarks/out/flows_speed.json")
    parser.add_argument("--iters", type=int, default=30)
    parser.add_argument("--latency-iters", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=6, help="interleaved rounds the iterations are spread over")
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--context-dim", type=int, default=58)
    args = parser.parse_args()
    if args.quick:
        args.iters, args.latency_iters = min(args.iters, 10), min(args.latency_iters, 50)
        args.warmup, args.rounds = 2, 2
    torch.set_num_threads(args.threads)

    dims = (8,) if args.quick else (8, 29)
    benches = []
    for dim in dims:
        for name, make in configs(args):
            torch.manual_seed(0)
            benches.append(prepare(name, make(dim), args))
    run_interleaved(benches, args)
    rows, baseline = [], {}
    for b in benches:
        head = b["head"]
        row = {"head": b["name"], "dim": head.dim, "params_k": sum(p.numel() for p in head.parameters()) / 1000.0}
        for key, times in b["times"].items():
            row[f"{key}_ms"] = 1000.0 * statistics.median(times)
            row[f"{key}_n"] = len(times)
        row["step_min_ms"] = 1000.0 * min(b["times"]["step"])  # least disturbed by other processes
        row["step_iqr_ms"] = 1000.0 * float(np.subtract(*np.percentile(b["times"]["step"], [75, 25])))
        baseline.setdefault(head.dim, row["step_ms"])  # the Gaussian comes first for each dim
        row["step_vs_gaussian"] = row["step_ms"] / baseline[head.dim]
        rows.append(row)

    header = (
        "| head | dim | params (k) | train step median (ms) | IQR (ms) | min (ms) | median vs Gaussian "
        "| latency zero (ms) | latency best-of-16 (ms) |"
    )
    print("\n" + header + "\n|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['head']} | {r['dim']} | {r['params_k']:.0f} | {r['step_ms']:.1f} | {r['step_iqr_ms']:.1f} "
            f"| {r['step_min_ms']:.1f} "
            f"| {r['step_vs_gaussian']:.2f}x "
            f"| {r['latency_zero_ms']:.2f} | {r['latency_best_of_n_ms']:.2f} |"
        )
    meta = {
        "torch": torch.__version__,
        "threads": args.threads,
        "nproc": os.cpu_count(),
        "cpu": cpu_model(),
        "batch": args.batch,
        "context_dim": args.context_dim,
        "iters": args.iters,
        "latency_iters": args.latency_iters,
        "warmup": args.warmup,
        "rounds": args.rounds,
        "quick": args.quick,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    print(f"\nwrote {out} ({meta['cpu']}, nproc {meta['nproc']}, threads {args.threads}, torch {meta['torch']})")


if __name__ == "__main__":
    main()
