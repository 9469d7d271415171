"""Our PyTorch HIQL and NF-HIQL gradient step beside OGBench's own JAX HIQL update (their reference code,
``impls/agents/hiql.py``, imported from a checkout at run time), at OGBench's default sizes on this CPU, turn by turn:
antmaze-medium shapes (observation 29, action 8), batch 1024, (512, 512, 512) value and actor networks, rep_dim 10,
subgoal_steps 25 (OGBench's ``get_config()`` unchanged; ours are ``benchmarks/speed.py``'s ``SIZES["default"]``,
NF-HIQL's flows 4 couplings of (256, 256)).

    python -m venv /tmp/ogbench-venv && /tmp/ogbench-venv/bin/pip install jax jaxlib flax optax distrax ml_collections
    git clone https://github.com/seohongpark/ogbench /tmp/ogbench      # or only impls/ of a bare mirror:
    mkdir -p /tmp/ogbench && git --git-dir=MIRROR archive HEAD impls | tar -x -C /tmp/ogbench
    python benchmarks/ogbench_reference.py --ogbench /tmp/ogbench --venv /tmp/ogbench-venv
    python benchmarks/ogbench_reference.py --ogbench /tmp/ogbench --venv /tmp/ogbench-venv --threads 1 2 \\
        --rounds 7 --steps 20 --out benchmarks/out/ogbench_reference.json
    python benchmarks/ogbench_reference.py --ogbench /tmp/ogbench --venv /tmp/ogbench-venv --rounds 1 --steps 2 \\
        --threads 1 --precisions fp32          # smoke test (a minute or two: XLA compiles the update first)

The JAX side runs in its own venv (CPU jax from PyPI, no ogbench or mujoco package needed):
``benchmarks/ogbench_worker.py``, which imports only JAX, Flax and OGBench's ``impls/agents/hiql.py`` and
``impls/utils/``, never this package. One worker per thread count stays alive across rounds, so XLA compiles the
update once; this process talks to it over stdin/stdout lines.

What is timed, each call on its own and the median taken (ms per step):

* OGBench, ``update``: ``agent.update(batch)`` (jitted by OGBench) on a fixed batch already on the device, followed
  by ``jax.block_until_ready`` on the new agent and its info: the update alone.
* OGBench, ``sample + update``: ``HGCDataset.sample(1024)`` (their NumPy goal sampler, on random-walk episodes
  50 x 201 like ``speed.py``'s ``synthetic_dataset``) and then the update, as ``impls/main.py``'s loop does. Blocking
  on every step leaves out the overlap their loop gets from JAX's asynchronous dispatch (sampling the next batch
  while the update runs); at these sizes the update dominates.
* Ours, ``train_step``: ``model.train_step()``, one full update (goal sampling, the three losses, backward, Adam,
  target update), float32 matmuls at full precision (``matmul_precision="highest"``; JAX's CPU default is float32
  too), with ``precision="fp32"`` and, where the CPU has bfloat16 hardware, ``"bf16"`` (autocast).

Each round runs the JAX worker's ``--steps`` calls of both kinds, then each of our configurations' ``--steps``
steps (the order reversed on odd rounds, so a drift in load favours neither side). Reported per configuration:
the median over rounds of the per-round median ms, its range, and ours / JAX taken round by round (the same
minutes of the machine), median and range. "cores used" is CPU seconds / wall seconds over the timed calls.

Threads. Ours: ``torch.set_num_threads(n)``. XLA's CPU backend has no such call, and its threading is not torch's:
the worker pins itself to the first n CPUs of its affinity mask before importing JAX (``os.sched_setaffinity``;
XLA sizes its CPU thread pool from the mask, jax-ml/jax#1539), with ``XLA_FLAGS`` set to
``--xla_force_host_platform_device_count=1`` (one CPU device, XLA's default, stated so that no inherited flag
splits it) and, for n = 1, also ``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1``, the
recipe of jax-ml/jax#743 and #1539 (the last token is no XLA flag: jaxlib 0.10 accepts and ignores it).
``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and ``MKL_NUM_THREADS`` are n for NumPy in the worker; the shell's
own ``XLA_FLAGS`` and ``PYTHONPATH`` are not passed on. XLA still keeps runtime threads of its own (dispatch,
compilation) and runs pinned, while torch runs an OpenMP team of n threads unpinned; the cores-used column shows
what each side actually used. Absolute times drift on a shared machine: compare the ratios.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

from ogbench_worker import PREFIX, timed_round

WORKER = pathlib.Path(__file__).resolve().with_name("ogbench_worker.py")
VENV_PACKAGES = "jax jaxlib flax optax distrax ml_collections"
ALGOS = ("hiql", "nfhiql")
PRECISIONS = ("fp32", "bf16")
JAX_KINDS = {"update": "update_ms", "sample + update": "step_ms"}  # row label -> the worker's field


def resolve_impls(path: pathlib.Path) -> pathlib.Path | None:
    """OGBench's impls/ folder, given either the checkout's root or impls/ itself; None if neither."""
    for candidate in (path, path / "impls"):
        if (candidate / "agents" / "hiql.py").is_file():
            return candidate
    return None


def venv_python(venv: pathlib.Path) -> pathlib.Path:
    return venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def impls_error(path: pathlib.Path) -> str:
    found = "no such folder" if not path.exists() else "a folder without agents/hiql.py or impls/agents/hiql.py"
    if (path / "HEAD").is_file() and (path / "objects").is_dir():  # a bare git directory has no files to import
        return (f"--ogbench: expected an OGBench checkout or its impls/ folder, found a bare git directory at "
                f"{str(path)!r}; materialise impls/ with: mkdir -p /tmp/ogbench && git --git-dir={path} archive HEAD "
                "impls | tar -x -C /tmp/ogbench")
    return (f"--ogbench: expected an OGBench checkout or its impls/ folder (with agents/hiql.py), found {found} "
            f"at {str(path)!r}")


def venv_error(venv: pathlib.Path) -> str:
    return (f"--venv: expected a virtual environment with {venv_python(venv)}, found none; create it with: "
            f"python -m venv {venv} && {venv_python(venv).parent}/pip install {VENV_PACKAGES}")


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The docstring as written, and each option's default."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--ogbench", type=pathlib.Path, required=True, metavar="PATH",
                        help="an OGBench checkout (its root, holding impls/) or its impls/ folder")
    parser.add_argument("--venv", type=pathlib.Path, required=True, metavar="VENV",
                        help=f"a virtual environment holding {VENV_PACKAGES} (CPU jax from PyPI), for the JAX worker")
    parser.add_argument("--rounds", type=int, default=5, metavar="R", help="rounds, each side's steps in every round")
    parser.add_argument("--steps", type=int, default=20, metavar="N", help="timed steps per configuration per round")
    parser.add_argument("--warmup", type=int, default=3, metavar="K",
                        help="untimed steps of each configuration before the first round (after XLA's compilation)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1], metavar="T",
                        help="thread counts, each measured separately (at most the CPUs this process may use)")
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS, help="our algorithms")
    parser.add_argument("--precisions", nargs="+", default=list(PRECISIONS), choices=PRECISIONS,
                        help="our training precisions (bf16 is skipped, with a note, on a CPU without bfloat16)")
    parser.add_argument("--out", metavar="FILE.json", help="also write the rows, per-round figures and setup as JSON")
    return parser


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The arguments, checked before any work: one-line errors naming the flag."""
    parser = build_parser()
    args = parser.parse_args(argv)
    impls = resolve_impls(args.ogbench)
    if impls is None:
        parser.error(impls_error(args.ogbench))
    if not venv_python(args.venv).is_file():
        parser.error(venv_error(args.venv))
    for flag in ("rounds", "steps"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag}: expected a positive count, found {getattr(args, flag)}")
    if args.warmup < 0:
        parser.error(f"--warmup: expected a count >= 0, found {args.warmup}")
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    bad = [t for t in args.threads if not 1 <= t <= cpus]
    if bad:
        parser.error(f"--threads: expected counts from 1 to {cpus} (the CPUs this process may use), found {bad}")
    args.impls = impls
    return args


