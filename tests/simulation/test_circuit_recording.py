"""The recording of a valve circuit beyond the paper's: chamber 2's pressure and every valve of a joint.

docs/run-format.md, "Columns": only a joint whose circuit needs them gets circuit columns, so a
paper-circuit recording (and its file) is what it was.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pneumarm.actuator.parameters import Circuit
from pneumarm.control.protocol import Measurement, Plant, Reference
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.physics.pwm import valve_is_open
from pneumarm.simulation.recording import (
    METADATA_KEY,
    SIGNALS,
    Recording,
    circuit_signals,
    column_names,
    timeseries_metadata,
)
from pneumarm.simulation.simulator import Simulator

PAPER_SIGNALS = ("command", "position", "velocity", "pressure", "duty", "valve", "air_mass", "supply")


class HeldCommands:
    """Open loop: seeded random valve commands in each circuit's range, each held for ``hold`` control periods."""

    name = "held_commands"
    valve_commands = True

    def __init__(self, seed: int = 0, hold: int = 7) -> None:
        self.seed, self.hold = seed, hold
        self.issued: list[np.ndarray] = []

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.low = 0.0 if plant.circuit(0) in ("paper", "two_3way") else -1.0
        self.current = np.zeros((len(plant.joints), 2))
        self.calls = 0
        self.issued = []

    def compute(self, time: float, reference: Reference, measurement: Measurement, command: np.ndarray) -> None:
        if self.calls % self.hold == 0:
            self.current = self.rng.uniform(self.low, 1.0, command.shape)
            self.current[np.abs(self.current) < 0.15] = 0.0  # some periods with the valves at rest
        self.calls += 1
        command[:] = self.current
        self.issued.append(command.copy())


class HalfDuty:
    """Open loop on the paper's circuit: a duty of 0.5 on every valve."""

    name = "half_duty"

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        pass

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        duty[:] = 0.5


def single_axis(kind: str) -> PneumaticModel:
    model = load_model("single_axis")
    params = model.parameters["extend"]
    return model.with_parameters(extend=dataclasses.replace(params, circuit=Circuit(kind=kind)))


def record(kind: str, duration: float = 0.4, **run: object) -> tuple[Simulator, HeldCommands, Recording]:
    controller = HeldCommands()
    with Simulator(single_axis(kind), controller) as sim:
        rec = sim.run(duration, **run)  # type: ignore[arg-type]
    return sim, controller, rec


def test_column_names_of_the_paper_circuit_are_the_signals() -> None:
    """A paper-circuit time series has exactly today's columns and metadata (no circuit entry)."""
    assert SIGNALS == PAPER_SIGNALS
    expected = ["time"] + [f"{j}.{s}" for s in PAPER_SIGNALS for j in ("a", "b")] + ["qpos[0]", "qpos[1]"]
    assert column_names(("a", "b"), 2) == expected
    assert column_names(("a", "b"), 2, {"a": "paper", "b": "paper"}) == expected
    assert "circuits" not in timeseries_metadata(("a", "b"), 2, {"a": "paper"})
    assert circuit_signals("paper") == ()


def test_a_paper_run_file_holds_only_the_paper_columns(tmp_path: Path) -> None:
    """Streamed and in-memory recordings of the paper's circuit: no circuit column, no circuit metadata."""
    model = load_model("single_axis")
    with Simulator(model, HalfDuty()) as sim:
        rec = sim.run(0.05, record_to=tmp_path / "paper.parquet")
    schema = pq.ParquetFile(tmp_path / "paper.parquet").schema_arrow
    assert schema.names == ["time", *(f"extend.{s}" for s in PAPER_SIGNALS), "qpos[0]"]
    meta = json.loads(schema.metadata[METADATA_KEY])
    assert list(meta) == ["format", "version", "joints", "signals", "units", "nq", "model", "control_period_s",
                          "record_period_s"]
    assert rec.circuits == {} and rec.extra_names == ()
    assert Recording.open(tmp_path / "paper.parquet").extra_names == ()


