"""The native closed loop (pneumarm.simulation.native_loop) against the Python loop: equal bit for bit."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from pneumarm_controllers import OnOffController, PwmCascadeController, SlidingModeController

from pneumarm.control.protocol import Measurement, Plant, Reference
from pneumarm.errors import ControllerError, ParameterError
from pneumarm.experiment.run import MotionReference, RunSettings, cascade_options, find_motion, prepare_motion
from pneumarm.model.loader import PneumaticModel, load_model, replace_parameter
from pneumarm.motion.script import FaultStep
from pneumarm.motion.trajectory import Trajectory
from pneumarm.simulation import native_loop
from pneumarm.simulation.native_loop import NativeKernel, TimeReference
from pneumarm.simulation.recording import SIGNALS, Recording
from pneumarm.simulation.sensors import SensorSettings
from pneumarm.simulation.simulator import Simulator

NOISY = SensorSettings(position_resolution=1e-6, velocity_resolution=1e-4, pressure_resolution=50.0,
                       position_noise=2e-5, velocity_noise=1e-3, pressure_noise=300.0, seed=11)


def _model(name: str, sampling: str) -> PneumaticModel:
    model = load_model(name)
    if sampling != "latched":
        for joint in model.joints:
            model = replace_parameter(model, joint, pwm_sampling=sampling)
    return model


def _step_reference(sim: Simulator) -> TimeReference:
    i = sim.joints.index("extend")

    def reference(t: float, ref: Reference) -> None:
        ref.position[i] = 0.125 if t >= 0.1 - 1e-12 else 0.1

    return TimeReference(reference)


def _assert_same(a: Recording, b: Recording, run: bool = True) -> None:
    assert a.size == b.size > 0
    np.testing.assert_array_equal(a.times, b.times, strict=True)
    for signal_name in SIGNALS:
        for joint in a.joints:
            np.testing.assert_array_equal(a.signal(signal_name, joint), b.signal(signal_name, joint), strict=True)
    if run:  # what a run returns beyond the samples a file keeps
        assert a.status == b.status and a.failure == b.failure
        np.testing.assert_array_equal(a.switches, b.switches)
        assert a.end_time == b.end_time


def _final_state(sim: Simulator) -> tuple[Any, ...]:
    d = sim.data
    return (d.time, d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(), sim.measurement.velocity.copy(),
            sim.measurement.pressure.copy(), sim._tick, sim._physics_step)


def _single_axis(controller: Any, compiled: bool, sampling: str = "latched", sensors: SensorSettings | None = None,
                 duration: float = 0.8, faults: list[tuple[float, int, FaultStep]] | None = None,
                 integrator: str | None = None, **run: Any) -> tuple[Recording, tuple[Any, ...], Simulator]:
    with Simulator(_model("single_axis", sampling), controller, sensors=sensors, integrator=integrator) as sim:
        sim.reset({"extend": 0.1}, hold_preset=True)
        if faults:
            sim.schedule_faults(faults)
        rec = sim.run(duration, _step_reference(sim), compiled=compiled, **run)
        return rec, _final_state(sim), sim


@pytest.mark.parametrize("sampling", ["latched", "natural"])
@pytest.mark.parametrize("sensors", [None, NOISY], ids=["ideal", "noisy"])
def test_single_axis_step_is_bit_identical(sampling: str, sensors: SensorSettings | None) -> None:
    python, python_state, _ = _single_axis(PwmCascadeController(), False, sampling, sensors)
    native, native_state, sim = _single_axis(PwmCascadeController(), True, sampling, sensors)
    assert sim.native_periods == 800  # the whole run went through the compiled loop
    _assert_same(python, native)
    for x, y in zip(python_state, native_state):
        np.testing.assert_array_equal(x, y)
    # The noise generator is left where the Python loop leaves it (a further run continues alike).
    assert sim.sensors._rng.standard_normal() == _single_axis(PwmCascadeController(), False, sampling,
                                                             sensors)[2].sensors._rng.standard_normal()


@pytest.mark.parametrize("integrator", ["rk4", "implicitfast"])
def test_other_integrators_are_bit_identical(integrator: str) -> None:
    python, python_state, _ = _single_axis(PwmCascadeController(), False, duration=0.3, integrator=integrator)
    native, native_state, sim = _single_axis(PwmCascadeController(), True, duration=0.3, integrator=integrator)
    assert sim.native_periods == 300
    _assert_same(python, native)
    for x, y in zip(python_state, native_state):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("controller", [lambda: OnOffController(velocity_lead=0.02, dead_band=2e-4),
                                        lambda: SlidingModeController(),
                                        lambda: PwmCascadeController(saturation_handling=True,
                                                                     load_compensation=True)],
                         ids=["on_off", "sliding_mode", "cascade_options"])
def test_other_shipped_controllers_are_bit_identical(controller: Any) -> None:
    python, python_state, _ = _single_axis(controller(), False, "natural", NOISY, 0.5)
    native, native_state, sim = _single_axis(controller(), True, "natural", NOISY, 0.5)
    assert sim.native_periods == 500
    _assert_same(python, native)
    for x, y in zip(python_state, native_state):
        np.testing.assert_array_equal(x, y)


def test_faults_split_the_chunks_and_stay_identical() -> None:
    faults = [(0.2, 1, FaultStep(joint="extend", fault="sensor_noise", sensor="velocity", noise=5e-3)),
              (0.3, 2, FaultStep(joint="extend", fault="sensor_freeze", sensor="position")),
              (0.35, 3, FaultStep(joint="extend", fault="sensor_restore", sensor="position")),
              (0.4, 4, FaultStep(joint="extend", fault="supply_drop", pressure=3.0e5)),
              (0.5, 5, FaultStep(joint="extend", fault="valve_stuck_open")),
              (0.55, 6, FaultStep(joint="extend", fault="valve_free"))]
    python, _, python_sim = _single_axis(PwmCascadeController(), False, sensors=NOISY, faults=faults)
    native, _, sim = _single_axis(PwmCascadeController(), True, sensors=NOISY, faults=faults)
    assert sim.native_periods == 800
    assert sim.fault_events == python_sim.fault_events and len(sim.fault_events) == 6
    _assert_same(python, native)


def test_record_period_and_streaming_across_chunks(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("pneumarm.simulation.recording.CHUNK_ROWS", 37)  # many flushes, at odd places in the chunks
    python, _, _ = _single_axis(PwmCascadeController(), False, duration=0.9, record_period=3e-3,
                                record_to=tmp_path / "python.parquet")
    native, _, sim = _single_axis(PwmCascadeController(), True, duration=0.9, record_period=3e-3,
                                  record_to=tmp_path / "native.parquet")
    assert sim.native_periods == 900 and native.size == 300 and native.path is not None
    _assert_same(python, native)
    _assert_same(python, Recording.open(tmp_path / "native.parquet"), run=False)


@pytest.mark.parametrize("sampling", ["latched", "natural"])
def test_arm_motion_is_bit_identical(sampling: str) -> None:
    model = _model("mm2_arm", sampling)
    motion = prepare_motion(find_motion("pick_and_place"), model, RunSettings())
    out = []
    for compiled in (False, True):
        with Simulator(model, PwmCascadeController(**cascade_options(model)), sensors=NOISY) as sim:
            start = dict(zip(model.joints, (float(x) for x in sim.joint_positions())))
            reference = MotionReference(Trajectory(motion, start), model.joints, model.gripper)
            reference(0.0, sim.reference)
            sim.reset(hold_preset=True, reference=dict(zip(model.joints, sim.reference.position)))
            rec = sim.run(1.6, reference, compiled=compiled)
            out.append((rec, _final_state(sim), sim.native_periods, sim.reference.position.copy()))
    (python, python_state, _, python_ref), (native, native_state, periods, native_ref) = out
    assert periods == 1600
    _assert_same(python, native)
    for x, y in zip(python_state, native_state):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(python_ref, native_ref)
    assert any(np.nanmax(np.abs(np.diff(native.signal("command", j)))) > 0 for j in model.joints)  # it moves


class _PythonOnly:
    """A controller written in plain Python (no native kernel)."""

    name = "python_only"

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        pass

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        duty[:] = 0.5


def test_python_controller_closure_reference_and_observer_use_the_python_loop() -> None:
    rec, _, sim = _single_axis(_PythonOnly(), True, duration=0.05)
    assert sim.native_periods == 0 and rec.size == 50
    with Simulator("single_axis", PwmCascadeController()) as sim:
        sim.run(0.05, lambda t, ref: None)  # may read the simulator: not sampled ahead
        assert sim.native_periods == 0
        seen: list[float] = []
        sim.run(0.05, observer=lambda s: seen.append(s.time))
        assert sim.native_periods == 0 and seen
        sim.run(0.05)
        assert sim.native_periods == 50


@native_loop.njit(cache=True)
def _overdrive(time: float, x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray, force: np.ndarray,
               position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray, velocity_raw: np.ndarray,
               pressure_raw: np.ndarray, inertia: np.ndarray, bias_force: np.ndarray, duty: np.ndarray,
               state: Any) -> None:
    for j in range(duty.shape[0]):
        duty[j] = 1.5 if time >= state[0] else 0.5


class _Overdrive(_PythonOnly):
    """A compiled user controller that returns an invalid duty from t = 0.123 s."""

    name = "overdrive"

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        _overdrive(time, reference.position, reference.velocity, reference.acceleration, reference.mode,
                   reference.force, measurement.position, measurement.velocity, measurement.pressure,
                   measurement.velocity_raw, measurement.pressure_raw, measurement.inertia,
                   measurement.bias_force, duty, (0.123,))

    def native_kernel(self) -> NativeKernel:
        return NativeKernel(_overdrive, (0.123,))


class _NotCompiled(_PythonOnly):
    def native_kernel(self) -> NativeKernel:
        return NativeKernel(lambda *args: None, ())


def test_a_kernel_that_is_not_compiled_is_refused() -> None:
    with Simulator("single_axis", _NotCompiled()) as sim, pytest.raises(ParameterError, match="njit"):
        sim.run(0.01)


def test_bad_duty_raises_the_same_error() -> None:
    messages = []
    for compiled in (False, True):
        with pytest.raises(ControllerError) as error:
            _single_axis(_Overdrive(), compiled, duration=0.5)
        messages.append(str(error.value))
    assert messages[0] == messages[1] and "1.5" in messages[0] and "t = 0.123000 s" in messages[0]


def test_failed_health_check_gives_the_same_partial_recording() -> None:
    runs = []
    for compiled in (False, True):
        with Simulator("single_axis", PwmCascadeController()) as sim:
            sim.reset({"extend": 0.1}, hold_preset=True)
            # A pressure ceiling the step crosses mid-run (the check's plumbing, not its physics).
            ceiling = float(sim.chamber_pressures()[0]) + 0.3e5
            sim.health_limits = dataclasses.replace(sim.health_limits, pressure_high=np.array([ceiling]))
            rec = sim.run(1.0, _step_reference(sim), compiled=compiled)
            runs.append((rec, _final_state(sim), sim.native_periods))
    (python, python_state, _), (native, native_state, periods) = runs
    assert native.status == "diverged" and "chamber pressure above supply" in (native.failure or "")
    assert 0 < native.size == periods < 1000
    _assert_same(python, native)
    for x, y in zip(python_state, native_state):
        np.testing.assert_array_equal(x, y)


def test_ctrl_c_leaves_a_valid_partial_recording(tmp_path: Any) -> None:
    with Simulator("single_axis", PwmCascadeController()) as sim:
        sim.run(0.01)  # compile first
        sim.reset()
        timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
        timer.start()
        try:
            rec = sim.run(600.0, record_to=tmp_path / "cut.parquet")
        finally:
            timer.cancel()
        assert rec.status == "interrupted"
        assert 0 < rec.size == sim.native_periods < 600_000
        assert rec.end_time == pytest.approx(sim.time)
    loaded = Recording.open(tmp_path / "cut.parquet")
    assert loaded.size == rec.size
    np.testing.assert_allclose(np.diff(loaded.times), 1e-3, rtol=1e-6)


def test_progress_is_reported_between_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    import pneumarm.simulation.simulator as simulator

    clock = iter(np.arange(0.0, 1e6, 0.6))  # a wall clock that moves 0.6 s per reading
    monkeypatch.setattr(simulator, "wallclock", SimpleNamespace(monotonic=lambda: float(next(clock))))
    calls: list[tuple[float, float]] = []
    with Simulator("single_axis", PwmCascadeController()) as sim:
        sim.run(5.0, progress=lambda done, total: calls.append((done, total)), record=False)
        assert sim.native_periods == 5000
    # Ten chunks of 500 periods: a report after every other chunk, at the simulated time reached.
    assert [round(done, 6) for done, _ in calls] == [1.0, 2.0, 3.0, 4.0, 5.0] and {t for _, t in calls} == {5.0}


@native_loop.njit(cache=True)
def _user_law(time: float, x_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, mode: np.ndarray, force: np.ndarray,
              position: np.ndarray, velocity: np.ndarray, pressure: np.ndarray, velocity_raw: np.ndarray,
              pressure_raw: np.ndarray, inertia: np.ndarray, bias_force: np.ndarray, duty: np.ndarray,
              state: Any) -> None:
    gain, integral = state
    for j in range(duty.shape[0]):
        integral[j] += x_d[j] - position[j]
        duty[j] = min(max(0.5 + gain * (x_d[j] - position[j]) + 1e-3 * integral[j], 0.0), 1.0)


class _UserController(_PythonOnly):
    """The example of docs/native-loop.md: a stateful compiled user controller."""

    name = "mine"

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.integral = np.zeros(len(plant.joints))

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        _user_law(time, reference.position, reference.velocity, reference.acceleration, reference.mode,
                  reference.force, measurement.position, measurement.velocity, measurement.pressure,
                  measurement.velocity_raw, measurement.pressure_raw, measurement.inertia,
                  measurement.bias_force, duty, self.native_kernel().state)

    def native_kernel(self) -> NativeKernel:
        return NativeKernel(_user_law, (20.0, self.integral))


def test_user_compiled_controller_opts_in() -> None:
    python, python_state, _ = _single_axis(_UserController(), False, duration=0.4)
    native, native_state, sim = _single_axis(_UserController(), True, duration=0.4)
    assert sim.native_periods == 400
    _assert_same(python, native)
    np.testing.assert_array_equal(sim.controller.integral, _single_axis(_UserController(), False,
                                                                        duration=0.4)[2].controller.integral)


@pytest.mark.parametrize("duration", [0.01, 0.61])
@pytest.mark.parametrize("stream", [False, True])
def test_record_period_with_periods_after_the_last_sample(duration: float, stream: bool, tmp_path: Any,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("pneumarm.simulation.recording.CHUNK_ROWS", 13)
    monkeypatch.setattr(native_loop, "CHUNK_PERIODS", 50)
    runs = []
    for compiled in (False, True):
        where = {"record_to": tmp_path / f"{compiled}.parquet"} if stream else {}
        rec, state, sim = _single_axis(PwmCascadeController(), compiled, duration=duration, record_period=4e-3,
                                       **where)
        runs.append((rec, state, sim.native_periods))
    (python, python_state, _), (native, native_state, periods) = runs
    assert periods == round(duration * 1e3) and native.size == -(-periods // 4)
    _assert_same(python, native)
    for x, y in zip(python_state, native_state):
        np.testing.assert_array_equal(x, y)


def test_mujoco_warnings_inside_a_chunk_are_collected() -> None:
    runs = []
    for compiled in (False, True):
        with Simulator("single_axis", PwmCascadeController()) as sim:
            sim.reset({"extend": 0.1}, hold_preset=True)
            sim.run(0.05, compiled=compiled)
            sim.data.qvel[0] = 1e30  # MuJoCo warns (bad qvel) and resets the data inside the next chunk
            rec = sim.run(0.1, compiled=compiled)
            runs.append((rec.status, rec.failure, list(sim.warnings), rec.size, sim.time))
    assert runs[0] == runs[1]
    assert runs[1][0] == "diverged" and "mjWARN_BADQVEL" in (runs[1][1] or "") and runs[1][2]


def test_a_time_drift_hands_the_rest_of_the_run_to_the_python_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    original = native_loop.NativeRun.period_times
    calls = []

    def drifting(self: native_loop.NativeRun, periods: int) -> np.ndarray:
        out = original(self, periods)
        calls.append(periods)
        if len(calls) == 2:
            out[10] = np.nextafter(out[10], np.inf)  # as if MuJoCo had advanced time differently
        return out

    monkeypatch.setattr(native_loop.NativeRun, "period_times", drifting)
    python, python_state, _ = _single_axis(PwmCascadeController(), False, sensors=NOISY)
    native, native_state, sim = _single_axis(PwmCascadeController(), True, sensors=NOISY)
    assert sim.native_periods == native_loop.CHUNK_PERIODS + 10  # then the Python loop took over
    _assert_same(python, native)
    for x, y in zip(python_state, native_state):
        np.testing.assert_array_equal(x, y)