def worker_env(threads: int) -> dict[str, str]:
    """The worker's environment: XLA and NumPy held to ``threads`` (the module docstring says how, and how far)."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "PYTHONPATH")}
    flags = ["--xla_force_host_platform_device_count=1"]
    if threads == 1:
        flags += ["--xla_cpu_multi_thread_eigen=false", "intra_op_parallelism_threads=1"]
    env.update(XLA_FLAGS=" ".join(flags), JAX_PLATFORMS="cpu", OMP_NUM_THREADS=str(threads),
               OPENBLAS_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    return env


class WorkerProcess:
    """A worker script in the venv's Python: requests on stdin, one ``PREFIX``-tagged JSON line per reply."""

    def __init__(self, command: list[str], threads: int) -> None:
        self.stderr = tempfile.TemporaryFile(mode="w+")  # a file, not a pipe: a full pipe would stall the worker
        self.proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.stderr,
                                     text=True, env=worker_env(threads))
        self.ready = self.receive("ready")

    def receive(self, event: str) -> dict[str, Any]:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if not line.startswith(PREFIX):
                continue
            message = json.loads(line[len(PREFIX):])
            if message.get("event") == "error":
                hint = ""
                if str(message.get("message")).startswith("ModuleNotFoundError"):
                    hint = f" (install the worker's packages: {self.proc.args[0]} -m pip install {VENV_PACKAGES})"
                raise RuntimeError(f"the JAX worker failed: {message.get('message')}{hint}\n{self.stderr_tail()}")
            if message.get("event") == event:
                return message
        raise RuntimeError(f"the JAX worker exited (status {self.proc.wait()}) before {event!r}:\n{self.stderr_tail()}")

    def stderr_tail(self, chars: int = 3000) -> str:
        self.stderr.seek(0)
        return self.stderr.read()[-chars:]

    def request(self, line: str, event: str) -> dict[str, Any]:
        """Send one line, return the reply ``event``."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.receive(event)

    def close(self) -> None:
        try:
            if self.proc.poll() is None and self.proc.stdin is not None:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.close()
            self.proc.wait(timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()


class Worker(WorkerProcess):
    """benchmarks/ogbench_worker.py: timed rounds of OGBench's HIQL update."""

    def __init__(self, python: pathlib.Path, impls: pathlib.Path, threads: int, steps: int, warmup: int) -> None:
        super().__init__([str(python), str(WORKER), "--impls", str(impls), "--threads", str(threads), "--steps",
                          str(steps), "--warmup", str(warmup)], threads)

    def round(self) -> dict[str, Any]:
        return self.request("round", "round")


