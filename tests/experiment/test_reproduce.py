"""``pneumarm reproduce``: the full figure studies, end to end (slow: CI runs it)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from pneumarm.cli import main
from pneumarm.experiment.reproduce import CASES, COLUMNS, METRIC_COLUMNS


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
    assert {r["pwm_sampling"] for r in rows} == {"latched", "natural"}

    def row(figure: int, case: str, start: str, sampling: str = "latched") -> dict[str, float]:
        found = [r for r in rows if (r["figure"], r["case"], r["start"], r["pwm_sampling"])
                 == (str(figure), case, start, sampling)]
        assert len(found) == 1, (figure, case, start, sampling)
        return {k: float(v) for k, v in found[0].items() if k in METRIC_COLUMNS}

    with_ff = row(4, "alpha=1", "mid")
    assert abs(with_ff["e_ss_m"]) <= 0.3e-3
    # Every PWM case has its natural-sampling twin; the relay of Fig 6 runs only unmodulated.
    latched = {(r["figure"], r["case"], r["start"]) for r in rows if r["pwm_sampling"] == "latched"}
    natural = {(r["figure"], r["case"], r["start"]) for r in rows if r["pwm_sampling"] == "natural"}
    assert natural - latched == {("6", "on-off", "end"), ("6", "on-off", "mid")} and latched <= natural
    assert {r["value"] for r in rows if r["figure"] == "7"} == {"0.005", "0.01", "0.02", "0.05", "0.1"}
    assert {r["value"] for r in rows if r["figure"] == "8"} == {"5", "10", "15", "20", "30", "40"}
    # The paper's PWM (issue 7's acceptance figures): the baseline 25 mm step from the end rises in
    # about 130 ms with a few percent overshoot; a stiff outer loop and a slow carrier overshoot.
    baseline = row(6, "PWM", "end")
    assert abs(baseline["rise_s"] - 0.130) <= 0.2 * 0.130
    assert 3.0 <= baseline["overshoot_pct"] <= 8.0
    assert row(8, "omega_n=30 rad/s", "mid")["overshoot_pct"] >= 50.0
    for start in ("end", "mid"):
        assert row(7, "T_c=100 ms", start)["overshoot_pct"] > 50.0
    # Natural sampling is a different modulator: same case, different response.
    assert row(6, "PWM", "end", "natural")["rise_s"] != baseline["rise_s"]
    markdown = (tmp_path / "metrics.md").read_text()
    assert markdown.count("\n| ") == len(CASES) + 1
    assert f"[{len(CASES)}/{len(CASES)}]" in capsys.readouterr().err  # progress lines (logging, on stderr)
