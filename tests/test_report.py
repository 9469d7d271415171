"""The results record: every table of ``benchmarks/README.md`` is what ``benchmarks/report.py`` prints from the
committed study files, and a table follows its files (it is generated, not typed)."""

from __future__ import annotations

import json
import pathlib
import shutil
import sys

import pytest

BENCHMARKS = pathlib.Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

import report  # noqa: E402


def test_the_committed_record_is_what_the_report_prints() -> None:
    assert report.stale_blocks() == [], "run: python benchmarks/report.py --write"


def test_a_table_follows_its_files(tmp_path, monkeypatch) -> None:
    studies = tmp_path / "studies"
    shutil.copytree(BENCHMARKS / "studies" / "main_job", studies / "main_job",
                    ignore=shutil.ignore_patterns("steps6k", "*.png", "*.csv"))
    monkeypatch.setattr(report, "STUDIES", studies)
    before = report.main_job()
    summary = studies / "main_job" / "seed1" / "summary.json"
    data = json.loads(summary.read_text())
    data["final_eval"]["overall_success"] = 0.42
    summary.write_text(json.dumps(data))
    after = report.main_job()
    assert "| 1 | 7.6 min | 42 |" in after and after != before


def test_write_fills_the_blocks_and_check_then_passes(tmp_path, capsys) -> None:
    record = tmp_path / "README.md"
    record.write_text("".join(f"# {name}\n<!-- report:{name} -->\nstale\n<!-- /report:{name} -->\n"
                              for name in report.SECTIONS))
    assert report.main(["--check", "--record", str(record)]) == 1
    assert "out of date: " + ", ".join(report.SECTIONS) in capsys.readouterr().err
    assert report.main(["--write", "--record", str(record)]) == 0
    assert report.main(["--check", "--record", str(record)]) == 0
    assert "stale" not in record.read_text()


def test_a_record_without_a_block_is_refused(tmp_path) -> None:
    record = tmp_path / "README.md"
    record.write_text("# no blocks here\n")
    with pytest.raises(SystemExit, match="expected a block <!-- report:main_job -->"):
        report.write(record)


def test_the_manipulation_table_reads_finished_pairs_and_names_what_is_missing(tmp_path, monkeypatch) -> None:
    """Per method: 100% and 50% over the seeds that finished, the drop (an interval only with 2+ seeds), the
    per-task figures at 100%; methods still short of their seeds are listed, and an env with no run says so."""
    study = tmp_path / "studies" / "manipulation"
    (study / "cube").mkdir(parents=True)
    (study / "study.json").write_text(json.dumps({"envs": ["cube", "scene"], "algos": ["nfgcbc", "gciql"],
                                                  "seeds": "0-1", "seed_list": [0, 1], "machine": "m",
                                                  "commit": "c", "command": "x"}))

    def row(algo, fraction, seed, final):
        tasks = [[final] * 5] * 3  # three evaluations, every task at `final`
        return json.dumps(dict(algo=algo, env="cube", fraction=fraction, seed=seed, status="ok",
                               success=[0.0, final, final, final], task_success_curve=[[0.0] * 5, *tasks]))

    rows = [row("nfgcbc", 1.0, 0, 0.6), row("nfgcbc", 1.0, 1, 0.8), row("nfgcbc", 0.5, 0, 0.5),
            row("nfgcbc", 0.5, 1, 0.5), row("gciql", 1.0, 0, 0.4)]
    (study / "cube" / "runs.jsonl").write_text("\n".join(rows) + "\n")
    monkeypatch.setattr(report, "STUDIES", tmp_path / "studies")
    monkeypatch.setattr(report, "_provenance", lambda name: "")
    text = report.manipulation()
    assert "| NF-GCBC | 70.0 ± 14.1 (n=2) | 50.0 ± 0.0 (n=2) | +20.0 [" in text
    assert "| 70 | 70 | 70 | 70 | 70 |" in text  # per task at 100%: the mean over seeds
    assert "| GCIQL | 40.0 (n=1) | - | - | 40 | 40 | 40 | 40 | 40 |" in text
    assert "Still to run (finished runs at 100% + 50%): GCIQL (1 + 0 of 2 + 2)." in text
    scene = text[text.index("**scene**"):]
    assert "| method |" not in scene and "NF-GCBC (0 + 0 of 2 + 2), GCIQL (0 + 0 of 2 + 2)" in scene
    from report_manipulation import ranking_cells

    (row_cube,) = ranking_cells(study)  # scene has no run: no row
    assert row_cube == ("The methods on cube, all the episodes (tuned `@cpu` entries, 50k steps)",
                        "by mean: NF-GCBC, GCIQL (so far: GCIQL 1 of 2 seeds)",
                        "NF-GCBC 70.0 ± 14.1 (n=2), GCIQL 40.0 (n=1)")