def build_ours(algo: str, precision: str) -> Any:
    """One of our models at speed.py's default size, as its ``build_model`` makes it, with ``precision``."""
    from sb3_nfhiql.algos import get_algo

    from speed import SIZES, policy_kwargs, synthetic_dataset

    size = SIZES["default"]
    model = get_algo(algo)(
        dataset=synthetic_dataset(size["obs_dim"], size["act_dim"]), batch_size=size["batch_size"],
        policy_kwargs=policy_kwargs(algo, size), matmul_precision="highest", precision=precision, device="cpu", seed=0,
    )
    model.policy.set_training_mode(True)
    return model


def our_models(algos: list[str], precisions: list[str]) -> tuple[dict[tuple[str, str], Any], list[str]]:
    """The models to time, and a note for each precision this CPU cannot run."""
    import torch as th

    from sb3_nfhiql.common.nn.precision import bf16_unsupported

    notes = []
    if "bf16" in precisions and (reason := bf16_unsupported(th.device("cpu"))) is not None:
        notes.append(f"bf16 skipped: {reason}")
        precisions = [p for p in precisions if p != "bf16"]
    return {(a, p): build_ours(a, p) for a in algos for p in precisions}, notes


def check_sizes(config: dict[str, Any]) -> list[str]:
    """Where the checkout's HIQL defaults differ from the sizes ours are built at (the comparison assumes equal)."""
    from speed import SIZES

    size = SIZES["default"]
    expected = {"batch_size": size["batch_size"], "value_hidden_dims": list(size["hidden"]),
                "actor_hidden_dims": list(size["hidden"])}
    return [f"OGBench's {k} is {config.get(k)}, ours {v}" for k, v in expected.items() if config.get(k) != v]


