"""Controllers from anywhere: a user's package installed with pip adds one to run, list and sweep."""

from __future__ import annotations

import base64
import hashlib
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from pneumarm.control.registry import (
    available_controllers,
    make_configured_controller,
    make_controller,
    resolve_controller,
)
from pneumarm.errors import ParameterError
from pneumarm.model.loader import load_model

CONTROLLER = '''
"""A proportional valve controller: duty = 1/2 + gain (x_d - x), clipped to [0, 1]."""

import numpy as np


class ProportionalDuty:
    name = "proportional_duty"

    def __init__(self, *, gain: float = 40.0) -> None:
        if not gain > 0:
            raise ValueError(f"ProportionalDuty.gain = {gain!r}: must be > 0")
        self.gain = gain

    def reset(self, plant, measurement, reference, hold_preset):
        self.gear = np.asarray(plant.gears, dtype=float)

    def compute(self, time, reference, measurement, duty):
        np.clip(0.5 + self.gain * self.gear * (reference.position - measurement.position), 0.0, 1.0, out=duty)
'''
ENTRY_POINTS = "[pneumarm.controllers]\nproportional_duty = userctl.proportional:ProportionalDuty\n"


def _build_wheel(folder: Path, package: str = "userctl", entry_points: str = ENTRY_POINTS) -> Path:
    """A wheel of ``package`` declaring controller entry points (no build backend needed)."""
    info = f"{package}-0.1.dist-info"
    files = {
        f"{package}/__init__.py": "",
        f"{package}/proportional.py": CONTROLLER,
        f"{info}/METADATA": f"Metadata-Version: 2.1\nName: {package}\nVersion: 0.1\n",
        f"{info}/WHEEL": "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        f"{info}/entry_points.txt": entry_points,
    }
    record = []
    for name, text in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()
        record.append(f"{name},sha256={digest},{len(text.encode())}")
    record.append(f"{info}/RECORD,,")
    wheel = folder / f"{package}-0.1-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as archive:
        for name, text in files.items():
            archive.writestr(name, text)
        archive.writestr(f"{info}/RECORD", "\n".join(record) + "\n")
    return wheel


