"""The manipulation study's assemble.py: only a finished tuning study becomes a tuned entry."""

import pathlib
import subprocess
import sys

import yaml

ASSEMBLE = pathlib.Path(__file__).parents[1] / "benchmarks" / "studies" / "manipulation" / "assemble.py"
HEADER = "trial,state,success,steps\n"


def _study(root: pathlib.Path, name: str, states: list[str]) -> None:
    study = root / "optuna" / name
    study.mkdir(parents=True)
    rows = "".join(f"{i},{state},0.1,20000\n" for i, state in enumerate(states))
    (study / "trials.csv").write_text(HEADER + rows)
    entry = {"batch_size": 512, "n_timesteps": 20000, "eval_freq": 10000, "eval_episodes": 10, "expectile": 0.8}
    (study / "best.yml").write_text(yaml.safe_dump({"cube-single-play-v0@tuned": entry}))


def _assemble(tuning: pathlib.Path, conf: pathlib.Path, trials: int) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ASSEMBLE), str(tuning), str(conf), "--envs", "cube-single-play-v0",
                           "--trials", str(trials)], capture_output=True, text=True, check=True)


def test_assemble_writes_finished_studies_with_the_cpu_entrys_budget(tmp_path) -> None:
    _study(tmp_path / "tuning", "gcivl-cube-single-play-v0", ["COMPLETE", "FAIL", "COMPLETE", "COMPLETE"])
    _study(tmp_path / "tuning", "hiql-cube-single-play-v0", ["COMPLETE", "COMPLETE", "RUNNING"])
    result = _assemble(tmp_path / "tuning", tmp_path / "conf", trials=3)

    (entry,) = yaml.safe_load((tmp_path / "conf" / "gcivl.yml").read_text()).values()
    shipped = yaml.safe_load((ASSEMBLE.parents[3] / "zoo_configs" / "gcivl.yml").read_text())
    cpu = shipped["cube-single-play-v0@cpu"]
    assert entry["expectile"] == 0.8 and entry["batch_size"] == 512  # the trial's own settings
    assert entry["n_timesteps"] == cpu["n_timesteps"] != 20000  # the comparison's budget, not the trial's
    assert entry["eval_freq"] == cpu["eval_freq"]
    # HIQL's study has 2 of its 3 trials: no tuned file that would look final
    assert not (tmp_path / "conf" / "hiql.yml").exists()
    assert "hiql on cube-single-play-v0: 2 of 3 trials finished, left out" in result.stderr


def _heads_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("heads", ASSEMBLE.with_name("heads.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_heads_table_reads_each_runs_evaluations_and_late_weights(tmp_path) -> None:
    import numpy as np

    heads = _heads_module()
    run = tmp_path / "nfhiql" / "nfhiql" / "cube-single-play-v0_1"
    run.mkdir(parents=True)
    np.savez(run / "evaluations.npz", timesteps=np.array([10000, 20000]),
             task_successes=np.array([[0.0, 0.1, 0.0, 0.0, 0.4], [0.2, 0.4, 0.0, 0.0, 0.9]]))
    rows = "".join(f"{w},{n}\n" for n, w in [(1000, 0.9), (15000, 0.5), (16000, 0.4), (20000, 0.3)])
    (run / "progress.csv").write_text("train/high_actor/weight_clipped,train/n_updates\n" + rows)
    row = next(line for line in heads.table(tmp_path).splitlines() if line.startswith("| nfhiql |"))
    # 10k: mean of 0.5 / 5 tasks; 20k: 1.5 / 5; weights: the steps after 15k only
    assert row.rstrip(" |").split(" | ")[2:6] == ["10", "30", "20 / 40 / 0 / 0 / 90", "35%"]
    assert "| hiql | HIQL's `@cpu` entry (Gaussian actors at both levels) | - | - | - | - |" in heads.table(tmp_path)


def test_heads_runs_differ_only_in_their_params(tmp_path) -> None:
    heads = _heads_module()
    base = heads.command("nfhiql", tmp_path)
    assert base[:4] == ["sb3-nfhiql", "train", "--algo", "nfhiql"]
    # the entry the runs started from is pinned: a later change of the shipped @cpu entry does not move them
    assert base[base.index("-params") + 1:] == heads.ENTRY_0_10_1
    swapped = heads.command("nfhiql_low_gaussian", tmp_path)
    assert swapped[:base.index("-f")] == base[:base.index("-f")]
    params = swapped[swapped.index("-params") + 1:]
    assert params[:-1] == heads.ENTRY_0_10_1 and "low_actor_head='gaussian'" in params[-1]
    assert "-params" not in heads.command("hiql", tmp_path)


def test_the_study_readme_shows_what_heads_table_prints() -> None:
    study = ASSEMBLE.parent
    assert _heads_module().table(study / "heads") in (study / "README.md").read_text()
