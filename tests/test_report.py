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
    assert "| GCIQL | 40.0 ± 0.0 (n=1) | - | - | 40 | 40 | 40 | 40 | 40 |" in text
    assert "Still to run (finished runs at 100% + 50%): GCIQL (1 + 0 of 2 + 2)." in text
    scene = text[text.index("**scene**"):]
    assert "| method |" not in scene and "NF-GCBC (0 + 0 of 2 + 2), GCIQL (0 + 0 of 2 + 2)" in scene
