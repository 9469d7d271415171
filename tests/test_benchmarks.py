"""The comparison runner's report: the paper's table (mean +- std over seeds) and the 100% -> 50% drop."""

from __future__ import annotations

import json
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))

from compare import bootstrap_interval, report, report_rows, unfinished_runs  # noqa: E402


def test_report_table_and_plots(tmp_path) -> None:
    rows = []
    for algo, finals in {
        "nfhiql": {1.0: [0.5, 0.7], 0.5: [0.4, 0.6]}, "hiql": {1.0: [0.6, 0.6], 0.5: [0.1, 0.3]}
    }.items():
        for fraction, values in finals.items():
            for seed, final in enumerate(values):
                rows.append(dict(algo=algo, task="pointmaze-medium-navigate-v0", fraction=fraction, seed=seed,
                                 timesteps=[1, 2, 3], success=[0.0, final, final], final=final))
    (tmp_path / "runs.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    table = report(tmp_path)
    assert "| pointmaze-medium-navigate-v0 | 60.0 ± 14.1 (n=2: 50, 70) | 60.0 ± 0.0 (n=2: 60, 60) |" in table
    assert "| pointmaze-medium-navigate-v0 | 50.0 ± 14.1 (n=2: 40, 60) | 20.0 ± 14.1 (n=2: 10, 30) |" in table
    # Drops with their intervals: resampling 2 seeds of each group gives every mean between the extremes.
    assert "| pointmaze-medium-navigate-v0 | +10.0 [-10.0, +30.0] | +40.0 [+30.0, +50.0] |" in table
    assert "**HIQL's drop minus NF-HIQL's**" in table
    assert "| pointmaze-medium-navigate-v0 | +30.0 [" in table
    assert (tmp_path / "curves.png").stat().st_size > 1000 and (tmp_path / "fractions.png").stat().st_size > 1000


def test_bootstrap_interval() -> None:
    import numpy as np

    def mean_diff(a, b):
        return a.mean(axis=-1) - b.mean(axis=-1)

    assert bootstrap_interval([[60.0] * 3, [40.0] * 3], mean_diff) == (20.0, 20.0)  # no spread, no width
    lo, hi = bootstrap_interval([[60, 70, 80], [40, 40, 40]], mean_diff)
    assert 20 <= lo < 30 < hi <= 40  # around the observed 30, within what resampling can reach
    assert bootstrap_interval([[60, 70, 80], [40, 40, 40]], mean_diff) == (lo, hi)  # seeded
    wide = bootstrap_interval([[60, 70, 80], [40, 40, 40]], mean_diff, level=0.99)
    assert wide[0] <= lo and wide[1] >= hi and np.isfinite(wide).all()


def test_report_reads_the_sweep_rows(tmp_path) -> None:
    """compare.py runs on sb3_nfhiql.tune.sweep: its rows (env, status, the curve) make the same table, from the
    latest row of each run, failed ones left out; the figure is the mean of the last three evaluations."""
    def row(algo, seed, curve, status="ok"):
        return dict(algo=algo, env="pointmaze-medium-navigate-v0", fraction=1.0, seed=seed, status=status,
                    timesteps=[1, 2, 3, 4], success=curve, final_success=curve[-1] if curve else None)

    rows = [row("nfhiql", 0, [], "failed"), row("nfhiql", 0, [0.0, 0.3, 0.6, 0.9]), row("nfhiql", 1, [0.9] * 4),
            row("hiql", 0, [0.0, 0.2, 0.2, 0.2]), row("hiql", 1, [], "failed")]
    (tmp_path / "runs.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    table = report(tmp_path)
    assert "| pointmaze-medium-navigate-v0 | 75.0 ± 21.2 (n=2: 60, 90) | 20.0 (n=1) |" in table


def test_report_gives_no_interval_from_one_seed(tmp_path) -> None:
    """A drop from one seed per fraction has no bootstrap interval (resampling one value gives it back): the table
    says so instead of printing a zero-width interval; two seeds on each side get one again."""
    rows = [dict(algo=algo, task="pointmaze-medium-navigate-v0", fraction=fraction, seed=seed, timesteps=[1],
                 success=[final], final=final)
            for algo, fraction, seed, final in (("nfhiql", 1.0, 0, 0.62), ("nfhiql", 0.5, 0, 0.57),
                                                ("hiql", 1.0, 0, 0.57), ("hiql", 1.0, 1, 0.6),
                                                ("hiql", 0.5, 0, 0.67), ("hiql", 0.5, 1, 0.6))]
    (tmp_path / "runs.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    table = report(tmp_path)
    assert "| pointmaze-medium-navigate-v0 | +5.0 [no interval: 1 seed] | -5.0 [" in table
    assert "| pointmaze-medium-navigate-v0 | -10.0 [no interval: 1 seed] |" in table  # HIQL's drop minus NF-HIQL's


def test_report_per_task_and_unfinished_runs(tmp_path) -> None:
    """The per-task table (the far tasks are the question), and a stopped study's runs listed with their progress."""
    import numpy as np
    import yaml

    curve = [[1.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.5, 0.0, 0.2, 0.0], [1.0, 1.0, 0.3, 0.4, 0.0], [1.0, 1.0, 0.6, 0.0, 0.0]]
    row = dict(algo="hiql", env="pointmaze-medium-navigate-v0", fraction=1.0, seed=0, status="ok",
               timesteps=[1, 2, 3, 4], success=[float(np.mean(c)) for c in curve], task_success_curve=curve,
               run_dir=str(tmp_path / "hiql" / "ENV_1"), threads=2, seconds=61.2)
    (tmp_path / "runs.jsonl").write_text(json.dumps(row))
    for run, seed, fraction in (("ENV_1", 0, None), ("ENV_2", 1, 0.5)):  # ENV_1 finished, ENV_2 stopped at step 2
        (tmp_path / "hiql" / run / "ENV").mkdir(parents=True)
        (tmp_path / "hiql" / run / "ENV" / "args.yml").write_text(yaml.safe_dump(dict(
            algo="hiql", env="pointmaze-medium-navigate-v0", seed=seed, dataset_fraction=fraction, n_timesteps=4)))
        np.savez(tmp_path / "hiql" / run / "evaluations.npz", timesteps=[2000, 4000][:1 + (run == "ENV_1")],
                 task_successes=[[1.0, 0.2, 0.0, 0.0, 0.0], [1, 1, 1, 1, 1]][:1 + (run == "ENV_1")])
    table = report(tmp_path)
    # Last three evaluations per task: task 3 (0 + 0.3 + 0.6) / 3, task 4 (0.2 + 0.4 + 0) / 3.
    assert "| pointmaze-medium-navigate-v0 | HIQL | 100% | 1 | 100/83/30/20/0 |" in table
    assert "| pointmaze-medium-navigate-v0 | HIQL | 50% | 1 | 2000 of 4 | 2k: 24 |" in table
    # The finished run once in the per-run table, with its threads and seconds; the stopped one only below it.
    assert table.count("| HIQL | 50% |") == 1 and "| HIQL | 100% | 0 | 1: 20, 2: 34, 3: 54, 4: 52 | 46.7 | " \
        "100/83/30/20/0 | 2 | 61 |" in table
    assert "| HIQL | 100% | 0 |" not in table.split("**Not finished**")[1]


def test_unfinished_run_in_a_folder_a_restored_row_names(tmp_path) -> None:
    """A row finished on another machine names its folder there; here that folder holds another, unfinished run,
    which the report must still list (and the finished run must not be listed as unfinished)."""
    import numpy as np
    import yaml

    env = "pointmaze-medium-navigate-v0"
    row = dict(algo="hiql", env=env, fraction=1.0, seed=0, status="ok", timesteps=[2000], success=[0.5],
               run_dir=str(tmp_path / "hiql" / "ENV_1"))
    (tmp_path / "runs.jsonl").write_text(json.dumps(row))
    (tmp_path / "hiql" / "ENV_1" / "ENV").mkdir(parents=True)
    (tmp_path / "hiql" / "ENV_1" / "ENV" / "args.yml").write_text(yaml.safe_dump(dict(
        algo="hiql", env=env, seed=1, dataset_fraction=None, n_timesteps=4000)))
    np.savez(tmp_path / "hiql" / "ENV_1" / "evaluations.npz", timesteps=[2000], task_successes=[[1, 1, 0, 0, 0]])
    (unfinished,) = unfinished_runs(tmp_path, report_rows(tmp_path))
    assert (unfinished["seed"], unfinished["success"]) == (1, [0.4])


def test_unfinished_run_started_without_steps_reads_its_entry(tmp_path) -> None:
    """A run started without ``-n`` has ``n_timesteps: null`` in args.yml; its planned steps are its entry's, from
    the resolved config.yml beside it (the report printed "of None" before)."""
    import numpy as np
    import yaml

    folder = tmp_path / "nfhiql" / "ENV_1" / "ENV"
    folder.mkdir(parents=True)
    (folder / "args.yml").write_text(yaml.safe_dump(dict(algo="nfhiql", env="scene-play-v0", seed=0,
                                                         dataset_fraction=0.5, n_timesteps=None)))
    (folder / "config.yml").write_text(yaml.safe_dump(dict(n_timesteps=50000, batch_size=256)))
    np.savez(folder.parent / "evaluations.npz", timesteps=[10000], task_successes=[[1, 0, 0, 0, 0]])
    (unfinished,) = unfinished_runs(tmp_path, [])
    assert unfinished["n_timesteps"] == 50000
    (tmp_path / "runs.jsonl").write_text(json.dumps(dict(algo="nfhiql", env="scene-play-v0", fraction=1.0, seed=0,
                                                         status="ok", timesteps=[10000], success=[0.1])))
    assert "| scene-play-v0 | NF-HIQL | 50% | 0 | 10000 of 50000 | 10k: 20 |" in report(tmp_path)


def test_gpu_check_runs_its_code_path_on_cpu(tmp_path, monkeypatch) -> None:
    """benchmarks/gpu_check.py is the one prepared device script: here it must at least run end to end."""
    import gpu_check

    out = tmp_path / "gpu_check.json"
    monkeypatch.setattr(sys, "argv", ["gpu_check.py", "--device", "cpu", "--sizes", "cpu", "--steps", "2",
                                      "--precisions", "highest", "--no-compile", "--out", str(out)])
    gpu_check.main()
    result = json.loads(out.read_text())
    assert result["correctness"]["ok"], result["correctness"]
    assert {"value_loss", "high_actor_loss", "low_actor_loss"} <= set(result["correctness"])
    (timing,) = result["timings"]
    assert timing["precision"] == "highest" and timing["ms_per_step"] > 0


def test_speed_table_and_interleaved_rows(tmp_path, monkeypatch) -> None:
    """benchmarks/speed.py end to end at the smallest setting: every column, and the turn-by-turn A/B."""
    import speed

    for args in (
        ["--steps", "2", "--out", str(tmp_path / "t.json")],
        ["--steps", "2", "--interleave", "2", "--precisions", "highest", "medium", "--out", str(tmp_path / "i.json")],
        ["--algos", "gcbc", "hiql", "--predict-rounds", "2", "--subgoal-update-interval", "3",
         "--out", str(tmp_path / "p.json")],
    ):
        monkeypatch.setattr(sys, "argv", ["speed.py", "--algos", "gcbc", "--sizes", "cpu", *args])
        speed.main()
    (row,) = json.loads((tmp_path / "t.json").read_text())["rows"]
    for key in ("ms_per_step", "ms_per_step_learn", "calib_ms", "predict_1_ms", "predict_64_ms", "torch_predict_1_ms",
                "numpy_predict_1_ms", "sampler_ms"):
        assert row[key] > 0, key
    assert row["calib_matmuls_per_step"] == row["ms_per_step"] / row["calib_ms"]
    assert row["gflop_per_step"] > 0
    rows = json.loads((tmp_path / "i.json").read_text())["rows"]
    assert [(r["matmul_precision"], r["compiled"]) for r in rows] == [("highest", False), ("medium", False)]
    assert all(r["calib_matmuls_min"] <= r["calib_matmuls_per_step"] <= r["calib_matmuls_max"] for r in rows)
    rows = json.loads((tmp_path / "p.json").read_text())["rows"]
    assert [r["path"] for r in rows] == ["predict", "torch pass", "exported"] * 2
    assert all(r["subgoal_update_interval"] == 3 for r in rows)
    assert all(0 < r["ms_min"] <= r["ms"] <= r["ms_max"] for r in rows)


def test_ops_experiments_run(capsys, monkeypatch) -> None:
    """benchmarks/ops.py, the operator timings behind the speed study, runs its cheap experiments end to end."""
    import ops

    monkeypatch.setattr(sys, "argv", ["ops.py", "--only", "layer_norm", "faults", "numpy", "--threads", "1"])
    ops.main()
    out = capsys.readouterr().out
    assert "layer_norm 2x4096x512: no affine" in out and "minor faults" in out and "exact GELU" in out


def test_study_carried_between_machines(tmp_path) -> None:
    """A study spanning machines: the committed folder's finished runs come back into a fresh sweep folder (rows
    already there win, failures are not carried), and publishing copies the report and each run's evaluations."""
    import numpy as np
    import yaml

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
    from publish_study import publish, restore

    def row(seed, final, status="ok"):
        return dict(algo="hiql", env="pointmaze-medium-navigate-v0", fraction=1.0, seed=seed, status=status,
                    timesteps=[1], success=[final])

    committed, out = tmp_path / "results", tmp_path / "out"
    committed.mkdir()
    rows = (row(0, 0.4), row(1, 0.5), row(2, 0, "failed"))
    (committed / "runs.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    restore(out, committed)
    from sb3_nfhiql.tune.sweep import read_runs

    assert {k[3]: r["success"] for k, r in read_runs(out).items()} == {0: [0.4], 1: [0.5]}
    (out / "runs.jsonl").write_text(json.dumps(row(0, 0.9)) + "\n")  # this machine's own row of seed 0
    restore(out, committed)
    restore(out, committed)  # twice: nothing is appended again
    assert {k[3]: r["success"] for k, r in read_runs(out).items()} == {0: [0.9], 1: [0.5]}
    assert len((out / "runs.jsonl").read_text().splitlines()) == 2

    run = out / "nfhiql" / "ENV_1"
    (run / "ENV").mkdir(parents=True)
    (run / "ENV" / "args.yml").write_text(yaml.safe_dump(dict(algo="nfhiql", seed=2, dataset_fraction=0.5)))
    np.savez(run / "evaluations.npz", timesteps=[10], task_successes=[[1.0, 0, 0, 0, 0]])
    (out / "table.md").write_text("table\n")
    (committed / "evaluations").mkdir()
    np.savez(committed / "evaluations" / "hiql_f1_s0.npz", timesteps=[5])  # from another machine: kept
    publish(out, committed)
    assert (committed / "table.md").read_text() == "table\n"
    assert (committed / "runs.jsonl").read_text() == (out / "runs.jsonl").read_text()
    assert sorted(p.name for p in (committed / "evaluations").iterdir()) == ["hiql_f1_s0.npz", "nfhiql_f0.5_s2.npz"]
    with np.load(committed / "evaluations" / "nfhiql_f0.5_s2.npz") as data:
        assert data["timesteps"].tolist() == [10]


def test_step_limit_rows_for_a_zoo_entry(tmp_path, capsys, monkeypatch) -> None:
    """benchmarks/step_limit.py on the HIQL @cpu entry: its FLOPs per step (fixed by the entry's sizes), the limit
    from the measured GEMM rate, and ratios that follow from both; bf16 refused by the parser where unsupported."""
    from sb3_nfhiql.common.nn import precision

    import step_limit

    out = tmp_path / "rows.json"
    step_limit.main(["--entry", "pointmaze-medium-navigate-v0@cpu", "--algos", "hiql", "--threads", "1",
                     "--precisions", "fp32", "--rounds", "2", "--steps", "1", "--compile", "off", "--out", str(out),
                     "--profile", "2"])
    (row,) = json.loads(out.read_text())["rows"]
    assert row["gflop_per_step"] == pytest.approx(0.2907, abs=1e-3)  # batch 256, 3x256 value, goal_rep and actors
    assert row["limit_ms"] == pytest.approx(1000 * row["gflop_per_step"] / row["gemm_gflops_fp32"])
    assert row["x_limit_min"] <= row["x_limit"] <= row["x_limit_max"] and not row["compiled"]
    printed = capsys.readouterr().out
    assert "| hiql | 1 | fp32 | no | 0.29 |" in printed and "Where an eager step goes (1 thread(s)" in printed
    assert row["profile"]["matmuls"] > 0 and row["profile"]["aten calls"] > 100
    monkeypatch.setattr(precision, "_cpu_flags", lambda: {})
    with pytest.raises(SystemExit):
        step_limit.main(["--precisions", "bf16"])
    assert "--precisions bf16: " in capsys.readouterr().err
    with pytest.raises(ValueError, match="--entry: expected an env id of"):
        step_limit.env_widths("humanoidmaze-medium-navigate-v0")


def test_step_limit_reads_a_study_s_tuned_entries(tmp_path) -> None:
    """-conf FOLDER: the entry comes from FOLDER/ALGO.yml (the manipulation study's tuned HIQL: batch 512, a 2x384
    value), not the package's zoo file; a folder without the algo's file is named before any model is built."""
    import step_limit

    out = tmp_path / "rows.json"
    tuned = pathlib.Path(__file__).resolve().parent.parent / "benchmarks" / "studies" / "manipulation" / "tuned"
    step_limit.main(["--entry", "cube-single-play-v0@tuned", "-conf", str(tuned), "--algos", "hiql", "--threads", "1",
                     "--precisions", "fp32", "--rounds", "1", "--steps", "1", "--compile", "off", "--out", str(out)])
    (row,) = json.loads(out.read_text())["rows"]
    assert row["batch_size"] == 512 and row["entry"] == "cube-single-play-v0@tuned"
    with pytest.raises(SystemExit, match=r"-conf: expected a folder holding hiql.yml, found no .*hiql.yml"):
        step_limit.main(["--entry", "cube-single-play-v0@tuned", "-conf", str(tmp_path), "--algos", "hiql"])


def test_parity_runner_trains_evaluates_and_skips_finished_runs(tmp_path, monkeypatch, capsys) -> None:
    """Our side of benchmarks/ogbench_parity.py (OGBench's needs its JAX venv): one row per run with the curve at
    every evaluation step, skipped when run again with the same settings, and a report row."""
    import ogbench_parity

    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    out = tmp_path / "parity"
    argv = ["--ogbench", str(tmp_path), "--venv", str(tmp_path), "--sides", "ours", "--env",
            "pointmaze-medium-navigate-v0", "--algos", "gcbc", "--seeds", "0", "--steps", "4", "--eval-at", "2", "4",
            "--eval-episodes", "1", "--max-episode-steps", "5", "--dataset-episodes", "2", "--batch-size", "8",
            "--hidden", "8", "--out", str(out)]
    ogbench_parity.main(argv)
    rows = ogbench_parity.read_runs(out / "runs.jsonl")
    assert len(rows) == 1 and [p["step"] for p in rows[0]["curve"]] == [2, 4]
    assert len(rows[0]["curve"][0]["tasks"]) == 5 and rows[0]["ours"]["batch_size"] == 8
    ogbench_parity.main(argv)
    assert "skip ours gcbc seed 0" in capsys.readouterr().out
    assert len(ogbench_parity.read_runs(out / "runs.jsonl")) == 1
    assert "| GCBC | ours | " in (out / "report.md").read_text()


def test_parity_table_gives_each_task_over_the_last_three_evaluations() -> None:
    """An env's overall figure can come from one task alone (scene at 50k steps): the parity table says so, per task,
    the mean over seeds of each run's last three evaluations."""
    import ogbench_parity

    def run(seed: int, task1: list[float]) -> dict:
        curve = [dict(step=1000 * (i + 1), overall=t / 5, tasks=[t, 0.0, 10.0 * seed, 0.0, 0.0], train_seconds=10.0)
                 for i, t in enumerate(task1)]
        return dict(env="e", algo="gcivl", side="ogbench", seed=seed, steps=4000, eval_episodes=10, curve=curve,
                    ours=None, ogbench=dict(batch_size=256))

    runs = [run(0, [100.0, 80.0, 70.0, 90.0]), run(1, [0.0, 60.0, 60.0, 60.0])]
    # seed 0's task 1 over its last three: 80; seed 1's: 60; task 3: 0 and 10 -> 70/0/5/0/0
    assert ogbench_parity.tasks_last_three([r["curve"] for r in runs]) == "70/0/5/0/0"
    (row,) = [line for line in ogbench_parity.table(runs) if line.startswith("| GCIVL | OGBench JAX |")]
    assert row.endswith("| 70/0/5/0/0 | 2.5 |")


def _session_plan(monkeypatch):
    import importlib.util

    path = pathlib.Path(__file__).resolve().parent.parent / "benchmarks" / "studies" / "manipulation" / "plan.py"
    spec = importlib.util.spec_from_file_location("manipulation_plan", path)
    plan = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, plan)  # its dataclass looks its module up there
    spec.loader.exec_module(plan)
    return plan


def test_session_plan_packs_the_runs_that_fit(tmp_path, capsys, monkeypatch) -> None:
    """The manipulation study's session plan: estimates from whole finished runs only (a resumed run's seconds are
    partial), pair-completing runs first, nothing over the budget, no run without its entry, and a script that
    runs exactly the planned runs."""
    plan = _session_plan(monkeypatch)
    study, conf = tmp_path / "study", tmp_path / "conf"
    (study / "a").mkdir(parents=True)
    conf.mkdir()
    (study / "study.json").write_text(json.dumps(dict(envs=["a", "b"], algos=["x", "y"], seed_list=[0, 1])))
    rows = [dict(algo="x", env="a", fraction=1.0, seed=0, status="ok", seconds=600, resumed_at=None),
            dict(algo="x", env="a", fraction=0.5, seed=0, status="ok", seconds=1200, resumed_at=None),
            dict(algo="y", env="a", fraction=1.0, seed=0, status="ok", seconds=60, resumed_at=20000),
            dict(algo="y", env="a", fraction=1.0, seed=1, status="failed", seconds=5, resumed_at=None)]
    (study / "a" / "runs.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    for algo in ("x", "y"):
        (conf / f"{algo}.yml").write_text("a@tuned:\n  n_timesteps: 10\na@cpu:\n  n_timesteps: 5\n")

    runs = plan.remaining_runs(study, plan.entries(conf, "tuned"))
    assert {(r.algo, r.fraction, r.seed): r.minutes for r in runs} == {
        ("x", 1.0, 1): 15.0, ("x", 0.5, 1): 15.0, ("y", 0.5, 0): None, ("y", 1.0, 1): None, ("y", 0.5, 1): None}
    assert [r.completes_pair for r in runs if r.algo == "y"] == [True, False, False]
    given = plan.remaining_runs(study, plan.entries(conf, "tuned"), {("y", "a"): 30.0})
    assert [(r.minutes, r.estimate()) for r in given if r.algo == "y"] == [(30.0, "~30 min, from --estimate")] * 3
    queues, left = plan.pack(runs, cores=1, minutes=20, margin=1.1)
    assert [(r.algo, r.fraction, r.seed) for r in queues[0]] == [("x", 1.0, 1)]  # 2 x 16.5 min > 20
    assert len(left) == 4

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    script = tmp_path / "plan.sh"
    args = ["--minutes", "40", "--study", str(study), "-conf", str(conf), "--write", str(script)]
    assert plan.main(args) == 1  # a's dataset is not cached: generating it takes 30 of the 40 minutes
    assert "datasets to generate first: a (budget for runs: 10 min)" in capsys.readouterr().out
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "a.npz").write_bytes(b"")
    assert plan.main(args + ["--cores", "2"]) == 0
    out = capsys.readouterr().out
    assert "not startable, no 'tuned' entry" in out and "x on b, y on b" in out
    text = script.read_text()
    assert text.count("sb3-nfhiql sweep") == 2
    assert "taskset -c 0 sb3-nfhiql sweep --algos x --envs a --fractions 1.0 --seeds 1" in text
    assert "taskset -c 1 sb3-nfhiql sweep --algos x --envs a --fractions 0.5 --seeds 1" in text
    assert f"conf={conf}" in text and "preset=tuned" in text
    assert plan.main(["--minutes", "0", "--study", str(study)]) == 2
    assert "--minutes: expected a positive number, found 0.0" in capsys.readouterr().err
    assert plan.main(["--minutes", "20", "--cores", "1", "--study", str(study), "-conf", str(conf),
                      "--estimate", "y:a=30"]) == 0
    out = capsys.readouterr().out
    assert out.count("longer than the budget itself") == 3 and "left for a later session: x a 0.5 seed 1" in out
    assert plan.main(["--minutes", "10", "--study", str(study), "--estimate", "y:a=soon"]) == 2
    assert "--estimate: expected ALGO:ENV=MINUTES with MINUTES > 0, found 'y:a=soon'" in capsys.readouterr().err


def test_session_plan_continues_a_run_its_script_left_stopped(tmp_path, capsys, monkeypatch) -> None:
    """A run that the plan's own script started and that stopped after a checkpoint (the session ended) is found by
    the next plan in the same folder as sweep would find it: planned first, for the steps it has left."""
    import shlex

    import yaml

    from sb3_nfhiql.tune import sweep as sweep_module

    plan = _session_plan(monkeypatch)
    env = "pointmaze-medium-navigate-v0"
    study, conf, out, data = tmp_path / "study", tmp_path / "conf", tmp_path / "out", tmp_path / "data"
    for folder in (study / env, conf, data):
        folder.mkdir(parents=True)
    (data / f"{env}.npz").write_bytes(b"")  # cached: no generation time off the budget
    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(data))
    (study / "study.json").write_text(json.dumps(dict(envs=[env], algos=["gcbc"], seed_list=[0, 1])))
    finished = dict(algo="gcbc", env=env, fraction=0.5, seed=1, status="ok", seconds=6000, resumed_at=None)
    (study / env / "runs.jsonl").write_text(json.dumps(finished) + "\n")
    entry = {"n_timesteps": 100, "eval_freq": 25, "dataset": str(data / f"{env}.npz")}
    (conf / "gcbc.yml").write_text(yaml.safe_dump({f"{env}@tuned": entry}))
    args = ["--minutes", "130", "--cores", "1", "--study", str(study), "-conf", str(conf), "--out", str(out)]

    monkeypatch.chdir(tmp_path)
    assert plan.main(args + ["--write", "plan.sh"]) == 0
    first = capsys.readouterr().out
    assert "core 0 (~100 min): gcbc pointmaze-medium-navigate-v0 1 seed 1 (~100 min)" in first  # the pair first
    # The script's first sweep, run as its shell would (its variables are the plan's), stops after step 25.
    text = pathlib.Path("plan.sh").read_text()
    line = text[text.index("sb3-nfhiql sweep"):].split(";")[0]
    for name, value in (("$preset", "tuned"), ("$conf", str(conf)), ("$out", str(out))):
        line = line.replace(f'"{name}', f'"{value}')
    flags = shlex.split(line)[2:]  # after `sb3-nfhiql sweep`

    def stop_after_a_checkpoint(ray, pending, root, *rest) -> None:
        for spec in pending:
            run_dir = pathlib.Path(spec["flags"]["log_folder"]) / spec["algo"] / f"{env}_1"
            (run_dir / env).mkdir(parents=True)
            (run_dir / env / "args.yml").write_text(yaml.safe_dump({"command": "train", **spec["flags"]}))
            (run_dir / "rl_model_25_steps.zip").write_bytes(b"")

    monkeypatch.setattr(sweep_module, "require", lambda *a: None)
    monkeypatch.setattr(sweep_module, "_run_on_ray", stop_after_a_checkpoint)
    assert sweep_module.main(flags) == 0
    assert plan.main(args) == 0
    again = capsys.readouterr().out
    assert ("core 0 (~75 min): gcbc pointmaze-medium-navigate-v0 1 seed 1 (~75 min left, resumes from step 25)"
            in again), again
    assert "left for a later session: gcbc pointmaze-medium-navigate-v0 1 seed 0 (~100 min)" in again
    stopped = plan.with_resume_points(plan.remaining_runs(study, plan.entries(conf, "tuned")), out, conf, "tuned")
    assert [(r.seed, r.fraction, r.resumes_from) for r in stopped] == [(0, 1.0, None), (0, 0.5, None), (1, 1.0, 25)]
    # Another folder, or other flags (here another zoo file), are not this run's attempt: it starts afresh.
    assert plan.resume_point(stopped[2], tmp_path / "elsewhere", conf, "tuned") is None
    other = tmp_path / "other"
    other.mkdir()
    (other / "gcbc.yml").write_text((conf / "gcbc.yml").read_text())
    assert plan.resume_point(stopped[2], out, other, "tuned") is None
