"""Operator-level timings behind the 0.3.0 speed decisions (benchmarks/studies/speed/history.md), on this CPU.

Each experiment prints median ms (or us) of a few variants, timed in the same process:

    python benchmarks/ops.py                            # every experiment, with keep_freed_memory applied
    python benchmarks/ops.py --only faults --no-keep-freed-memory   # glibc's defaults, for the page-fault A/B

- ``layer_norm``: ``F.layer_norm`` without and with affine, and the per-member affine afterwards;
- ``faults``: minor page faults and time of a step-like pattern (four 12 MiB temporaries alive, then freed);
- ``ensemble``: the value ensemble as 0.3.0 runs it against 0.2.0's ``baddbmm`` form;
- ``chunks``: ``goal_rep``-sized no-gradient pass in one go against chunks of rows;
- ``fused``: oneDNN's fused linear + bias + GELU (a private operator, where it exists) against eager;
- ``inductor``: GELU then affine LayerNorm, eager against one ``torch.compile`` kernel (compiles for ~10 s);
- ``numpy``: the NumPy calls of one action at one row;
- ``actors``: HIQL's NumPy action at OGBench's sizes, each level alone (weights in L2) and both in turn.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from torch.nn import functional as F

from sb3_nfhiql.common.algorithm import allocator
from sb3_nfhiql.common.nn.networks import EnsembleMLP, mlp


def median_ms(fn: Callable[[], Any], iters: int = 20, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def show(name: str, results: dict[str, float], unit: str = "ms") -> None:
    print(f"{name}: " + ", ".join(f"{k} {v:.2f} {unit}" for k, v in results.items()), flush=True)


def layer_norm() -> None:
    x = th.randn(2, 4096, 512)
    ones, w, b = th.ones(512), th.randn(2, 1, 512), th.randn(2, 1, 512)
    show("layer_norm 2x4096x512", {
        "no affine": median_ms(lambda: F.layer_norm(x, (512,))),
        "affine (ones)": median_ms(lambda: F.layer_norm(x, (512,), ones)),
        "no affine + broadcast addcmul": median_ms(lambda: th.addcmul(b, F.layer_norm(x, (512,)), w)),
    })


def faults() -> None:
    size = 3 * 1024 * 1024

    def step() -> None:
        temporaries = [th.empty(size).fill_(1.0) for _ in range(4)]
        del temporaries

    for _ in range(3):
        step()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    ms = median_ms(step, iters=10, warmup=0)
    per_round = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10
    print(
        f"faults: four 12 MiB temporaries per round: {per_round:.0f} minor faults and {ms:.2f} ms per round", flush=True
    )


def _ensemble_baddbmm(ens: EnsembleMLP, x: th.Tensor) -> th.Tensor:
    """0.2.0's forward: one wide first matmul, then baddbmm, LayerNorm without affine and a broadcast addcmul."""
    last = len(ens.weights) - 1
    for i, (w, b) in enumerate(zip(ens.weights, ens.biases)):
        if x.dim() == 2:
            fan_in, fan_out = w.shape[1], w.shape[2]
            x = (x @ w.permute(1, 0, 2).reshape(fan_in, ens.n * fan_out)).view(-1, ens.n, fan_out).transpose(0, 1) + b
        else:
            x = th.baddbmm(b, x, w)
        if i < last:
            x = th.addcmul(ens.ln_biases[i], F.layer_norm(F.gelu(x), x.shape[-1:]), ens.ln_weights[i])
    return x


def ensemble() -> None:
    ens = EnsembleMLP(2, 39, (512, 512, 512), 1, layer_norm=True)
    x, x_grad = th.randn(4096, 39), th.randn(1024, 39)

    def backward(forward: Callable[[th.Tensor], th.Tensor]) -> Callable[[], None]:
        def run() -> None:
            ens.zero_grad()
            forward(x_grad).sum().backward()
        return run

    with th.no_grad():
        show("value ensemble, 4096 rows, no gradient", {
            "0.3.0": median_ms(lambda: ens(x)), "0.2.0 baddbmm": median_ms(lambda: _ensemble_baddbmm(ens, x)),
        })
    show("value ensemble, 1024 rows, forward + backward", {
        "0.3.0": median_ms(backward(ens)), "0.2.0 baddbmm": median_ms(backward(lambda z: _ensemble_baddbmm(ens, z))),
    })