def spread(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def measure(
    args: argparse.Namespace, threads: int, models: dict[tuple[str, str], Any]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Every configuration at one thread count, ``args.rounds`` rounds turn by turn: rows and the worker's setup."""
    import torch as th

    th.set_num_threads(threads)
    with Worker(venv_python(args.venv), args.impls, threads, args.steps, args.warmup) as worker:
        setup = dict(worker.ready, size_mismatches=check_sizes(worker.ready["config"]))
        for note in setup["size_mismatches"]:
            print(f"warning: {note}", flush=True)
        for model in models.values():
            for _ in range(args.warmup):
                model.train_step()
        jax_rounds: dict[str, list[float]] = {k: [] for k in JAX_KINDS}
        jax_cores: dict[str, list[float]] = {k: [] for k in JAX_KINDS}
        ours: dict[tuple[str, str], list[tuple[float, float]]] = {k: [] for k in models}

        def jax_side() -> None:
            result = worker.round()
            for kind, field in JAX_KINDS.items():
                jax_rounds[kind].append(statistics.median(result[field]))
                jax_cores[kind].append(result[field.replace("_ms", "_cores")])

        def our_side(key: tuple[str, str]) -> Callable[[], None]:
            def run() -> None:
                ms, cores = timed_round(models[key].train_step, args.steps)
                ours[key].append((statistics.median(ms), cores))
            return run

        for r in range(args.rounds):
            sides = [jax_side] + [our_side(k) for k in models]
            for side in sides[::-1] if r % 2 else sides:
                side()
            print(f"threads {threads}, round {r + 1}/{args.rounds}: " + ", ".join(
                [f"JAX {k} {v[-1]:.1f} ms" for k, v in jax_rounds.items()]
                + [f"{a} {p} {v[-1][0]:.1f} ms" for (a, p), v in ours.items()]), flush=True)
    return rows(args, threads, jax_rounds, jax_cores, ours), setup


def rows(
    args: argparse.Namespace, threads: int, jax_rounds: dict[str, list[float]], jax_cores: dict[str, list[float]],
    ours: dict[tuple[str, str], list[tuple[float, float]]],
) -> list[dict[str, Any]]:
    common = dict(threads=threads, rounds=args.rounds, steps=args.steps)
    out = [dict(side="ogbench-jax", algo="hiql", precision="fp32", timed=kind, round_ms=values,
                ms=spread(values), cores=statistics.median(jax_cores[kind]), **common)
           for kind, values in jax_rounds.items()]
    for (algo, precision), per_round in ours.items():
        ms = [m for m, _ in per_round]
        row = dict(side="ours-torch", algo=algo, precision=precision, timed="train_step", round_ms=ms, ms=spread(ms),
                   cores=statistics.median([c for _, c in per_round]), **common)
        for kind, jax_ms in jax_rounds.items():  # ratios within a round: the same minutes of the machine
            row[f"ratio_to_jax_{kind.replace(' + ', '_')}"] = spread([o / j for o, j in zip(ms, jax_ms)])
        out.append(row)
    return out


def fmt(s: dict[str, float], digits: int) -> str:
    return f"{s['median']:.{digits}f} ({s['min']:.{digits}f}-{s['max']:.{digits}f})"


def table(all_rows: list[dict[str, Any]]) -> list[list[str]]:
    lines = []
    for r in all_rows:
        side = f"OGBench JAX, {r['timed']}" if r["side"] == "ogbench-jax" else "ours PyTorch, train_step"
        ratios = [fmt(r[k], 2) if k in r else "-" for k in ("ratio_to_jax_update", "ratio_to_jax_sample_update")]
        cells = [side, r["algo"], r["precision"], str(r["threads"]), fmt(r["ms"], 1), f"{r['cores']:.2f}"]
        lines.append(cells + ratios)
    return lines


def file_sha256(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    from speed import print_table, write_json

    models, notes = our_models(args.algos, args.precisions)
    for note in notes:
        print(note, flush=True)
    all_rows, setups = [], {}
    t = time.perf_counter()
    for threads in args.threads:
        try:
            threads_rows, setups[threads] = measure(args, threads, models)
        except RuntimeError as exc:
            sys.exit(f"ogbench_reference: {exc}")
        all_rows += threads_rows
    print()
    print_table(["side", "algo", "precision", "threads", "ms/step: median of round medians (min-max)", "cores used",
                 "ours / JAX update (min-max)", "ours / JAX sample + update (min-max)"], table(all_rows))
    if args.out:
        write_json(args.out, all_rows, impls=str(args.impls), hiql_py_sha256=file_sha256(args.impls / "agents/hiql.py"),
                   worker_setup=setups, notes=notes, wall_s=time.perf_counter() - t)


if __name__ == "__main__":
    main()