def test_the_main_job_tables_read_the_last_model_and_each_screened_run(tmp_path) -> None:
    """A seed's held-out cell is its last model's even when the run's ``best_model.zip`` is scored after it; a
    screened run's row is its checkpoints, its last evaluation per task and its best evaluation."""
    import numpy as np
    from report_main_job import screening_table, seeds_table

    study = tmp_path / "job"
    (study / "seed0").mkdir(parents=True)
    (study / "wall_times.txt").write_text("seed 0 rc 0 wall 883.2 s\nseed 1 rc 1 wall 5.0 s\n")
    final = {"overall_success": 0.74, "success_by_task": {str(t): 0.74 for t in range(1, 6)}}
    (study / "seed0" / "summary.json").write_text(json.dumps({"final_eval": final}))
    rows = [{"seed": 0, "model": "pointmaze-medium-navigate-v0.zip", "overall": 0.77, "per_task": [1.0] * 5},
            {"seed": 0, "model": "best_model.zip", "overall": 0.73, "per_task": [0.0] * 5}]
    (study / "heldout.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    lines, overall = seeds_table(study)
    assert overall == [74.0] and lines[2] == "| 0 | 14.7 min | 74 | 74/74/74/74/74 | 77 (100/100/100/100/100) |"

    run = tmp_path / "screening" / "A_s10"
    run.mkdir(parents=True)
    np.savez(run / "evaluations.npz", timesteps=np.array([5000, 10000]), successes=np.array([[1.0, 0.0], [1.0, 1.0]]),
             task_successes=np.array([[1, 0, 0.5, 1, 0], [1, 1, 1, 0.25, 1]]))
    (run / "summary.json").write_text(json.dumps({"best_eval": {"timestep": 10000, "success": 1.0}}))
    table = screening_table(tmp_path / "screening").splitlines()
    assert table[2] == "| A | 10 | 50 | 100 | - | - | 100/100/100/25/100 | 100 (10k) |"


def test_the_main_jobs_limits_table_is_what_far_tasks_prints() -> None:
    """The study README's table of what limits the main job is typed from `far_tasks.py`'s output; it must
    still be what the script reads from the other studies' rows (and the bar counts the runs it should)."""
    sys.path.insert(0, str(BENCHMARKS / "studies" / "main_job"))
    import far_tasks

    assert far_tasks.meets_bar(0.85, [1.0, 1.0, 0.05, 1.0, 1.0])
    assert not far_tasks.meets_bar(0.93, [1.0, 1.0, 0.0, 1.0, 1.0])
    assert not far_tasks.meets_bar(0.84, [1.0, 1.0, 0.2, 1.0, 1.0])
    rows = [line for line in far_tasks.table().splitlines() if line.startswith("|")][2:]
    assert len(rows) == 13
    readme = (BENCHMARKS / "studies" / "main_job" / "README.md").read_text()
    assert [row for row in rows if row not in readme] == [], "paste far_tasks.py's table into the README"


def test_the_half_data_claim_needs_both_methods_on_paired_seeds_and_an_interval_that_excludes_zero() -> None:
    """The paper's claim reads (HIQL's drop - NF-HIQL's) over the seeds that finished both fractions: no row until
    each method has one, no verdict on one seed, and a verdict only where the bootstrap interval excludes 0."""
    from report_manipulation import half_data_claim

    def row(algo, fraction, seed, final):
        return dict(algo=algo, fraction=fraction, seed=seed, success=[final] * 3, task_success_curve=[[final] * 5] * 3)

    nf = [row("nfhiql", f, s, v) for s, (a, b) in enumerate([(0.4, 0.39), (0.36, 0.35), (0.38, 0.36)])
          for f, v in ((1.0, a), (0.5, b))]
    hiql = [row("hiql", f, s, v) for s, (a, b) in enumerate([(0.2, 0.04), (0.22, 0.08), (0.18, 0.02)])
            for f, v in ((1.0, a), (0.5, b))]
    assert half_data_claim(nf) is None
    assert half_data_claim(nf + [row("hiql", 1.0, 0, 0.2)]) is None  # HIQL's seed 0 has no 50% run yet
    answer, figure = half_data_claim(nf[:2] + hiql[:2])
    assert answer == "no verdict yet (1 seed)" and "[no interval: 1 seed]" in figure
    answer, figure = half_data_claim(nf + hiql)
    assert answer == "holds: NF-HIQL loses less than HIQL"
    assert figure.startswith("drops (100% -> 50%): NF-HIQL +1.3 (n=3), HIQL +15.3 (n=3); HIQL's - NF-HIQL's +14.0 [")
    swapped = [dict(r, algo="hiql" if r["algo"] == "nfhiql" else "nfhiql") for r in nf + hiql]
    assert half_data_claim(swapped)[0] == "reversed: NF-HIQL loses more than HIQL"
    same = nf + [dict(r, algo="hiql") for r in nf]
    assert half_data_claim(same)[0].startswith("not measurable here")


def test_the_tuning_row_ranks_the_methods_once_every_study_of_an_env_has_finished(tmp_path) -> None:
    """Each method's best finished trial, ranked; an env with a study short of its trials (or none) has no row."""
    from report_manipulation import TUNING_TRIALS, tuning_cells

    study = tmp_path / "manipulation"
    study.mkdir()
    (study / "study.json").write_text(json.dumps({"envs": ["cube", "scene"], "algos": ["nfgcbc", "gciql"]}))

    def trials(algo, env, values, failed=0):
        folder = study / "tuning" / "optuna" / f"{algo}-{env}"
        folder.mkdir(parents=True)
        rows = ["trial,state,success"] + [f"{i},COMPLETE,{v}" for i, v in enumerate(values)]
        rows += [f"{len(values) + i},FAIL," for i in range(failed)]
        (folder / "trials.csv").write_text("\n".join(rows) + "\n")

    trials("nfgcbc", "cube", [0.5, 0.64] + [0.1] * (TUNING_TRIALS - 2), failed=1)
    trials("gciql", "cube", [0.12] + [0.0] * (TUNING_TRIALS - 1))
    trials("nfgcbc", "scene", [0.3] * TUNING_TRIALS)
    trials("gciql", "scene", [0.2] * (TUNING_TRIALS - 1))  # still running
    (cell,) = tuning_cells(study)
    assert cell == (f"The best of an equal search on cube ({TUNING_TRIALS} trials of 20k steps each, one seed, the "
                    "tuning episodes)", "NF-GCBC > GCIQL", "NF-GCBC 64%, GCIQL 12%")


def test_the_parity_rows_compare_runs_of_equal_updates_only() -> None:
    """A longer run of one side (where an env's other tasks open) is no seed of the equal-steps comparison: the
    verdict reads the 50k runs alone, and a number of updates only one side ran gets no row."""

    def run(side: str, seed: int, steps: int, overall: float) -> dict:
        return dict(env="scene-play-v0", algo="gcivl", side=side, seed=seed, steps=steps,
                    curve=[dict(step=steps * i // 3, overall=overall) for i in (1, 2, 3)])

    runs = [run("ours", 0, 50000, 10.0), run("ogbench", 0, 50000, 16.0), run("ogbench", 0, 300000, 60.0)]
    (row,) = report.parity_cells(runs, "link")
    assert row[0].startswith("GCIVL on scene-play-v0 beside OGBench's JAX GCIVL (same data, sizes, 50k steps")
    assert row[1] == "no verdict yet: within 10 points on too few seeds"
    assert row[2] == "last three evaluations: ours 10.0 (n=1), OGBench 16.0 (n=1)"
    runs += [run("ours", 1, 50000, 30.0), run("ogbench", 1, 50000, 18.0)]
    (row,) = report.parity_cells(runs, "link")
    assert row[1] == "at parity: the gap is within the seeds' spread"  # gap +3, spread 20
    assert "ours 20.0 ± 14.1 (n=2), OGBench 17.0 ± 1.4 (n=2)" in row[2]
