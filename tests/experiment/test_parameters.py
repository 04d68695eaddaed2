"""Every parameter of a model by its path: listed, settable, refused out of range, suggested when misspelt."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import pytest

from pneumarm.actuator.activation import GAIN_VALVE_FIRST, VALVE_SLOTS
from pneumarm.actuator.parameter_paths import REQUIRED, field_paths, replace_paths
from pneumarm.actuator.parameters import Iso6358Valve, OrificeValve
from pneumarm.cli import main
from pneumarm.errors import ParameterError
from pneumarm.experiment.assignments import parse_assignments
from pneumarm.experiment.parameters import Parameter, parameters
from pneumarm.experiment.run import RunSettings
from pneumarm.model.loader import PneumaticModel, available_models, load_model

MODELS = {name: load_model(name) for name in available_models()}


def _registry(model: PneumaticModel, result: tuple[Any, ...]) -> dict[str, Parameter]:
    changed, run, cascades, options = result
    return parameters(changed, run=run, cascades=cascades, options=options)


def _candidates(p: Parameter, model: PneumaticModel) -> list[str]:
    """Valid values different from the current one, as --set texts, most likely first."""
    value = p.value
    if p.field == "circuit.reference_position" and value is None and p.joint in model.chamber2_parameters:
        return [repr(model.chamber2_parameters[str(p.joint)].reference_position)]  # the far end, given
    if value is None and (p.unit == "Pa" or p.field.endswith("pressure")):  # chamber 2 at reset, a mean
        return ["3e5"]
    if p.kind == "bool" or (p.section == "option" and value is None):
        return ["false" if value else "true"]
    if p.kind == "str":
        choices = [c.strip("'") for c in p.allowed.removeprefix("one of ").split(", ")]
        return [c for c in choices if c != value]
    if p.kind == "int":
        return [str(value + 1)]
    if p.kind.startswith("tuple"):
        return [",".join(repr(x * 0.95) for x in value)]
    if value is None:  # an optional run setting
        return ["0.002", "5e-05"]
    return [repr(x) for x in (value * 1.05, value * 0.95, value + 1e-3, value - 1e-3) if x != value]


def _out_of_range(p: Parameter) -> str:
    if p.kind == "str":
        return "bogus"
    if p.kind == "bool" or p.section == "option":
        return "maybe"
    if p.kind.startswith("tuple"):
        return "2,0.1"  # Ca above 1
    if p.high is not None:
        return repr(p.high + abs(p.high) + 1.0)
    if p.low is not None:
        return repr(p.low - abs(p.low) - 1.0) if p.kind != "int" else "-1"
    return "nan"  # any finite number is allowed


def _same(a: Any, b: Any) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, tuple):
        return all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return math.isclose(a, b, rel_tol=1e-12)
    return bool(a == b)


def _keys(names: list[str]) -> list[tuple[str, str]]:
    return [(name, key) for name in names for key in parameters(MODELS[name])]


ALL_KEYS = _keys(sorted(MODELS))


def test_every_file_key_is_listed() -> None:
    """Each key of pneumatics.toml (valve and other sub-tables included) is a key, by its path in the file.

    A variant's file is read merged over its base's, as the model loads it.
    """
    from pneumarm.model.folder import model_document

    def paths(prefix: str, table: dict[str, object]) -> set[str]:
        return {p for k, x in table.items() if k != "model"
                for p in (paths(f"{prefix}.{k}", x) if isinstance(x, dict) else {f"{prefix}.{k}"})}

    for name, model in MODELS.items():
        document = model_document(model.folder)
        expected = {p for joint, actuator in document["actuators"].items() for p in paths(joint, actuator)}
        expected |= {f"controller.{joint}.{k}" for joint, table in document.get("controllers", {}).items()
                     for k in table}
        keys = set(parameters(model))
        assert expected <= keys, (name, sorted(expected - keys))
        assert {"extend.valve.fill_discharge.0", "extend.valve.fill_discharge.1", "sensors.seed", "timestep",
                "pwm_sampling", "controller.friction_feedforward"} <= keys


# Keys that act only together with another setting, so a change of one alone is refused: the
# friction table's extra terms act with law = "stribeck" (Friction refuses them under "tanh").
COMPANIONS = {field: "friction.law=stribeck" for field in
              ("friction.viscous", "friction.pressure_coefficient", "friction.regulated_pressure_coefficient")}
# The proportional spool's overlap and leakage act with circuit.kind = "proportional_53".
COMPANIONS.update({field: "circuit.kind=proportional_53" for field in ("circuit.overlap", "circuit.leakage")})
# On a circuit with a chamber-2 state (mm2_arm_hold's closed centres) these are refused: the
# friction's regulated-pressure term reads a regulated chamber 2, valve dynamics and tubes are
# modelled on the paper's 3-way valve (ActuatorParameters' checks).
PAPER_ONLY = ("friction.regulated_pressure_coefficient", "tube.length", "valve_dynamics.")


@pytest.mark.parametrize(("name", "key"), ALL_KEYS, ids=[f"{n}:{k}" for n, k in ALL_KEYS])
def test_every_key_is_settable_and_reads_back(name: str, key: str) -> None:
    model = MODELS[name]
    p = parameters(model)[key]
    assert p.unit and p.description and p.allowed, p
    if key.endswith(".thermal_model"):
        # The energy model needs actdim 4 in the MJCF; the shipped MJCFs declare the polytropic 3.
        with pytest.raises(ParameterError, match=r"actdim = 3: must be 4 for thermal_model 'energy'"):
            parse_assignments([f"{key}=energy"], model)
        return
    errors = []
    companion = [f"{p.joint}.{COMPANIONS[p.field]}"] if p.field in COMPANIONS else []
    if p.section == "actuator" and model.parameters[str(p.joint)].circuit.two_pressures and (
            p.field in PAPER_ONLY or p.field.startswith(PAPER_ONLY[-1])):
        companion.append(f"{p.joint}.circuit.kind=paper")
    for text in _candidates(p, model):
        try:
            result = parse_assignments([*companion, f"{key}={text}"], model)
        except ParameterError as error:
            errors.append(str(error))
            continue
        after = _registry(model, result)[key]
        assert not _same(after.value, p.value), (key, text)
        if p.kind == "str":
            assert after.value == text
        elif p.kind == "bool" or (p.section == "option" and text in ("true", "false")):
            assert after.value is (text == "true")
        elif p.section == "option":  # a number (the hold controller's bands)
            assert _same(after.value, float(text))
        elif p.kind.startswith("tuple"):
            assert _same(after.value, tuple(float(x) for x in text.split(",")))
        else:
            assert _same(after.value, float(text)) if p.kind == "float" else after.value == int(text)
        changed = result[0]
        if p.section == "actuator" and p.field.startswith("valve."):  # and the compiled model holds it
            aid = changed.actuator_ids[changed.joints.index(p.joint)]
            slots = changed.model.actuator_gainprm[aid, GAIN_VALVE_FIRST:GAIN_VALVE_FIRST + VALVE_SLOTS]
            np.testing.assert_array_equal(slots, changed.parameters[p.joint].valve.packed())
        if p.section == "scene":
            body = changed.model.body(str(p.joint)).id
            assert changed.model.body_mass[body] == float(text)
        return
    pytest.fail(f"{key}: no candidate value accepted: {errors}")


@pytest.mark.parametrize(("name", "key"), ALL_KEYS, ids=[f"{n}:{k}" for n, k in ALL_KEYS])
def test_every_key_refuses_a_value_out_of_range(name: str, key: str) -> None:
    p = parameters(MODELS[name])[key]
    text = _out_of_range(p)
    with pytest.raises(ParameterError) as caught:
        parse_assignments([f"{key}={text}"], MODELS[name])
    message = str(caught.value)
    assert "\n" not in message and len(message) < 400, message
    last = p.field.rsplit(".", 1)[-1] if not p.field.rsplit(".", 1)[-1].isdigit() else p.field.split(".")[-2]
    assert last in message or key in message, message


def test_a_pair_is_set_whole_or_by_element(single_axis: PneumaticModel) -> None:
    model, *_ = parse_assignments(["extend.valve.fill_discharge=0.6,0.01", "extend.valve.exhaust_discharge.1=0.1"],
                                  single_axis)
    assert model.parameters["extend"].valve.fill_discharge == (0.6, 0.01)
    assert model.parameters["extend"].valve.exhaust_discharge == (0.231, 0.1)
    with pytest.raises(ParameterError, match=r"must be 2 numbers separated by commas"):
        parse_assignments(["extend.valve.fill_discharge=0.6"], single_axis)
    with pytest.raises(ParameterError, match=r"fill_discharge\[1\] = 0.7: must be in \[0, fill_discharge\[0\]\] = "
                                             r"\[0, 0.503\]"):
        parse_assignments(["extend.valve.fill_discharge.1=0.7"], single_axis)


def test_keys_of_one_joint_apply_together(single_axis: PneumaticModel) -> None:
    """A lower supply and a lower regulated pressure in one go: no invalid state in between."""
    model, *_ = parse_assignments(["extend.supply_pressure=2e5", "extend.regulated_pressure=1.5e5"], single_axis)
    assert (model.parameters["extend"].supply_pressure, model.parameters["extend"].regulated_pressure) == (2e5, 1.5e5)


def test_iso6358_valve_keys(single_axis: PneumaticModel) -> None:
    valve = Iso6358Valve(fill_conductance=1.2e-8, fill_critical_ratio=0.3, exhaust_conductance=2.4e-8,
                         exhaust_critical_ratio=0.35)
    iso = single_axis.with_parameters(extend=dataclasses.replace(single_axis.parameters["extend"], valve=valve))
    keys = parameters(iso)
    assert not any(k.startswith("extend.valve.fill_area") for k in keys)
    assert keys["extend.valve.fill_conductance"].unit == "m^3/(s Pa)"
    assert keys["extend.valve.fill_critical_ratio"].allowed == "in [0, 1)"
    model, *_ = parse_assignments(["extend.valve.fill_conductance=1.5e-8", "extend.valve.exhaust_critical_ratio=0.4"],
                                  iso)
    assert model.parameters["extend"].valve == dataclasses.replace(valve, fill_conductance=1.5e-8,
                                                                   exhaust_critical_ratio=0.4)
    with pytest.raises(ParameterError, match=r"Iso6358Valve.fill_critical_ratio = 1.0: must be in \[0, 1\)"):
        parse_assignments(["extend.valve.fill_critical_ratio=1"], iso)
    with pytest.raises(ParameterError, match="did you mean extend.valve.fill_conductance"):
        parse_assignments(["extend.valve.fill_area=2e-6"], iso)


@dataclass(frozen=True, kw_only=True)
class LeakyValve(OrificeValve):
    """A valve model defined outside the package, with a field that declares no unit or range (test only)."""

    kind: ClassVar[str] = "test_leaky_parameters"
    mass_flows = staticmethod(OrificeValve.mass_flows)

    leak_area: float = 0.0


def test_a_valve_model_defined_elsewhere_has_its_keys(single_axis: PneumaticModel) -> None:
    base = single_axis.parameters["extend"].valve
    leaky = LeakyValve(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base)})
    model = single_axis.with_parameters(extend=dataclasses.replace(single_axis.parameters["extend"], valve=leaky))
    keys = parameters(model)
    assert (keys["extend.valve.leak_area"].unit, keys["extend.valve.leak_area"].allowed) == ("?", "?")
    assert keys["extend.valve.fill_area"].unit == "m^2"  # inherited, declared
    changed, *_ = parse_assignments(["extend.valve.leak_area=1e-8"], model)
    assert changed.parameters["extend"].valve == dataclasses.replace(leaky, leak_area=1e-8)


def test_paths_walk_any_nested_dataclass() -> None:
    @dataclass(frozen=True, kw_only=True)
    class Inner:
        gain: float = field(default=2.0)
        pair: tuple[float, float] = (1.0, 2.0)

    @dataclass(frozen=True, kw_only=True)
    class Outer:
        size: float
        inner: Inner = field(default_factory=Inner)

    found = {f.path: f for f in field_paths(Outer(size=3.0))}
    assert list(found) == ["size", "inner.gain", "inner.pair", "inner.pair.0", "inner.pair.1"]
    assert found["size"].default == REQUIRED and found["inner.pair.1"].default == 2.0
    assert replace_paths(Outer(size=3.0), {"inner.gain": 5.0, "inner.pair.1": 7.0, "size": 1.0}) == Outer(
        size=1.0, inner=Inner(gain=5.0, pair=(1.0, 7.0)))


@pytest.mark.parametrize(("key", "nearest"), [
    ("extend.fill_area", "extend.valve.fill_area"),
    ("fill_area", "extend.valve.fill_area"),
    ("extend.valve.fill_aera", "extend.valve.fill_area"),
    ("controller.extend.natural_frequncy", "controller.extend.natural_frequency"),
    ("extend.suply_pressure", "extend.supply_pressure"),
])
def test_unknown_keys_suggest_the_nearest(single_axis: PneumaticModel, key: str, nearest: str) -> None:
    with pytest.raises(ParameterError) as caught:
        parse_assignments([f"{key}=1"], single_axis)
    message = str(caught.value)
    assert f"did you mean {nearest}" in message, message
    assert "pneumarm list --parameters single_axis" in message
    assert len(message) < 300, message  # the nearest names, not every key


def test_the_valve_model_is_chosen_in_the_file(single_axis: PneumaticModel) -> None:
    with pytest.raises(ParameterError, match=r"valve model is chosen in pneumatics.toml \(\[actuators.extend.valve\]"):
        parse_assignments(["extend.valve.model=iso6358"], single_axis)


def test_declared_ranges_are_what_the_validators_enforce() -> None:
    """The listed range of every numeric key of the shipped models admits its value and refuses beyond its bounds."""
    for model in MODELS.values():
        for p in parameters(model).values():
            if p.kind != "float" or p.section == "scene" or p.value is None:
                continue
            if p.low is not None:
                assert p.value >= p.low, p
            if p.high is not None:
                assert p.value <= p.high, p


def test_run_settings_validate_their_declared_ranges() -> None:
    with pytest.raises(ParameterError, match=r"RunSettings.control_period = -0.001: must be > 0"):
        RunSettings(control_period=-1e-3)
    with pytest.raises(ParameterError, match=r"RunSettings.integrator = 'rk5': must be one of 'euler', 'rk4'"):
        RunSettings(integrator="rk5")


def test_cli_lists_every_key(capsys: pytest.CaptureFixture[str]) -> None:
    for name, model in MODELS.items():
        assert main(["list", "--parameters", name]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert lines[0].split() == ["key", "unit", "value", "default", "allowed", "description"]
        assert [line.split()[0] for line in lines[1:]] == list(parameters(model))
        column = lines[0].index("unit")
        assert all(line[column - 2:column] == "  " for line in lines[1:])  # aligned


def test_cli_lists_json_with_overrides(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list", "--parameters", "single_axis", "--json", "--set", "extend.valve.fill_area=2.2e-6",
                 "--set", "controller.extend.natural_frequency=20", "--set", "settle_time=0.5"]) == 0
    listed = {entry["key"]: entry for entry in json.loads(capsys.readouterr().out)}
    assert list(listed) == list(parameters(MODELS["single_axis"]))
    assert listed["extend.valve.fill_area"] == {
        "key": "extend.valve.fill_area", "unit": "m^2", "value": 2.2e-6, "default": "required", "allowed": ">= 0",
        "low": 0.0, "high": None, "description": "supply -> chamber orifice area Av1 (0: plugged)", "type": "float"}
    assert listed["controller.extend.natural_frequency"]["value"] == 20.0
    assert listed["controller.extend.natural_frequency"]["default"] == 15.0
    assert listed["settle_time"]["value"] == 0.5
    assert listed["extend.valve.fill_discharge"]["value"] == [0.503, 0.001]
    assert listed["extend.regulated_pressure"]["allowed"] == ("in [atmospheric_pressure, supply_pressure] = "
                                                              "[101300, 372000]")


def test_cli_list_refuses_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list", "--parameters", "nope"]) == 2
    assert "model = 'nope'" in capsys.readouterr().err
    assert main(["list", "--parameters", "single_axis", "--set", "extend.fill_area=1"]) == 2
    assert "did you mean extend.valve.fill_area" in capsys.readouterr().err
    assert main(["list", "--json"]) == 2
    assert "--parameters MODEL" in capsys.readouterr().err
    assert main(["list"]) == 0
    assert capsys.readouterr().out.startswith("models:")
