"""The comparison runner's report: the paper's table (mean +- std over seeds) and the 100% -> 50% drop."""

from __future__ import annotations

import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))

from compare import report  # noqa: E402


def test_report_table_and_plots(tmp_path) -> None:
    rows = []
    for algo, finals in {"nfhiql": {1.0: [0.5, 0.7], 0.5: [0.4, 0.6]}, "hiql": {1.0: [0.6, 0.6], 0.5: [0.1, 0.3]}}.items():
        for fraction, values in finals.items():
            for seed, final in enumerate(values):
                rows.append(dict(algo=algo, task="pointmaze-medium-navigate-v0", fraction=fraction, seed=seed,
                                 timesteps=[1, 2, 3], success=[0.0, final, final], final=final))
    (tmp_path / "runs.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    table = report(tmp_path)
    assert "| pointmaze-medium-navigate-v0 | 60.0 ± 14.1 (n=2) | 60.0 ± 0.0 (n=2) |" in table
    assert "| pointmaze-medium-navigate-v0 | 50.0 ± 14.1 (n=2) | 20.0 ± 14.1 (n=2) |" in table
    assert "| pointmaze-medium-navigate-v0 | +10.0 | +40.0 |" in table
    assert (tmp_path / "curves.png").stat().st_size > 1000 and (tmp_path / "fractions.png").stat().st_size > 1000
