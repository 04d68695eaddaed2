"""Studies sweep any parameter key, valve keys included, and their plots name quantities with units."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import pandas as pd
import pytest

from pneumarm.cli import main
from pneumarm.study import Study
from pneumarm.study.plots import METRIC_LABELS, STEP_METRICS, plot_study


@pytest.fixture(scope="module")
def valve_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 x 2 sweep over a valve area and omega_n on the short end step (4 quick cases)."""
    out = tmp_path_factory.mktemp("valve_sweep")
    assert main(["sweep", "step:end:0.01", "--grid", "extend.valve.fill_area=1.8e-6,2.2e-6",
                 "--grid", "controller.extend.natural_frequency=10,15", "--workers", "1", "--no-plots",
                 "--out", str(out)]) == 0
    return out


def test_a_sweep_over_a_valve_key_runs_each_value(valve_sweep: Path) -> None:
    table = pd.read_parquet(valve_sweep / "results.parquet")
    assert set(table["status"]) == {"ok"}
    assert sorted(table["extend.valve.fill_area"].unique()) == [1.8e-6, 2.2e-6]
    # The valve size reaches the physics: a larger fill orifice moves the load differently.
    by_area = table.groupby("extend.valve.fill_area")["air_consumed_kg"].mean()
    assert by_area[1.8e-6] != by_area[2.2e-6]


def test_a_sweep_over_a_pair_element_and_a_bad_valve_value(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "step:end:0.01", "--grid", "extend.valve.fill_discharge.0=0.45,0.55", "--workers", "1",
                 "--no-plots", "--out", str(tmp_path / "pair")]) == 0
    table = pd.read_parquet(tmp_path / "pair" / "results.parquet")
    assert sorted(table["extend.valve.fill_discharge.0"]) == [0.45, 0.55] and set(table["status"]) == {"ok"}
    assert main(["sweep", "step:end:0.01", "--grid", "extend.valve.fill_area=2e-6,-1e-6",
                 "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "case 2" in err and "OrificeValve.fill_area = -1e-06: must be >= 0" in err


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Any]]:
    """The figures the plots draw, kept open to be read (closed after the test)."""
    kept: list[Any] = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    for fig in kept:
        close(fig)


def test_plots_label_quantities_and_units(valve_sweep: Path, tmp_path: Path, figures: list[Any]) -> None:
    study = Study(targets=["step:end:0.01"], grid={"extend.valve.fill_area": [1.8e-6, 2.2e-6],
                                                    "controller.extend.natural_frequency": [10, 15]})
    written = plot_study(pd.read_parquet(valve_sweep / "results.parquet"), study, tmp_path)
    assert written and len(figures) == len(written)
    labels = {}
    for fig in figures:
        ax, bar = fig.axes
        labels[ax.get_title()] = (ax.get_xlabel(), ax.get_ylabel(), bar.get_ylabel())
    assert labels["overshoot [%] (pwm_cascade)"] == ("valve fill area Av1 of extend [m^2]",
                                                      "omega_n of extend [rad/s]", "overshoot [%]")
    assert labels["rise time [s] (pwm_cascade)"][2] == "rise time [s]"
    texts = " ".join(" ".join((title, *axes)) for title, axes in labels.items())
    for column in ("overshoot_pct", "rise_s", "controller.extend.natural_frequency", "extend.valve.fill_area"):
        assert column not in texts


def test_line_plots_label_both_axes(valve_sweep: Path, tmp_path: Path, figures: list[Any]) -> None:
    table = pd.read_parquet(valve_sweep / "results.parquet")
    table = table[table["controller.extend.natural_frequency"] == 15.0]
    study = Study(targets=["step:end:0.01"], grid={"extend.valve.fill_area": [1.8e-6, 2.2e-6]})
    plot_study(table, study, tmp_path)
    axes = {fig.axes[0].get_title(): fig.axes[0] for fig in figures}
    assert axes["settling time [s]"].get_xlabel() == "valve fill area Av1 of extend [m^2]"
    assert axes["settling time [s]"].get_ylabel() == "settling time [s]"


def test_every_metric_has_a_label() -> None:
    from pneumarm.study.plots import CASE_METRICS

    assert set(STEP_METRICS) | set(CASE_METRICS) == set(METRIC_LABELS)
    assert all(label.endswith("]") for label in METRIC_LABELS.values())


def test_a_sweep_over_the_shared_supply_reports_its_sag(tmp_path: Path) -> None:
    fragment = Path(__file__).resolve().parents[2] / "models" / "mm2_arm" / "params" / "shared_supply.toml"
    assert main(["sweep", "step_lift", "--grid", "supplies.line.volume=1e-4,1e-3", "--params", str(fragment),
                 "--set", "supplies.line.flow_limit=1e-3", "--set", "supplies.line.set_pressure=5e5",
                 "--workers", "1", "--no-plots", "--out", str(tmp_path / "line")]) == 0
    table = pd.read_parquet(tmp_path / "line" / "results.parquet")
    assert set(table["status"]) == {"ok"}
    lowest = table.groupby("supplies.line.volume")["supply_min_pressure_Pa"].first()
    assert (lowest < 5e5).all() and lowest[1e-4] < lowest[1e-3]  # the smaller reservoir sags further