@pytest.fixture(scope="module")
def user_package(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Install the package with pip into its own folder; return the environment that sees it."""
    root = tmp_path_factory.mktemp("userctl")
    target = root / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", "--target",
                    str(target), str(_build_wheel(root))], check=True, capture_output=True)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(target), *filter(None, [env.get("PYTHONPATH")])])
    return env


def pneumarm(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", "import sys; from pneumarm.cli import main; sys.exit(main())", *args],
                          env=env, capture_output=True, text=True, timeout=300)


def test_shipped_controllers_are_entry_points() -> None:
    names = available_controllers()
    assert names["pwm_cascade"] == "pneumarm_controllers.pwm_cascade:PwmCascadeController"
    assert names["on_off"] == "pneumarm_controllers.on_off:OnOffController"
    from pneumarm_controllers import CONTROLLERS

    for name, cls in CONTROLLERS.items():
        assert resolve_controller(name) is cls


def test_import_path_and_option_checks() -> None:
    cls = resolve_controller("pneumarm_controllers.on_off:OnOffController")
    assert cls.name == "on_off"
    model = load_model("single_axis")
    made = make_configured_controller("on_off", {"dead_band": 1e-3}, dict(model.cascades), dict(model.cascades))
    assert made.dead_band == 1e-3
    with pytest.raises(ParameterError, match=r"option 'dead_bnd': must be one of \['velocity_lead', 'dead_band'\]"):
        make_configured_controller("on_off", {"dead_bnd": 1e-3}, {}, {})
    with pytest.raises(ParameterError, match="must be one of .*pwm_cascade"):
        resolve_controller("pwm_cascad")
    with pytest.raises(ParameterError, match="cannot import module 'no_such_package.mod'"):
        resolve_controller("no_such_package.mod:Thing")
    with pytest.raises(ParameterError, match="has no attribute 'Nope'"):
        resolve_controller("pneumarm_controllers.on_off:Nope")
    with pytest.raises(ParameterError, match=r"must be a class with reset\(\) and compute\(\)"):
        resolve_controller("pneumarm.control.gains:hold_duty")
    changed = {"extend": dataclasses_replace(model.cascades["extend"])}
    with pytest.raises(ParameterError, match="takes no per-joint settings"):
        make_configured_controller("on_off", {}, changed, dict(model.cascades))


def dataclasses_replace(settings):  # type: ignore[no-untyped-def]
    import dataclasses

    return dataclasses.replace(settings, natural_frequency=settings.natural_frequency + 1.0)


def test_installed_package_adds_a_controller_to_list_and_run(user_package: dict[str, str], tmp_path: Path) -> None:
    listed = pneumarm(user_package, "list")
    assert listed.returncode == 0, listed.stderr
    assert "proportional_duty" in listed.stdout
    run = pneumarm(user_package, "run", "step_25mm", "--controller", "proportional_duty", "--controller-option",
                   "gain=60", "--out", str(tmp_path / "run"))
    assert run.returncode == 0, run.stderr
    assert "with proportional_duty" in run.stdout
    assert (tmp_path / "run" / "summary.json").is_file()
    bad = pneumarm(user_package, "run", "step_25mm", "--controller", "proportional_duty", "--controller-option",
                   "gian=60", "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2
    assert "option 'gian': must be one of ['gain']" in bad.stderr


def test_installed_package_controller_in_a_sweep_by_entry_point_and_import_path(
        user_package: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    result = pneumarm(user_package, "sweep", "step:end:0.01", "--controller",
                      "proportional_duty,userctl.proportional:ProportionalDuty,pwm_cascade",
                      "--controller-option", "gain=60", "--grid", "extend.supply_pressure=3.5e5,4.5e5",
                      "--workers", "2", "--out", str(out), "--no-plots")
    # gain is not an option of the PWM cascade: refused before any case runs.
    assert result.returncode == 2, result.stderr
    assert "option 'gain'" in result.stderr
    assert not (out / "cases").exists()
    result = pneumarm(user_package, "sweep", "step:end:0.01", "--controller",
                      "proportional_duty,userctl.proportional:ProportionalDuty", "--controller-option", "gain=60",
                      "--grid", "extend.supply_pressure=3.5e5,4.5e5", "--workers", "2", "--out", str(out),
                      "--no-plots")
    assert result.returncode == 0, result.stderr
    import pandas as pd

    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 4
    assert set(table["status"]) == {"ok"}
    assert set(table["controller"]) == {"proportional_duty", "userctl.proportional:ProportionalDuty"}
    # The same class by either name gives the same results.
    by_name = table.set_index(["controller", "extend.supply_pressure"])["moved_m"]
    for pressure in (3.5e5, 4.5e5):
        assert by_name[("proportional_duty", pressure)] == by_name[("userctl.proportional:ProportionalDuty", pressure)]
    assert (table["moved_m"] > 0.005).all()  # the proportional valve law does move the load towards the step


def test_two_packages_claiming_one_name_is_an_error(user_package: dict[str, str], tmp_path: Path) -> None:
    wheel = _build_wheel(tmp_path, "otherctl", "[pneumarm.controllers]\nproportional_duty = otherctl.proportional:X\n")
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", "--target",
                    str(target), str(wheel)], check=True, capture_output=True)
    env = dict(user_package, PYTHONPATH=os.pathsep.join([str(target), user_package["PYTHONPATH"]]))
    listed = pneumarm(env, "list")
    assert listed.returncode == 2
    assert "'proportional_duty' is registered twice" in listed.stderr


def test_a_controller_option_with_commas_is_a_list() -> None:
    from pneumarm.experiment.assignments import parse_options

    assert parse_options(["load_compensation=lift,extend", "gain=60", "mode=fast"]) == {
        "load_compensation": ["lift", "extend"], "gain": 60, "mode": "fast"}
    controller = make_controller("pwm_cascade", **parse_options(["load_compensation=lift,extend"]))
    assert controller.load_compensation == ("lift", "extend")  # type: ignore[attr-defined]
