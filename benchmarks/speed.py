"""Speed of every algorithm: ms per gradient step (bare update and through ``learn``), the same in calibration
matmuls timed beside each step, GFLOP/s, ``predict`` latency and sampler cost. ``predict`` is the public
call (deterministic, so on the CPU the NumPy pass on the live weights); "torch pass" is the same call with
``policy.numpy_predict = False``; "exported" is :class:`sb3_nfhiql.deploy.NumpyPolicy` loaded from a file.

    python benchmarks/speed.py                       # default sizes (antmaze shapes, batch 1024, 512x3) and cpu config
    python benchmarks/speed.py --algos nfhiql hiql --threads 1 2 --steps 50
    python benchmarks/speed.py --device cuda
    python benchmarks/speed.py --matmul-precision medium   # bfloat16 matmuls inside (AMX CPUs, CUDA)
    python benchmarks/speed.py --algos hiql nfhiql --sizes default --interleave 5 --steps 20 --compile   # A/B, turn by turn
    python benchmarks/speed.py --algos nfhiql hiql --sizes default --predict-rounds 15   # predict latency only

Absolute times drift on a shared machine: the ratio to the calibration matmul (1024x512 @ 512x512, float32),
timed right before each step (``paired``), is the figure to compare. The calibration always runs at full float32 precision,
whatever ``--matmul-precision`` the models train at.
"""  # noqa: E501 - the --help text (RawDescriptionHelpFormatter), printed as written

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from torch.utils.flop_counter import FlopCounterMode

from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.utils import MATMUL_PRECISIONS, float32_matmul_precision
from sb3_nfhiql.deploy import NumpyPolicy, export_numpy

SIZES = {
    # OGBench's defaults at antmaze-medium shapes.
    "default": dict(
        obs_dim=29, act_dim=8, batch_size=1024, hidden=(512, 512, 512), flow=dict(n_couplings=4, hidden=(256, 256))
    ),
    # zoo_configs' CPU entries at pointmaze shapes.
    "cpu": dict(
        obs_dim=2, act_dim=2, batch_size=256, hidden=(256, 256, 256), flow=dict(n_couplings=4, hidden=(128, 128))
    ),
}


def synthetic_dataset(obs_dim: int, act_dim: int, episodes: int = 50, length: int = 201, seed: int = 0) -> GoalDataset:
    rng = np.random.default_rng(seed)
    obs = np.cumsum(rng.standard_normal((episodes * length, obs_dim)).astype(np.float32) * 0.1, axis=0)
    actions = rng.uniform(-1, 1, (episodes * length, act_dim)).astype(np.float32)
    terminals = np.zeros(episodes * length, bool)
    terminals[length - 1 :: length] = True
    return GoalDataset(obs, actions, obs, terminals, name="synthetic")


def policy_kwargs(algo: str, size: dict[str, Any]) -> dict[str, Any]:
    hidden, flow = size["hidden"], size["flow"]
    gaussian = dict(hidden=hidden)
    if algo in ("nfhiql",):
        return dict(value_hidden=hidden, high_actor_kwargs=flow, low_actor_kwargs=flow)
    if algo == "hiql":
        return dict(value_hidden=hidden, high_actor_kwargs=gaussian, low_actor_kwargs=gaussian)
    if algo in ("gciql", "nfgciql"):
        return dict(value_hidden=hidden, actor_kwargs=flow if algo == "nfgciql" else gaussian)
    return dict(actor_kwargs=flow if algo == "gcbc-flow" else gaussian)


def timed(fn: Callable[[], Any], iters: int, warmup: int, device: th.device) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(iters):
        if device.type == "cuda":
            th.cuda.synchronize()
        t = time.perf_counter()
        fn()
        if device.type == "cuda":
            th.cuda.synchronize()
        times.append(time.perf_counter() - t)
    return times


def paired(fn: Callable[[], Any], iters: int, device: th.device, calib_iters: int = 10) -> tuple[float, float]:
    """Median ms of ``fn`` and of the calibration matmul, each call of ``fn`` right after ``calib_iters``
    calibration matmuls. The machine's speed drifts within seconds (this CPU's matmul slows by up to a third
    under sustained load), so a ratio holds only when both sides see the same seconds."""
    a = th.randn(1024, 512, device=device)
    b = th.randn(512, 512, device=device)
    steps, calibs = [], []
    fn()
    for _ in range(iters):
        with float32_matmul_precision("highest"):
            calibs.append(statistics.median(timed(lambda: a @ b, calib_iters, 1, device)))
        steps.append(timed(fn, 1, 0, device)[0])
    return 1000 * statistics.median(steps), 1000 * statistics.median(calibs)


