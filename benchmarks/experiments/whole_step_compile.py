"""One compiled program for the whole update (losses, backward, clipping, Adam, target update) against the shipped
step (eager, or ``compile_losses``: only the losses' forward and backward compiled), turn by turn in one process.

    OMP_NUM_THREADS=1 python benchmarks/experiments/whole_step_compile.py \\
        --entry pointmaze-medium-navigate-v0@cpu --algos hiql nfhiql --rounds 5 --steps 20

The whole step is ``torch.compile`` of one function that samples nothing (the batch is drawn eagerly, as in a
shipped step) and runs the rest under compiled autograd, so that dynamo traces the backward and the optimizer
into the same graphs. Every configuration's figure is the median of its round medians, with the range beside it;
the limit is the step's matmul GFLOP over the same round's float32 GEMM rate (``benchmarks/step_limit.py``).
Float32, one thread. Time only on a quiet machine.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
from collections.abc import Callable
from typing import Any

import torch as th

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from sb3_nfhiql.common.nn.networks import polyak_update  # noqa: E402

from step_limit import build, gemm_gflops, median_ms, step_gflop  # noqa: E402


def whole_step(model: Any) -> Callable[[], Any]:
    """A step whose losses, backward, clipping, Adam and target update are one compiled program."""
    opt = model.policy.optimizer
    for group in opt.param_groups:  # inductor lowers the foreach Adam; the fused CPU kernel is an opaque call
        group["fused"], group["foreach"] = False, True
    pairs = [(list(o.parameters()), list(t.parameters())) for o, t in model.target_networks()]
    params = list(model.policy.parameters())

    def update(batch: Any) -> dict[str, th.Tensor]:
        loss, info = model.compute_losses(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if model.max_grad_norm is not None:
            th.nn.utils.clip_grad_norm_(params, model.max_grad_norm)
        opt.step()
        for online, target in pairs:
            polyak_update(online, target, model.tau)
        return info

    compiled = th.compile(update)

    def step() -> Any:
        with th._dynamo.config.patch(compiled_autograd=True):
            return compiled(model.sampler.sample(model.batch_size))

    return step


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--entry", default="pointmaze-medium-navigate-v0@cpu")
    parser.add_argument("--algos", nargs="+", default=["hiql", "nfhiql"])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    configs: dict[str, tuple[Callable[[], Any], float]] = {}
    for algo in args.algos:
        eager = build(algo, args.entry, "fp32", "off")
        gflop = step_gflop(eager)
        configs[f"{algo} eager"] = (eager.train_step, gflop)
        configs[f"{algo} compile_losses"] = (build(algo, args.entry, "fp32", "on").train_step, gflop)
        whole = whole_step(build(algo, args.entry, "fp32", "off"))
        for _ in range(3):  # compiles (forward, compiled backward, optimizer) before the clock starts
            whole()
        configs[f"{algo} whole step"] = (whole, gflop)
    for fn, _ in configs.values():
        for _ in range(5):
            fn()
    rows: dict[str, list[tuple[float, float]]] = {name: [] for name in configs}
    for r in range(args.rounds):
        rate = gemm_gflops(th.float32)
        for name, (fn, gflop) in configs.items():
            ms = median_ms(fn, args.steps)
            rows[name].append((ms, ms / (1000 * gflop / rate)))
        print(f"round {r + 1}/{args.rounds}: GEMM {rate:.0f} GFLOP/s", flush=True)
    print("| config | GFLOP/step | ms per step (range) | x limit (range) |\n|---|---|---|---|")
    for name, values in rows.items():
        ms, ratio = [v[0] for v in values], [v[1] for v in values]
        print(f"| {name} | {configs[name][1]:.2f} | {statistics.median(ms):.1f} ({min(ms):.1f}-{max(ms):.1f}) | "
              f"{statistics.median(ratio):.2f} ({min(ratio):.2f}-{max(ratio):.2f}) |")


if __name__ == "__main__":
    main()
