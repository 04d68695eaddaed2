"""A warm worker (models, motions and capability checks kept between cases) gives a fresh process's results."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pneumarm.experiment import run as run_module
from pneumarm.study import Study, execute, expand
from pneumarm.study.execute import prepare, run_case

# A short arm motion (two moves and a hold), so that a case takes a fraction of a second.
SHORT = """format = "pneumarm-motion"
version = 1
model = "mm2_arm"

[[step]]
kind = "move"
duration_s = 0.6
targets = { lift_mm = 60.0, extend_mm = 40.0 }

[[step]]
kind = "hold"
duration_s = 0.3
"""


@pytest.fixture
def cold(monkeypatch: pytest.MonkeyPatch) -> None:
    """This process as a freshly started worker: no model loaded, nothing kept."""
    monkeypatch.setattr(execute, "_MODELS", {})
    monkeypatch.setattr(execute, "_WARM", [])


def table_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without the wall time (the only column that may differ between identical runs)."""
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in rows]


def cases(tmp_path: Path) -> tuple[Any, Any, Any]:
    motion = tmp_path / "short.toml"
    motion.write_text(SHORT)
    study = Study(targets=[str(motion)], grid={"extend.supply_pressure": [4.5e5, 3.5e5]}, repeat=2,
                  set=["sensors.position_noise=2e-5", "scene.object.mass=0.4", "lift.friction.scale=1.2"])
    first, first_again, other, _ = expand(study)  # expand order: the repeats of one pressure, then the next
    assert first.parameters == first_again.parameters != other.parameters and first.seed != first_again.seed
    return first, first_again, other


def test_a_case_after_another_on_a_warm_worker_equals_it_on_a_fresh_one(
        tmp_path: Path, cold: None, monkeypatch: pytest.MonkeyPatch) -> None:
    first, first_again, other = cases(tmp_path)
    fresh = run_case(first)
    assert fresh[0]["status"] == "ok", fresh[0]["failure"]
    checks = []
    capable = run_module._capable
    monkeypatch.setattr(run_module, "_capable", lambda *a: checks.append(a) or capable(*a))
    loads = []
    load_motion = run_module.load_motion
    monkeypatch.setattr(run_module, "load_motion", lambda *a, **k: loads.append(a) or load_motion(*a, **k))

    run_case(other)  # another model (supply pressure): checked and loaded afresh
    assert len(checks) == 1 and len(loads) == 1
    warm = run_case(first)  # the first model again: kept, nothing read or checked again
    assert len(checks) == 1 and len(loads) == 1
    assert table_rows(warm) == table_rows(fresh)
    run_case(first_again)  # a repeat (another seed) on the same model: kept as well
    assert len(checks) == 1 and len(loads) == 1
    motion = Path(first.target.path)
    motion.write_text(SHORT.replace("duration_s = 0.3", "duration_s = 0.4"))  # an edited file is read again
    longer = run_case(first)
    assert len(checks) == 2 and len(loads) == 2
    assert longer[0]["simulated_time_s"] > fresh[0]["simulated_time_s"]


def test_a_case_model_is_the_freshly_compiled_one_after_other_cases_ran(tmp_path: Path, cold: None) -> None:
    import mujoco

    from pneumarm.experiment.assignments import parse_assignments
    from pneumarm.model.loader import load_model

    def saved(model: Any) -> bytes:
        buffer = np.zeros(mujoco.mj_sizeModel(model.model), dtype=np.uint8)
        mujoco.mj_saveModel(model.model, None, buffer)
        return buffer.tobytes()

    first, _, other = cases(tmp_path)
    compiled = parse_assignments(list(first.assignments), load_model("mm2_arm"))[0]
    run_case(other)
    run_case(first)
    reused = prepare(first).model
    assert saved(reused) == saved(compiled)
    assert reused.parameters == compiled.parameters
