"""Shared fixtures: models are compiled fresh per test that changes them; every draw is seeded."""

from __future__ import annotations

import dataclasses
import re
import signal
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from pneumarm.actuator.parameters import ActuatorParameters, OrificeValve
from pneumarm.model.loader import PneumaticModel, load_model

# pneumarm's pytest tools; installed, the pytest11 entry point registers them under this same
# name (and pytest then skips this line), from a source checkout this line does.
pytest_plugins = ["pneumarm.testing"]

# The open-loop test controllers (ConstantDuty, ...) live in tests/actuator/test_bridge.py and
# other stages import them: make that folder importable whichever tests are selected.
sys.path.insert(0, str(Path(__file__).resolve().parent / "actuator"))


# A shell without job control starts background commands (`cmd &`, `nohup ... &`) with SIGINT
# ignored, and exec'd children inherit that: the tests that interrupt a child process with SIGINT
# (Ctrl-C) would then wait for it forever. A handler here is reset to the default in every child.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_report_header() -> str:
    """The releases under test, first in the log (CI tests two sets: the newest and the lower bounds)."""
    project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]
    names = [re.split(r"[<>=!~;\[ ]", d, maxsplit=1)[0]
             for d in project["dependencies"] + project["optional-dependencies"]["test"]]
    found = []
    for name in names:
        try:
            found.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            found.append(f"{name} (not installed)")
    return "dependencies: " + ", ".join(found)


@pytest.fixture
def single_axis() -> PneumaticModel:
    return load_model("single_axis")


@pytest.fixture(scope="session")
def extend_parameters() -> ActuatorParameters:
    return load_model("single_axis").parameters["extend"]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def blocked(params: ActuatorParameters) -> ActuatorParameters:
    """The same actuator with both valve ports plugged."""
    valve = dataclasses.replace(params.valve, fill_area=0.0, exhaust_area=0.0)
    assert isinstance(valve, OrificeValve)
    return dataclasses.replace(params, valve=valve)
