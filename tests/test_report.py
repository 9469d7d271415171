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
                    ignore=shutil.ignore_patterns("steps6k", "*.png", "*.npz", "*.csv"))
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