def build_model(algo: str, size_name: str, device: th.device, precision: str = "highest") -> Any:
    size = SIZES[size_name]
    ds = synthetic_dataset(size["obs_dim"], size["act_dim"])
    model = get_algo(algo)(
        dataset=ds, batch_size=size["batch_size"], policy_kwargs=policy_kwargs(algo, size), matmul_precision=precision,
        device=device, seed=0,
    )
    model.policy.set_training_mode(True)
    return model


def interleaved(
    algos: list[str], size_name: str, precisions: list[str], compiled: list[bool], repeats: int, steps: int,
    device: th.device,
) -> list[dict[str, Any]]:
    """Step cost of several configurations measured turn by turn, ``repeats`` rounds, each step next to its own
    calibration (:func:`paired`): on a shared machine the load drifts over minutes, and only ratios taken side by
    side hold."""
    models = {}
    for algo in algos:
        for precision in precisions:
            for compile_losses in compiled:
                model = build_model(algo, size_name, device, precision)
                if compile_losses:
                    model._maybe_compile(10**9)
                for _ in range(5):  # warm-up (and compilation)
                    model.train_step()
                models[(algo, precision, compile_losses)] = model
    ratios: dict[tuple[str, str, bool], list[float]] = {k: [] for k in models}
    times: dict[tuple[str, str, bool], list[float]] = {k: [] for k in models}
    calibs = []
    for _ in range(repeats):
        for key, model in models.items():
            step_ms, calib_ms = paired(model.train_step, steps, device)
            times[key].append(step_ms)
            calibs.append(calib_ms)
            ratios[key].append(step_ms / calib_ms)
    return [
        {"algo": a, "size": size_name, "matmul_precision": p, "compiled": c, "repeats": repeats, "steps": steps,
         "ms_per_step": statistics.median(times[(a, p, c)]),
         "calib_matmuls_per_step": statistics.median(ratios[(a, p, c)]),
         "calib_matmuls_min": min(ratios[(a, p, c)]), "calib_matmuls_max": max(ratios[(a, p, c)]),
         "calib_ms": statistics.median(calibs)}
        for (a, p, c) in models
    ]


def measure(
    algo: str, size_name: str, steps: int, device: th.device, compile_losses: bool, precision: str = "highest"
) -> dict[str, Any]:
    size = SIZES[size_name]
    model = build_model(algo, size_name, device, precision)
    ds = model.dataset
    with FlopCounterMode(display=False) as counter:
        model.train_step()
    gflop = counter.get_total_flops() / 1e9
    compile_s = 0.0
    if compile_losses:
        model._maybe_compile(10**9)
        t = time.perf_counter()
        model.train_step()
        compile_s = time.perf_counter() - t
    timed(model.train_step, 0, 10, device)  # warm-up
    step, calib = paired(model.train_step, steps, device)
    # The public path: learn() with its callbacks and logging, per step.
    model.compile_losses = compile_losses
    model.learn(10, log_interval=10_000)
    t = time.perf_counter()
    model.learn(steps, log_interval=10_000, reset_num_timesteps=False)
    if device.type == "cuda":
        th.cuda.synchronize()
    learn = 1000 * (time.perf_counter() - t) / steps
    sampler = 1000 * statistics.median(timed(lambda: model.sampler.sample(size["batch_size"]), 200, 20, device))
    one = {"observation": ds.observations[0], "desired_goal": ds.observations[100]}
    batch = {"observation": ds.observations[:64], "desired_goal": ds.observations[100:164]}
    predict_1 = 1000 * statistics.median(timed(lambda: model.predict(one, deterministic=True), 300, 30, device))
    predict_64 = 1000 * statistics.median(timed(lambda: model.predict(batch, deterministic=True), 100, 10, device))
    model.policy.numpy_predict = False  # PyTorch's own forward pass, for comparison
    torch_1 = 1000 * statistics.median(timed(lambda: model.predict(one, deterministic=True), 300, 30, device))
    torch_64 = 1000 * statistics.median(timed(lambda: model.predict(batch, deterministic=True), 100, 10, device))
    model.policy.numpy_predict = True
    with tempfile.TemporaryDirectory() as tmp:
        exported = NumpyPolicy(export_numpy(model, pathlib.Path(tmp) / "policy.npz"))
    numpy_1 = 1000 * statistics.median(timed(lambda: exported.predict(one), 300, 30, th.device("cpu")))
    return {
        "algo": algo, "size": size_name, "compiled": compile_losses, "compile_seconds": compile_s,
        "matmul_precision": precision,
        "batch_size": size["batch_size"], "ms_per_step": step, "ms_per_step_learn": learn,
        "calib_ms": calib, "calib_matmuls_per_step": step / calib, "gflop_per_step": gflop,
        "gflops": gflop / (step / 1000),
        "sampler_ms": sampler, "predict_1_ms": predict_1, "predict_64_ms": predict_64, "numpy_predict_1_ms": numpy_1,
        "torch_predict_1_ms": torch_1, "torch_predict_64_ms": torch_64,
    }


