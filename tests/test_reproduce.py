"""``pneumarm reproduce``: the full figure studies, end to end (slow: CI runs it)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from pneumarm.cli import main
from pneumarm.reproduce import CASES, COLUMNS


@pytest.mark.slow
def test_reproduce_writes_figures_and_metrics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    for figure in (4, 6, 7, 8):
        assert (tmp_path / f"fig{figure}.png").stat().st_size > 20_000
    with (tmp_path / "metrics.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert tuple(rows[0]) == COLUMNS
    assert len(rows) == len(CASES)
    assert {r["figure"] for r in rows} == {"4", "6", "7", "8"}
    assert {r["start"] for r in rows} == {"end", "mid"}
    with_ff = next(r for r in rows if r["figure"] == "4" and r["case"] == "alpha=1" and r["start"] == "mid")
    assert abs(float(with_ff["e_ss_m"])) <= 0.3e-3
    markdown = (tmp_path / "metrics.md").read_text()
    assert markdown.count("\n| ") == len(CASES) + 1
    assert "[24/24]" in capsys.readouterr().out  # progress lines
