"""Scripted faults: supply loss, stuck valves, frozen and noisy sensors, from a motion's fault steps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pneumarm_controllers import PwmCascadeController

from pneumarm.errors import ParameterError
from pneumarm.experiment.run import RunResult, run_motion
from pneumarm.model.loader import PneumaticModel
from pneumarm.motion.script import FaultStep, MotionError, load_motion
from pneumarm.simulation.simulator import Simulator

HEADER = 'format = "pneumarm-motion"\nversion = 1\nmodel = "single_axis"\n'
TO_MID = '[[step]]\nkind = "move"\nduration_s = 1.0\ntargets = { extend_mm = 100.0 }\n'
STEP_OUT = '[[step]]\nkind = "move"\nduration_s = 0.5\ntargets = { extend_mm = 125.0 }\n'
HOLD = '[[step]]\nkind = "hold"\nduration_s = 1.0\n'
P4, PS = 101.3e3, 372.0e3


def fault(kind: str, extra: str = "", duration: str = "") -> str:
    return f'[[step]]\nkind = "fault"\njoint = "extend"\nfault = "{kind}"\n{extra}{duration}'


def run(tmp_path: Path, *steps: str) -> RunResult:
    path = tmp_path / "faulty.toml"
    path.write_text(HEADER + "".join(steps))
    return run_motion(path, None, progress=None, plots=False)


def after(result: RunResult, signal: str, t: float) -> np.ndarray:
    rec = result.recording
    return rec.signal(signal, "extend")[rec.times >= t]


def test_supply_loss_during_a_move_is_reported_and_stays_physical(tmp_path: Path) -> None:
    result = run(tmp_path, TO_MID, fault("supply_drop"), STEP_OUT, HOLD)
    [event] = result.summary["faults"]
    assert result.summary["mujoco_warnings"] == []
    assert event["fault"] == "supply_drop" and event["step"] == 2 and event["supply_pressure_Pa"] == P4
    assert event["t_s"] == pytest.approx(1.0, abs=1e-9)
    pressure, position = after(result, "pressure", 1.5), after(result, "position", 2.0)
    assert np.all(np.isfinite(result.recording.data[: result.recording.size]))
    # With the supply at atmosphere chamber 1 only exhausts: chamber 2 drives the load back to the stop.
    assert pressure.max() < P4 + 1.0e3 and pressure.min() > 0.95 * P4
    assert np.all(position < 1e-3)
    errors = event["position_errors"]["extend"]
    assert errors["final_error"] == pytest.approx(0.125, abs=1e-3) and errors["max_abs_error"] >= 0.125


def test_partial_supply_drop_then_restore_recovers(tmp_path: Path) -> None:
    result = run(tmp_path, TO_MID, fault("supply_drop", "pressure_Pa = 150e3\n"), STEP_OUT, HOLD,
                 fault("supply_restore"), HOLD)
    drop, restore = result.summary["faults"]
    assert drop["supply_pressure_Pa"] == 150e3 and restore["supply_pressure_Pa"] == PS
    assert drop["until_s"] == pytest.approx(restore["t_s"]) == pytest.approx(2.5, abs=1e-9)
    times, pressure = result.recording.times, result.recording.signal("pressure", "extend")
    # The chamber held 168 kPa: it vents back into the weaker supply, then never rises above it.
    assert pressure[(times > 2.0) & (times < 2.5)].max() < 150e3 + 1e3
    assert pressure[(times > 1.0) & (times < 2.5)].max() <= pressure[times <= 1.0][-1] + 1.0
    assert abs(drop["position_errors"]["extend"]["final_error"]) > 5e-3  # 150 kPa cannot hold 125 mm
    assert abs(restore["position_errors"]["extend"]["final_error"]) < 0.5e-3  # back within the spec band


@pytest.mark.parametrize(("kind", "duty", "pressure"), [("valve_stuck_open", 1.0, PS), ("valve_stuck_closed", 0.0, P4)])
def test_stuck_valve_ignores_the_controller(tmp_path: Path, kind: str, duty: float, pressure: float) -> None:
    result = run(tmp_path, TO_MID, fault(kind), STEP_OUT, HOLD)
    assert np.all(after(result, "duty", 1.0) == duty)
    assert np.all(after(result, "valve", 1.0) == duty)
    assert after(result, "pressure", 2.0)[-1] == pytest.approx(pressure, rel=0.01)
    end = 0.2 if duty else 0.0  # driven into one end stop or the other
    assert after(result, "position", 2.0)[-1] == pytest.approx(end, abs=1e-3)
    assert result.summary["faults"][0]["fault"] == kind


def test_freed_valve_recovers(tmp_path: Path) -> None:
    result = run(tmp_path, TO_MID, fault("valve_stuck_closed"), HOLD, fault("valve_free"), STEP_OUT, HOLD)
    stuck, freed = result.summary["faults"]
    assert stuck["position_errors"]["extend"]["max_abs_error"] > 0.09
    assert abs(freed["position_errors"]["extend"]["final_error"]) < 0.5e-3


def _measured(single_axis: PneumaticModel, faults: list[FaultStep], periods: int) -> tuple[np.ndarray, np.ndarray]:
    """True and measured positions per period of a step from 100 to 120 mm with ``faults`` at 0.1 s."""
    with Simulator(single_axis, PwmCascadeController()) as sim:
        sim.reset(positions={"extend": 0.1}, reference={"extend": 0.12})
        sim.schedule_faults([(0.1, 0, f) for f in faults])
        true, seen = [], []
        for _ in range(periods):
            sim.step()
            true.append(sim.joint_positions()[0])
            seen.append(sim.measurement.position[0])
        assert [e["fault"] for e in sim.fault_events] == [f.fault for f in faults]
    return np.array(true), np.array(seen)


def test_frozen_position_sensor_holds_its_last_sample(single_axis: PneumaticModel) -> None:
    true, seen = _measured(single_axis, [FaultStep(joint="extend", fault="sensor_freeze", sensor="position")], 600)
    frozen = seen[100:]
    assert np.all(frozen == frozen[0]) and frozen[0] == pytest.approx(seen[99], abs=1e-4)
    assert np.ptp(true[100:]) > 0.02  # the controller chases a reading that no longer moves


def test_position_noise_has_the_scripted_deviation(single_axis: PneumaticModel) -> None:
    noise = 1e-3
    true, seen = _measured(single_axis, [FaultStep(joint="extend", fault="sensor_noise", sensor="position",
                                                   noise=noise)], 1100)
    # The measurement of period k is sampled before period k's step: compare with the state it saw.
    assert np.max(np.abs(seen[1:100] - true[:99])) < 1e-12  # ideal sensors before the fault
    error = seen[101:] - true[100:-1]
    assert np.std(error) == pytest.approx(noise, rel=0.1) and abs(np.mean(error)) < 2e-4


def test_frozen_pressure_sensor_and_restore(single_axis: PneumaticModel) -> None:
    with Simulator(single_axis, PwmCascadeController()) as sim:
        sim.reset(positions={"extend": 0.1}, reference={"extend": 0.12})
        sim.schedule_faults([(0.05, 2, FaultStep(joint="extend", fault="sensor_freeze", sensor="pressure")),
                             (0.15, 3, FaultStep(joint="extend", fault="sensor_restore", sensor="pressure"))])
        readings = []
        for _ in range(250):
            sim.step()
            readings.append(sim.measurement.pressure_raw[0])
        truth = sim.chamber_pressures()[0]
    readings_a = np.array(readings)
    assert np.all(readings_a[51:150] == readings_a[50]) and np.ptp(readings_a[:50]) > 0
    assert readings_a[-1] == pytest.approx(truth, rel=0.02)


def test_reset_clears_faults(single_axis: PneumaticModel) -> None:
    with Simulator(single_axis, PwmCascadeController()) as sim:
        sim.inject_fault(FaultStep(joint="extend", fault="supply_drop", pressure=2e5))
        sim.inject_fault(FaultStep(joint="extend", fault="valve_stuck_open"))
        assert sim.model.actuator_gainprm[0, 7] == 2e5 and single_axis.model.actuator_gainprm[0, 7] == PS
        sim.reset(positions={"extend": 0.1}, pressures={"extend": 182.3e3}, hold_preset=True)
        assert sim.model.actuator_gainprm[0, 7] == PS and sim.fault_events == []
        sim.step()
        assert 0.0 < sim.duty[0] < 1.0  # the valve follows the controller's holding duty again


@pytest.mark.parametrize(("fault_step", "message"), [
    (FaultStep(joint="lift", fault="supply_drop"), r"joint = 'lift': must be a pneumatic joint"),
    (FaultStep(joint="extend", fault="supply_drop", pressure=5e5),
     r"pressure = 500000.0: must be in \[101300, 372000\]"),
    (FaultStep(joint="extend", fault="supply_drop", pressure=5e4), r"pressure = 50000.0: must be in \[101300"),
])
def test_impossible_faults_are_refused(single_axis: PneumaticModel, fault_step: FaultStep, message: str) -> None:
    with Simulator(single_axis, PwmCascadeController()) as sim:
        with pytest.raises(ParameterError, match=message):
            sim.schedule_faults([(0.1, 4, fault_step)])


@pytest.mark.parametrize(("step", "message"), [
    (fault("supply_leak"), r"step 2 \(fault\): fault = 'supply_leak': unknown fault; must be one of 'supply_drop'"),
    ('[[step]]\nkind = "fault"\nfault = "supply_drop"\n', r"step 2 \(fault\): missing key 'joint'"),
    ('[[step]]\nkind = "fault"\njoint = "elbow"\nfault = "supply_drop"\n',
     r"step 2 \(fault\): joint = 'elbow': unknown joint; must be one of 'extend'"),
    (fault("sensor_freeze"), r"step 2 \(fault\): missing key 'sensor' \(one of 'position', 'velocity', 'pressure'\)"),
    (fault("sensor_freeze", 'sensor = "force"\n'), r"sensor = 'force': must be one of 'position'"),
    (fault("sensor_noise", 'sensor = "position"\n'), r"missing key 'noise'"),
    (fault("sensor_noise", 'sensor = "position"\nnoise = -1.0\n'), r"noise = -1.0: must be > 0"),
    (fault("supply_drop", "noise = 1.0\n"), r"noise: only a sensor_noise fault has a noise"),
    (fault("valve_stuck_open", "pressure_Pa = 2e5\n"), r"pressure_Pa: only a supply_drop fault has a pressure"),
    (fault("valve_stuck_open", 'sensor = "position"\n'), r"sensor = 'position': only the sensor_\* faults"),
    (fault("supply_drop", "pressure_Pa = true\n"), r"pressure_Pa = True: must be a number, not bool"),
    (fault("supply_drop", "", "duration_s = -1.0\n"), r"duration_s = -1.0: must be > 0 \(>= 0 for a fault\)"),
    (fault("supply_drop", "force_N = 3.0\n"), r"unknown key 'force_N'; allowed keys for a fault step"),
])
def test_invalid_fault_steps_name_file_step_and_field(single_axis: PneumaticModel, tmp_path: Path, step: str,
                                                      message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(HEADER + TO_MID + step)
    with pytest.raises(MotionError, match=rf"bad.toml: {message}" if message.startswith("step") else message):
        load_motion(path, single_axis.joint_specs(), single_axis.gripper, model_name="single_axis")


def test_a_fault_step_with_a_duration_holds(tmp_path: Path) -> None:
    result = run(tmp_path, TO_MID, fault("sensor_noise", 'sensor = "velocity"\nnoise = 1e-3\n', "duration_s = 0.5\n"),
                 STEP_OUT)
    kinds = [s.kind for s in result.trajectory.segments]
    assert kinds == ["move", "fault", "move"] and result.trajectory.duration == pytest.approx(2.0)
    assert result.summary["faults"][0]["t_s"] == pytest.approx(1.0, abs=1e-9)
    assert len(result.summary["moves"]) == 2