def predict_rounds(
    algos: list[str], size_name: str, rounds: int, calls: int = 200, subgoal_update_interval: int = 1
) -> list[dict[str, Any]]:
    """``model.predict`` on one observation (the NumPy pass, PyTorch's pass, the exported file), turn by turn:
    ``rounds`` rounds of ``calls`` calls each; the median of the round medians and their range. Each path carries
    its recurrent state from call to call, so with ``subgoal_update_interval`` k > 1 a hierarchical policy
    re-plans once every k calls, as in an episode."""
    cpu = th.device("cpu")
    rows = []
    for algo in algos:
        model = build_model(algo, size_name, cpu)
        if hasattr(model.policy, "subgoal_update_interval"):
            model.policy.subgoal_update_interval = subgoal_update_interval
        ds = model.dataset
        one = {"observation": ds.observations[0], "desired_goal": ds.observations[100]}
        with tempfile.TemporaryDirectory() as tmp:
            exported = NumpyPolicy(export_numpy(model, pathlib.Path(tmp) / "policy.npz"))
        policy = model.policy
        states: dict[str, Any] = {}

        def stepper(name: str, predict: Callable[..., Any], numpy_pass: bool = True) -> Callable[[], None]:
            def step() -> None:
                policy.numpy_predict = numpy_pass
                try:
                    states[name] = predict(one, states.get(name))[1]
                finally:
                    policy.numpy_predict = True
            return step

        paths = {
            "predict": stepper("predict", lambda o, s: model.predict(o, s, deterministic=True)),
            "torch pass": stepper("torch pass", lambda o, s: model.predict(o, s, deterministic=True), numpy_pass=False),
            "exported": stepper("exported", lambda o, s: exported.predict(o, s)),
        }
        medians: dict[str, list[float]] = {k: [] for k in paths}
        for _ in range(rounds):
            for name, fn in paths.items():
                medians[name].append(1000 * statistics.median(timed(fn, calls, 20, cpu)))
        for name, values in medians.items():
            rows.append({"algo": algo, "size": size_name, "path": name, "rounds": rounds, "calls": calls,
                         "subgoal_update_interval": subgoal_update_interval,
                         "ms": statistics.median(values), "ms_min": min(values), "ms_max": max(values)})
    return rows


def print_table(header: list[str], lines: list[list[Any]]) -> None:
    """A Markdown table, as the speed study quotes it."""
    for cells in [header, ["---"] * len(header), *lines]:
        print("| " + " | ".join(str(c) for c in cells) + " |")