def chunks() -> None:
    net = mlp(58, (512, 512, 512), 10, layer_norm=True)
    x = th.randn(6144, 58)
    with th.no_grad():
        results = {"one pass": median_ms(lambda: net(x), iters=15)}
        for rows in (2048, 1024, 512, 256):
            results[f"chunks of {rows}"] = median_ms(lambda: th.cat([net(c) for c in x.split(rows)]), iters=15)
    show("goal_rep-sized MLP on 6144 rows, no gradient", results)


def fused() -> None:
    x, w, b = th.randn(6144, 512), th.randn(512, 512) * 0.04, th.randn(512)
    with th.no_grad():
        results = {
            "eager linear + gelu": median_ms(lambda: F.gelu(F.linear(x, w, b))),
            "matmul alone": median_ms(lambda: x @ w.T),
        }
        try:
            op = th.ops.mkldnn._linear_pointwise
            op(x, w, b, "gelu", [None], "none")
            results["oneDNN fused"] = median_ms(lambda: op(x, w, b, "gelu", [None], "none"))
        except (AttributeError, RuntimeError) as e:
            print(f"fused: oneDNN's fused operator is not available here ({type(e).__name__})")
    show("linear + bias + GELU, 6144x512x512", results)


def inductor() -> None:
    def gelu_layer_norm(x: th.Tensor, w: th.Tensor, b: th.Tensor) -> th.Tensor:
        return F.layer_norm(F.gelu(x), x.shape[-1:], w, b)

    compiled = th.compile(gelu_layer_norm, dynamic=False)
    x, w, b = th.randn(4096, 512), th.randn(512), th.randn(512)
    with th.no_grad():
        compiled(x, w, b)
        show("GELU + LayerNorm, 4096x512", {
            "eager": median_ms(lambda: gelu_layer_norm(x, w, b), 30),
            "torch.compile": median_ms(lambda: compiled(x, w, b), 30),
        })


def numpy_calls() -> None:
    from sb3_nfhiql.deploy import _normal_cdf

    rng = np.random.default_rng(0)
    h, w, b = (rng.standard_normal(s).astype(np.float32) for s in ((1, 256), (256, 256), (256,)))
    x63, w63 = rng.standard_normal((1, 63)).astype(np.float32), rng.standard_normal((63, 256)).astype(np.float32)
    order = np.arange(10)[::-1].copy()
    z = rng.standard_normal((1, 10)).astype(np.float32)
    show("NumPy at one row", {
        "x @ W (256x256)": 1000 * median_ms(lambda: h @ w, 3000, 100),
        "x @ W (63x256)": 1000 * median_ms(lambda: x63 @ w63, 3000, 100),
        "+= b": 1000 * median_ms(lambda: np.add(h, b, out=h), 3000, 100),
        "exact GELU x * Phi(x)": 1000 * median_ms(lambda: h * _normal_cdf(h), 3000, 100),
        "concatenate": 1000 * median_ms(lambda: np.concatenate([z[:, :5], x63], axis=-1), 3000, 100),
        "gather x[:, order]": 1000 * median_ms(lambda: z[:, order], 3000, 100),
        "view x[:, ::-1]": 1000 * median_ms(lambda: z[:, ::-1], 3000, 100),
    }, unit="us")


def actors() -> None:
    from sb3_nfhiql.deploy import NumpyPolicy

    from speed import build_model

    policy = NumpyPolicy.from_policy(build_model("hiql", "default", th.device("cpu")))
    rng = np.random.default_rng(0)
    obs, goal = (rng.standard_normal((1, 29)).astype(np.float32) for _ in range(2))
    subgoal = policy._propose(obs, goal)
    one = {"observation": obs[0], "desired_goal": goal[0]}
    show("HIQL NumPy action, default sizes", {
        "high level alone": 1000 * median_ms(lambda: policy._propose(obs, goal), 1000, 100),
        "low level alone": 1000 * median_ms(lambda: policy._act(obs, subgoal), 1000, 100),
        "both (predict)": 1000 * median_ms(lambda: policy.predict(one), 1000, 100),
    }, unit="us")


EXPERIMENTS = {"layer_norm": layer_norm, "faults": faults, "ensemble": ensemble, "chunks": chunks, "fused": fused,
               "inductor": inductor, "numpy": numpy_calls, "actors": actors}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", choices=list(EXPERIMENTS), default=list(EXPERIMENTS))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-keep-freed-memory", action="store_true", help="leave glibc's malloc at its defaults")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    if not args.no_keep_freed_memory:
        print(f"keep_freed_memory: {allocator.keep_freed_memory()}")
    for name in args.only:
        EXPERIMENTS[name]()


if __name__ == "__main__":
    main()