@pytest.mark.parametrize("kind", ["two_3way", "closed_center_53", "four_22", "proportional_53"])
def test_every_circuit_records_chamber_2_and_each_valve(kind: str) -> None:
    sim, _, rec = record(kind, 0.05)
    assert rec.circuits == {"extend": kind}
    assert rec.extra_names == tuple(f"extend.{s}" for s in circuit_signals(kind))
    assert rec.circuit_signals("extend")[0] == "pressure2"
    p2 = rec.signal("pressure2", "extend")
    assert p2.shape == (rec.size,)
    # The first sample is the state at reset: chamber 2 at its initial pressure (the regulated one).
    assert p2[0] == sim.pneumatic.parameters["extend"].regulated_pressure
    assert np.all(np.isfinite(p2)) and np.ptp(p2) > 0.0  # chamber 2 is a state: it moves
    with pytest.raises(ParameterError, match="pressure2"):
        rec.signal("pressure2")  # a circuit signal names its joint
    with pytest.raises(ParameterError, match="valve_spool"):
        rec.signal("valve_spool", "extend") if kind != "closed_center_53" else rec.signal("valve_servo", "extend")


def _ports(rec: Recording, signal: str, period: float, rest: float) -> np.ndarray:
    """Each sample's port of one chamber from the command its valve saw (+1 supply, 0 closed, -1 exhaust).

    The valve latches the controller's command at its carrier starts (``pwm_sampling = "latched"``):
    ``duty`` and ``duty2`` record what it saw.
    """
    commands = rec.signal(signal, "extend")
    times = rec.times
    return np.array([np.sign(u) if valve_is_open(t, abs(u), period) else rest for t, u in zip(times, commands)])


def test_closed_center_spool_is_the_signed_port_of_chamber_1() -> None:
    sim, controller, rec = record("closed_center_53")
    period = sim.pneumatic.parameters["extend"].pwm_period
    spool = rec.signal("valve_spool", "extend")
    np.testing.assert_array_equal(spool, _ports(rec, "duty", period, 0.0))
    assert set(np.unique(spool)) == {-1.0, 0.0, 1.0}
    np.testing.assert_array_equal(rec.signal("valve", "extend"), (spool > 0).astype(float))
    # What the spool saw is what the controller issued at the last carrier start.
    issued, seen = np.array(controller.issued)[: rec.size, 0, 0], rec.signal("duty", "extend")
    starts = np.isclose(rec.times / period, np.round(rec.times / period), rtol=0.0, atol=1e-6)
    assert starts.sum() >= 10
    np.testing.assert_array_equal(seen[starts], issued[starts])
    assert set(seen) <= set(issued)


def test_four_22_fill_and_vent_valves_of_each_chamber() -> None:
    sim, controller, rec = record("four_22")
    period = sim.pneumatic.parameters["extend"].pwm_period
    issued = np.array(controller.issued)[: rec.size, 0]
    assert set(rec.signal("duty2", "extend")) <= set(issued[:, 1])
    assert not np.array_equal(rec.signal("duty2", "extend"), -rec.signal("duty", "extend"))  # its own command
    for chamber, signal in (("chamber1", "duty"), ("chamber2", "duty2")):
        fill, vent = rec.signal(f"valve_{chamber}_fill", "extend"), rec.signal(f"valve_{chamber}_vent", "extend")
        port = _ports(rec, signal, period, 0.0)
        np.testing.assert_array_equal(fill, (port > 0).astype(float))
        np.testing.assert_array_equal(vent, (port < 0).astype(float))
        assert not np.any((fill > 0) & (vent > 0))  # never both: that would short the supply to exhaust
        assert fill.any() and vent.any() and np.any((fill == 0) & (vent == 0))