def write_json(path: str, rows: list[dict[str, Any]], **extra: Any) -> None:
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.processor() or platform.machine(), "torch": th.__version__, **extra}
    out.write_text(json.dumps({**meta, "rows": rows}, indent=2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["nfhiql", "hiql", "gciql", "nfgciql", "gcbc"])
    parser.add_argument("--sizes", nargs="+", default=["default", "cpu"], choices=list(SIZES))
    parser.add_argument("--threads", type=int, nargs="+", default=[th.get_num_threads()])
    parser.add_argument("--steps", type=int, default=50, help="timed gradient steps (median)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--compile", action="store_true", help="torch.compile the losses (compile time reported)")
    parser.add_argument(
        "--matmul-precision", default="highest", choices=MATMUL_PRECISIONS,
        help="the models' matmul_precision while training",
    )
    parser.add_argument("--out", default="benchmarks/out/speed.json")
    parser.add_argument("--interleave", type=int, default=0, metavar="R",
                        help="only ms per step, every --algos x --precisions x (eager, compiled) configuration "
                        "measured turn by turn in R rounds (the figure to compare on a shared machine)")
    parser.add_argument("--precisions", nargs="+", default=["highest", "medium"], choices=MATMUL_PRECISIONS,
                        help="with --interleave")
    parser.add_argument("--predict-rounds", type=int, default=0, metavar="R",
                        help="only predict on one observation (CPU), every path turn by turn in R rounds")
    parser.add_argument("--subgoal-update-interval", type=int, default=1, metavar="K",
                        help="with --predict-rounds: hierarchical policies re-plan every K calls")
    args = parser.parse_args()
    device = th.device(args.device)
    if args.predict_rounds:
        th.set_num_threads(args.threads[0])
        rows = predict_rounds(args.algos, args.sizes[0], args.predict_rounds,
                              subgoal_update_interval=args.subgoal_update_interval)
        print_table([
            "algo", "size", "subgoal update interval", "path", "ms per call (median of round medians, min-max)"
        ], [
            [r["algo"], r["size"], r["subgoal_update_interval"], r["path"],
             f"{r['ms']:.3f} ({r['ms_min']:.3f}-{r['ms_max']:.3f})"]
            for r in rows
        ])
        write_json(args.out, rows, threads=args.threads[0])
        return
    if args.interleave:
        th.set_num_threads(args.threads[0])
        compiled = [False, True] if args.compile else [False]
        rows = interleaved(args.algos, args.sizes[0], args.precisions, compiled, args.interleave, args.steps, device)
        print_table([
            "algo", "size", "matmul precision", "compiled", "ms/step", "calib matmuls (median, min-max over rounds)"
        ], [
            [r["algo"], r["size"], r["matmul_precision"], "yes" if r["compiled"] else "no", f"{r['ms_per_step']:.1f}",
             f"{r['calib_matmuls_per_step']:.1f} ({r['calib_matmuls_min']:.1f}-{r['calib_matmuls_max']:.1f})"]
            for r in rows
        ])
        write_json(args.out, rows, threads=args.threads[0])
        return
    rows = []
    for threads in args.threads:
        th.set_num_threads(threads)
        for size in args.sizes:
            for algo in args.algos:
                row = measure(algo, size, args.steps, device, args.compile, args.matmul_precision)
                row.update(threads=threads, device=str(device))
                rows.append(row)
                print(
                    f"{algo:8s} {size:7s} {args.matmul_precision} thr={threads} step {row['ms_per_step']:7.1f} ms"
                    f" (learn {row['ms_per_step_learn']:7.1f})"
                    f" = {row['calib_matmuls_per_step']:6.1f} calib ({row['calib_ms']:.2f} ms),"
                    f" {row['gflops']:5.1f} GFLOP/s,"
                    f" predict 1/64: {row['predict_1_ms']:.2f}/{row['predict_64_ms']:.2f} ms (torch pass"
                    f" {row['torch_predict_1_ms']:.2f}/{row['torch_predict_64_ms']:.2f},"
                    f" exported 1: {row['numpy_predict_1_ms']:.2f}),"
                    f" sampler {row['sampler_ms']:.3f} ms",
                    flush=True,
                )
    print()
    print_table(
        ["algo", "size", "compiled", "matmul precision", "threads", "ms/step", "ms/step (learn)", "calib matmuls",
         "GFLOP/step", "GFLOP/s", "predict 1 (ms)", "predict 64 (ms)", "torch pass 1 / 64 (ms)", "exported 1 (ms)",
         "sampler (ms)"],
        [[r["algo"], r["size"], "yes" if r["compiled"] else "no", r["matmul_precision"], r["threads"],
          f"{r['ms_per_step']:.1f}", f"{r['ms_per_step_learn']:.1f}", f"{r['calib_matmuls_per_step']:.1f}",
          f"{r['gflop_per_step']:.1f}", f"{r['gflops']:.0f}", f"{r['predict_1_ms']:.2f}", f"{r['predict_64_ms']:.2f}",
          f"{r['torch_predict_1_ms']:.2f} / {r['torch_predict_64_ms']:.2f}", f"{r['numpy_predict_1_ms']:.2f}",
          f"{r['sampler_ms']:.3f}"] for r in rows],
    )
    write_json(args.out, rows)


if __name__ == "__main__":
    main()
