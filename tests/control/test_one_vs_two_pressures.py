"""The paper's claim (one pressure instead of two, section 3.2.2) as the model answers it.

The study is scripts/one_vs_two_pressures.py; its table is in the README.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "one_vs_two_pressures.py"


def _study_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("one_vs_two_pressures", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


study = _study_module()


@pytest.fixture(scope="module")
def table() -> dict[str, dict[str, float]]:
    rows = study.study(targets=(0.02, 0.10, 0.18))
    return {s["circuit"]: s for s in study.summary(rows)}


def test_one_pressure_keeps_the_operating_pressure_over_the_stroke(table: dict[str, dict[str, float]]) -> None:
    """Paper: p1 at rest stays inside the friction band 2 Fc / D1 (22 kPa each way) at every position.

    One spool on two chambers (closed_center_53, proportional_53): the trapped air sets the
    operating pressure, which then moves with the position, by several times the paper's spread.
    """
    from pneumarm.model.loader import load_model
    params = load_model("single_axis").parameters["extend"]
    band = 2.0 * params.coulomb_friction / params.controlled_displacement
    paper = table["paper"]["p1_max"] - table["paper"]["p1_min"]
    assert paper < band
    for circuit in ("closed_center_53", "proportional_53"):
        spread = table[circuit]["mean_max"] - table[circuit]["mean_min"]
        assert spread > 3.0 * paper, circuit
    # Independent valves per chamber (four_22 and two_3way) hold the mean pressure with their extra valve.
    for circuit in ("four_22", "two_3way"):
        assert table[circuit]["mean_max"] - table[circuit]["mean_min"] < band, circuit


def test_both_reach_the_paper_accuracy_and_two_pressures_settle_no_slower(table: dict[str, dict[str, float]]) -> None:
    for circuit, row in table.items():
        assert row["worst_error"] < study.BAND, circuit
        assert row["worst_settle"] <= table["paper"]["worst_settle"], circuit


def test_air_two_3way_vents_most_and_a_closed_centre_least(table: dict[str, dict[str, float]]) -> None:
    """Two 3-way valves always fill or vent both chambers; a closed centre spends air only to move."""
    assert table["two_3way"]["air"] > 2.0 * table["paper"]["air"]
    assert table["closed_center_53"]["air"] < table["paper"]["air"]
    assert table["four_22"]["air"] < table["paper"]["air"]