def test_two_3way_valves_are_supply_or_exhaust() -> None:
    sim, controller, rec = record("two_3way")
    period = sim.pneumatic.parameters["extend"].pwm_period
    for chamber, signal in (("chamber1", "duty"), ("chamber2", "duty2")):
        state = rec.signal(f"valve_{chamber}", "extend")
        np.testing.assert_array_equal(state, (_ports(rec, signal, period, -1.0) > 0).astype(float))
        assert state.any() and not state.all()
    np.testing.assert_array_equal(rec.signal("valve", "extend"), rec.signal("valve_chamber1", "extend"))


def test_proportional_spool_position_follows_its_command() -> None:
    """x lags u with the spool's first-order bandwidth: after a command is held long, x is close to it."""
    controller = HeldCommands(hold=80)  # 80 ms >> 1 / (2 pi 100 Hz)
    with Simulator(single_axis("proportional_53"), controller) as sim:
        rec = sim.run(0.4)
    x = rec.signal("valve_servo", "extend")
    u = np.array(controller.issued)[: rec.size, 0, 0]
    assert x[0] == 0.0 and np.all(np.abs(x) <= 1.0)
    settled = (np.arange(rec.size) % 80) == 79  # the last sample of each held command
    np.testing.assert_allclose(x[settled], u[settled], atol=1e-3)


@pytest.mark.parametrize("kind", ["closed_center_53", "four_22"])
def test_circuit_columns_round_trip_through_the_file(kind: str, tmp_path: Path) -> None:
    """Streamed to Parquet, read back, thinned and taken: the circuit columns stay with their samples."""
    _, _, memory = record(kind, 0.1)
    _, _, streamed = record(kind, 0.1, record_to=tmp_path / "run.parquet")
    opened = Recording.open(tmp_path / "run.parquet")
    meta = json.loads(pq.ParquetFile(tmp_path / "run.parquet").schema_arrow.metadata[METADATA_KEY])
    assert meta["circuits"] == {"extend": kind}
    assert meta["circuit_units"] == {name: "Pa" if name == "pressure2" else "1" for name in circuit_signals(kind)}
    assert opened.circuits == {"extend": kind} and opened.extra_names == memory.extra_names
    for name in memory.circuit_signals("extend"):
        np.testing.assert_array_equal(opened.signal(name, "extend"), memory.signal(name, "extend"))
        np.testing.assert_array_equal(opened.thinned(20).signal(name, "extend"),
                                      memory.thinned(20).signal(name, "extend"))
    np.testing.assert_array_equal(opened.take(np.array([3, 50])).qpos, memory.qpos[[3, 50]])
    memory.write(tmp_path / "written.parquet")
    again = Recording.open(tmp_path / "written.parquet")
    np.testing.assert_array_equal(again.columns()["extend.pressure2"], memory.signal("pressure2", "extend"))
    blocks = dict(opened.blocks(["extend.pressure2"]))
    np.testing.assert_array_equal(blocks[0]["extend.pressure2"], memory.signal("pressure2", "extend"))


def test_valve_states_now_are_those_a_sample_records() -> None:
    """Simulator.valve_states (the live viewer's lamps) gives what the next sample's valve columns hold.

    Unless a carrier start latches a new command in between: then the sample shows the new one.
    """
    with Simulator(load_model("single_axis"), HalfDuty()) as sim:
        assert sim.valve_states() == {}
    with Simulator(single_axis("four_22"), HeldCommands(seed=3)) as sim:
        sim.run(0.001)
        compared, seen = 0, set()
        for _ in range(60):
            now, seeing = sim.valve_states()["extend"], sim.valve_duty.copy()
            sample = sim.run(0.001)
            seen.add(tuple(sorted(now.items())))
            if sample.signal("duty", "extend")[0] == seeing[0] and sample.signal("duty2", "extend")[0] == seeing[1]:
                compared += 1
                assert now == {valve: sample.signal(f"valve_{valve}", "extend")[0] for valve in now}
    assert set(now) == {"chamber1_fill", "chamber1_vent", "chamber2_fill", "chamber2_vent"}
    assert compared >= 30 and len(seen) > 1
