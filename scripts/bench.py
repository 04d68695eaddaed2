"""Speed and memory benchmarks, measured side by side in one run.

    python scripts/bench.py [--json FILE] [--quick] [--study | --closed-loop | --memory] [--memory-hour]
    python scripts/bench.py --study-scaling [--cases N] [--quick] [--json FILE]

Prints, for each model (single_axis, mm2_arm):
- physics steps per second with the pneumatic user actuators (native callbacks) against the
  same model with plain MuJoCo <motor> actuators and no callbacks, same time step and state,
  timed in alternating rounds (median of the rounds; the machine is noisy) -> ratio (target
  >= 0.8); the same with every physics extension on (leakage, varying friction, valve dynamics,
  every joint on one shared supply; keys ``physics.features_*``, target >= 0.8), with all of them
  but the shared supply (``physics.features_without_supply_*``) and with all of them plus a tube on
  every valve (``physics.features_with_tube_*``: the tube's solve is not cheap, so the target key
  keeps the set it was defined with), in the same alternating rounds;
- the closed-loop real-time factor with the controllers at 1 kHz: the single-axis 25 mm step
  response (target >= 20x) and the arm's default motion (target >= 10x), through ``run_step`` /
  ``run_motion``, which take the compiled closed loop (keys ``closed_loop.real_time_factor_*``);
- the closed loop run as compiled chunks (``pneumarm.simulation.native_loop``) and through the Python loop,
  each against the physics alone (same model, valves at fixed duties), timed in alternating
  rounds over the same simulated time, the arm with its contact monitor as in ``run_motion``:
  ``closed_loop.native_to_physics_ratio_median`` (target >= 0.9), the Python loop's
  ``closed_loop.python_real_time_factor_median`` and the ratios' medians; the same native ratio
  from the process's CPU time (``native_to_physics_cpu_ratio_*``) is less disturbed by other jobs;
  and the same again with every physics extension on for both (key ``closed_loop_features``,
  target >= 0.9);
- the peak resident memory of a 60 s simulated run in a fresh process (target < 300 MB);
- the study speed-up of the local backend (key ``study``; ``--study``: only this): the
  16-case single-axis sweep as whole ``pneumarm sweep`` commands with ``--workers 1`` and with
  every core, timed in alternation, with and without plots (target >= 1.8x on 2 cores), with
  the load average; and, traced, the serial fraction of each (the time in which no case and
  no plot runs) and the speed-up Amdahl's law allows from the serial run's fraction. Other
  load takes from the parallel run first (Linux schedules a session's processes as one group),
  so the traced fraction is the figure to trust on a busy machine.
- the peak resident memory of ``pneumarm run`` on a 20-minute arm motion (two moves, then a
  hold) writing its run folder, as the whole process (the fresh child's own peak, ``VmHWM``; its
  ``ru_maxrss`` also counts this bench's peak, which Linux folds into it at exec), after a short run of the same
  motion has filled numba's cache (target <= 350 MB; ``--quick``: 2 minutes, no target), and
  with ``--memory-hour`` on the same motion lasting an hour (key ``long_run_memory_1h``,
  target <= 400 MB; about 6 minutes at 10x real time). ``--memory``: only the memory figures.
- ``--study-scaling`` (only this; key ``study_scaling``): ``pneumarm sweep pick_and_place
  --repeat N --set sensors.position_noise=2e-5 --no-plots`` as whole commands on 1 and 2
  workers, after a warm-up command, alternating (3 rounds of 8 cases, ``--quick`` 2; then one
  round of ``--cases`` cases, default 200, about 6 minutes on an idle 2-core machine; 0 skips
  it): per size the wall times, cases per hour, the speed-up and parallel efficiency (targets
  1.8x at 8 cases, 1.9x at 200), the per-case CPU time, the speed-up of the critical path in
  CPU time (this process outside the cases plus the busiest worker: what idle cores would
  give; far less disturbed by other jobs than the wall times), and the serial CPU time with
  the bound Amdahl's law puts on the speed-up; the engine's bound (key ``engine``: the arm's
  motor twin, MuJoCo alone, timed in CPU time at the same step, the CPU seconds a case's steps
  take there and the cases per hour that allows on every core) and a case's cost against it;
  ``--exact-step DT`` runs the same at time step DT
  with exact valve edges on every joint (key ``study_scaling_exact``; docs/physics.md "Exact
  PWM edges" has the seeded convergence study that judges such a step); ``--convergence FILE``
  prints the chosen steps of that study's ``--json`` report (key ``convergence``);
- ``--vector-env`` (only this; key ``vector_env``): env-steps per second of one Gymnasium
  environment (``SingleAxis-v0``, 20 ms actions), of N separate ones (``SyncVectorEnv``), of the
  vector environment (``PneumaticArmVectorEnv``, threads) and of it on one thread, for N in 1, 2,
  4, 8, 16, timed in alternating rounds, each with its ratio to the single environment measured
  alongside and per CPU second; the share of a vector step that holds the GIL and the rate
  Amdahl's law allows on every core (target >= 3 x 486 env-steps/s); ``MM2Arm-v0`` at N = 1, 4.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from pneumarm_controllers import PwmCascadeController

from pneumarm.actuator.bridge import CallbackDispatcher
from pneumarm.actuator.parameters import Friction, Leakage, Supply, Tube, ValveDynamics
from pneumarm.control.gains import hold_duty, operating_pressure
from pneumarm.experiment.run import (
    MotionReference,
    RunSettings,
    cascade_options,
    find_motion,
    prepare_motion,
    run_motion,
)
from pneumarm.experiment.scenarios import MID_HOLD, MID_POSITION, StepReference, run_step
from pneumarm.model.loader import PneumaticModel, available_models, load_model, mjcf_path
from pneumarm.motion.trajectory import Trajectory
from pneumarm.simulation.contacts import ContactMonitor
from pneumarm.simulation.simulator import Simulator


def motor_twin(model_name: str) -> mujoco.MjModel:
    """The model with each pneumatic actuator replaced by a plain motor on the same joint."""
    pneumatic = load_model(model_name)
    spec = mujoco.MjSpec.from_file(str(mjcf_path(pneumatic.folder)))
    for actuator in spec.actuators:
        actuator.dyntype = mujoco.mjtDyn.mjDYN_NONE
        actuator.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        actuator.biastype = mujoco.mjtBias.mjBIAS_NONE
        actuator.gainprm[0] = 1.0
        actuator.actdim = 0
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE  # ctrl is a force now, not a duty
    for key in spec.keys:
        key.act = []
    model = spec.compile()
    for j, joint in enumerate(pneumatic.joints):  # same friction so the constraint work is alike
        model.dof_frictionloss[pneumatic.dof_addresses[j]] = pneumatic.parameters[joint].stiction_friction
    return model


def steps_per_second(model: mujoco.MjModel, ctrl: np.ndarray, steps: int) -> float:
    return _physics_rates(model, ctrl, steps)[0]


def _physics_rates(model: mujoco.MjModel, ctrl: np.ndarray, steps: int) -> tuple[float, float]:
    """Steps per second of wall time and of this process's CPU time."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.ctrl[: len(ctrl)] = ctrl  # a shared supply's reservoir actuator comes last and takes no control
    mujoco.mj_step(model, data, nstep=100)
    start, cpu = time.perf_counter(), time.process_time()
    mujoco.mj_step(model, data, nstep=steps)
    return steps / (time.perf_counter() - start), steps / (time.process_time() - cpu)


def holding_controls(model_name: str, motor: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop commands that keep both twins near the home pose, so both see the same contacts.

    Pneumatic: each valve at its holding duty for the keyframe pressure (exhausting where the
    keyframe rests on a stop at atmospheric pressure); motor: the bias forces (gravity) at home.
    """
    pneumatic = load_model(model_name)
    data = mujoco.MjData(pneumatic.model)
    mujoco.mj_resetDataKeyframe(pneumatic.model, data, 0)
    duties = []
    for joint, address in zip(pneumatic.joints, pneumatic.pressure_addresses):
        params, pressure = pneumatic.parameters[joint], float(data.act[address])
        at_rest_on_stop = pressure <= params.atmospheric_pressure  # exhausting keeps it there
        duties.append(0.0 if at_rest_on_stop else hold_duty(params, pressure))
    motor_data = mujoco.MjData(motor)
    mujoco.mj_resetDataKeyframe(motor, motor_data, 0)
    mujoco.mj_forward(motor, motor_data)
    torques = motor_data.qfrc_bias[pneumatic.dof_addresses] * pneumatic.gears
    return np.array(duties), torques


def physics_ratio(model_name: str, rounds: int, steps: int) -> dict[str, float]:
    """Steps per second of the pneumatic model against its motor twin, timed in alternation.

    Both start from the home keyframe: the valves at their holding duties, the motors at the
    bias forces. The motor twin then rests exactly while the open-loop pneumatic arm drifts
    slowly (PWM ripple), so the pneumatic side also pays for some extra constraint work: the
    ratio is conservative.
    """
    pneumatic = load_model(model_name).model
    featured = with_every_feature(load_model(model_name)).model
    unshared = with_every_feature(load_model(model_name), supply=False).model
    tubed = with_every_feature(load_model(model_name), tube=True).model
    motor = motor_twin(model_name)
    duties, torques = holding_controls(model_name, motor)
    CallbackDispatcher.acquire()
    try:
        rows = [(steps_per_second(pneumatic, duties, steps), steps_per_second(motor, torques, steps),
                 steps_per_second(featured, duties, steps), steps_per_second(unshared, duties, steps),
                 steps_per_second(tubed, duties, steps))
                for _ in range(rounds)]
    finally:
        CallbackDispatcher.release()
    ratios = [p / m for p, m, *_ in rows]
    featured_ratios = [f / m for _, m, f, *_ in rows]
    unshared_ratios = [u / m for _, m, _, u, _ in rows]
    tubed_ratios = [w / m for _, m, _, _, w in rows]
    return {"timestep_s": float(pneumatic.opt.timestep),
            "pneumatic_steps_per_s": statistics.median(p for p, *_ in rows),
            "motor_steps_per_s": statistics.median(m for _, m, *_ in rows),
            "ratio_median": statistics.median(ratios), "ratio_min": min(ratios), "ratio_max": max(ratios),
            "features_steps_per_s": statistics.median(f for _, _, f, *_ in rows),
            "features_ratio_median": statistics.median(featured_ratios), "features_ratio_min": min(featured_ratios),
            "features_ratio_max": max(featured_ratios),
            "features_without_supply_ratio_median": statistics.median(unshared_ratios),
            "features_without_supply_ratio_min": min(unshared_ratios),
            "features_with_tube_ratio_median": statistics.median(tubed_ratios),
            "features_with_tube_ratio_min": min(tubed_ratios), "rounds": rounds}


def with_every_feature(pneumatic: PneumaticModel, supply: bool = True, tube: bool = False) -> PneumaticModel:
    """The model with every physics extension on at typical values: seal and vent leaks, Stribeck,
    viscous and pressure-dependent friction with a per-run scale, valve dynamics of a fast valve (0.5 ms
    dead time and 0.5 ms travel each way, the Matrix 821 class, a closed port leaking 0.1 %; slower
    valves on the arm's 5 ms carriers never open at the holding duties, which changes the motion
    timed, docs/physics.md "Valve dynamics"), (``tube``) a 4 mm x 0.2 m line between each valve and its
    chamber (2.5 cm^3, 0.58 ms on the dead times; docs/physics.md "Tubes"), and (``supply``) every joint on
    one shared supply, a 1 l reservoir at the highest ps1 fed with 4 g/s (docs/physics.md)."""
    changes = {}
    for joint, params in pneumatic.parameters.items():
        fc = params.coulomb_friction
        changes[joint] = dataclasses.replace(
            params, leakage=Leakage(seal=3e-13, atmosphere=3e-13),
            friction=Friction(law="stribeck", viscous=fc / 1.0, pressure_coefficient=0.1 * fc / 1e5,
                              regulated_pressure_coefficient=0.1 * fc / 1e5, scale=1.1),
            valve_dynamics=ValveDynamics(opening_dead_time=5e-4, closing_dead_time=5e-4, opening_time=5e-4,
                                         closing_time=5e-4, closed_leakage=1e-3),
            tube=Tube(length=0.2, inner_diameter=4e-3) if tube else Tube(),
            supply="bench" if supply else "")
    # At the highest ps1 the holding valves' draw pulls the reservoir below it: the sag is live.
    line = Supply(volume=1e-3, set_pressure=max(p.supply_pressure for p in pneumatic.parameters.values()),
                  flow_limit=4e-3)
    return pneumatic.with_changes(parameters=changes, supplies={"bench": line} if supply else {})


def closed_loop_single_axis(repeats: int) -> dict[str, float]:
    run_step(PwmCascadeController(), "mid", 0.025, duration=0.2)  # warm up the compiled kernels
    factors = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = run_step(PwmCascadeController(), "mid", 0.025, duration=2.5)
        wall = time.perf_counter() - start
        factors.append((result.recording.times[-1] + 1e-3) / wall)
    return {"real_time_factor_median": statistics.median(factors), "real_time_factor_min": min(factors),
            "simulated_s": 3.0, "control_period_s": 1e-3}


def closed_loop_motion(motion: str, repeats: int) -> dict[str, float]:
    run_motion(motion, None, progress=None)  # warm-up
    factors = [run_motion(motion, None, progress=None).summary["real_time_factor"] for _ in range(repeats)]
    return {"motion": motion, "real_time_factor_median": statistics.median(factors),
            "real_time_factor_min": min(factors), "control_period_s": 1e-3}


def _timed_closed_loop(model: PneumaticModel, compiled: bool, simulated: float) -> tuple[float, float]:
    """Real-time factors (wall time, CPU time) of ``Simulator.run`` alone on the model's benchmark motion.

    The set-up is not timed.

    single_axis: the 25 mm step from mid-stroke (as ``run_step``); mm2_arm: the start of
    ``pick_and_place`` with its cascade options and its contact monitor sampled every period (as
    ``run_motion``).
    """
    if model.name == "single_axis":
        params = model.parameters["extend"]
        with Simulator(model, PwmCascadeController()) as sim:
            sim.reset({"extend": MID_POSITION}, {"extend": operating_pressure(params)}, hold_preset=True)
            step = StepReference(0, MID_POSITION, MID_POSITION + 0.025, sim.time + MID_HOLD)
            started, cpu = time.perf_counter(), time.process_time()
            sim.run(simulated, step, compiled=compiled)
            return simulated / (time.perf_counter() - started), simulated / (time.process_time() - cpu)
    motion = prepare_motion(find_motion("pick_and_place"), model, RunSettings())
    with Simulator(model, PwmCascadeController(**cascade_options(model))) as sim:
        start = dict(zip(model.joints, (float(x) for x in sim.joint_positions())))
        reference = MotionReference(Trajectory(motion, start), model.joints, model.gripper)
        reference(0.0, sim.reference)
        sim.reset(hold_preset=True, reference=dict(zip(model.joints, sim.reference.position)))
        contacts = ContactMonitor(model.model, [j for j in model.joints if j != model.gripper], model.gripper,
                                  motion.allow_contacts)
        started, cpu = time.perf_counter(), time.process_time()
        sim.run(simulated, reference, contacts=contacts, compiled=compiled)
        return simulated / (time.perf_counter() - started), simulated / (time.process_time() - cpu)


def closed_loop_against_physics(model_name: str, rounds: int, simulated: float, *, features: bool = False
                                ) -> dict[str, float]:
    """Native and Python closed loops against the physics alone, timed in alternating rounds.

    ``features``: the model with every physics extension on (:func:`with_every_feature`) for both.
    """
    loaded = with_every_feature(load_model(model_name)) if features else load_model(model_name)
    pneumatic = loaded.model
    duties, _ = holding_controls(model_name, motor_twin(model_name))
    steps = round(simulated / pneumatic.opt.timestep)
    for compiled in (True, False):
        _timed_closed_loop(loaded, compiled, 0.05)  # compile / load the kernels
    physics, native, python = [], [], []
    physics_cpu, native_cpu = [], []
    CallbackDispatcher.acquire()
    try:
        for _ in range(rounds):
            wall, cpu = _physics_rates(pneumatic, duties, steps)
            physics.append(wall * pneumatic.opt.timestep)
            physics_cpu.append(cpu * pneumatic.opt.timestep)
            wall, cpu = _timed_closed_loop(loaded, True, simulated)
            native.append(wall)
            native_cpu.append(cpu)
            python.append(_timed_closed_loop(loaded, False, simulated)[0])
    finally:
        CallbackDispatcher.release()
    native_ratio = [n / p for n, p in zip(native, physics)]
    python_ratio = [n / p for n, p in zip(python, physics)]
    # The same ratio from this process's CPU time: less disturbed by other jobs on the cores.
    cpu_ratio = [n / p for n, p in zip(native_cpu, physics_cpu)]
    return {"physics_real_time_factor_median": statistics.median(physics),
            "native_real_time_factor_median": statistics.median(native),
            "python_real_time_factor_median": statistics.median(python),
            "native_to_physics_ratio_median": statistics.median(native_ratio),
            "native_to_physics_ratio_min": min(native_ratio), "native_to_physics_ratio_max": max(native_ratio),
            "python_to_physics_ratio_median": statistics.median(python_ratio),
            "native_speedup_median": statistics.median(n / p for n, p in zip(native, python)),
            "native_to_physics_cpu_ratio_median": statistics.median(cpu_ratio),
            "native_to_physics_cpu_ratio_min": min(cpu_ratio), "native_to_physics_cpu_ratio_max": max(cpu_ratio),
            "ratio_rounds": rounds, "ratio_simulated_s": simulated}


PEAK_MEMORY_CHILD = """
import resource, sys
from pneumarm.model.loader import load_model
from pneumarm.simulation.simulator import Simulator
from pneumarm_controllers import PwmCascadeController
model = load_model(sys.argv[1])
with Simulator(model, PwmCascadeController()) as sim:
    recording = sim.run(60.0)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, recording.size)
"""


def peak_memory(model_name: str) -> dict[str, float]:
    baseline = subprocess.run([sys.executable, "-c",
                               "import resource, pneumarm.simulation.simulator, pneumarm_controllers;"
                               "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)"],
                              capture_output=True, text=True, check=True)
    out = subprocess.run([sys.executable, "-c", PEAK_MEMORY_CHILD, model_name], capture_output=True,
                         text=True, check=True)
    peak, samples = out.stdout.split()
    return {"peak_rss_MB": float(peak), "import_rss_MB": float(baseline.stdout), "samples": int(samples),
            "simulated_s": 60.0}


STUDY_COMMAND = ["sweep", "step:mid:0.025", "--grid", "extend.supply_pressure=3e5,3.5e5,4e5,4.5e5",
                 "--grid", "controller.extend.natural_frequency=10,15,20,30", "--overwrite"]

# Runs ``pneumarm sweep`` (argv) with its parallel work timed: every case (run_case) and every
# metric's plots (_plot_metric), wherever it runs, as (pid, wall start, wall end, CPU seconds);
# at the end the command's wall time and CPU time (this process and its reaped workers).
STUDY_TRACER = """
import json, os, resource, sys, time
started = time.time()
log = os.environ["PNEUMARM_BENCH_TRACE"]
from pneumarm.study import backends, plots

def traced(module, name):
    inner = getattr(module, name)
    def task(*args, **kwargs):
        t0, c0 = time.time(), time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            with open(log, "a") as out:
                out.write(json.dumps({"pid": os.getpid(), "task": name, "t0": t0, "t1": time.time(),
                                      "cpu": time.process_time() - c0}) + chr(10))
    task.__module__, task.__qualname__, task.__name__ = module.__name__, name, name  # picklable by name
    setattr(module, name, task)

traced(backends, "run_case")
traced(plots, "_plot_metric")
from pneumarm.cli import main
code = main(sys.argv[1:])
usage = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
with open(log, "a") as out:
    out.write(json.dumps({"started": started, "ended": time.time(),
                          "cpu": sum(u.ru_utime + u.ru_stime for u in usage)}) + chr(10))
sys.exit(code)
"""


def _traced_sweep(arguments: list[str], folder: str) -> dict[str, float]:
    """One traced sweep command: its wall and CPU time, and how much of it was parallel work.

    ``serial_fraction_wall``: the share of the command's wall time in which no case and no plot
    ran anywhere (start-up, imports, validation, the table; with one worker, everything but
    the cases and plots). ``serial_fraction_cpu``: the CPU time spent outside cases and plots
    over the command's CPU time (workers included).
    """
    log = Path(folder) / "trace.jsonl"
    log.unlink(missing_ok=True)
    subprocess.run([sys.executable, "-c", STUDY_TRACER, *arguments], check=True, capture_output=True,
                   env={**os.environ, "PNEUMARM_BENCH_TRACE": str(log)})
    records = [json.loads(line) for line in log.read_text().splitlines()]
    whole = next(r for r in records if "started" in r)
    tasks = sorted((r for r in records if "task" in r), key=lambda r: r["t0"])
    busy, reach = 0.0, whole["started"]  # wall time covered by at least one task (union of intervals)
    for task in tasks:
        if task["t1"] > reach:
            busy += task["t1"] - max(task["t0"], reach)
            reach = task["t1"]
    wall = whole["ended"] - whole["started"]
    task_cpu = sum(t["cpu"] for t in tasks)
    return {"wall_s": wall, "cpu_s": whole["cpu"], "task_cpu_s": task_cpu, "serial_fraction_wall": 1 - busy / wall,
            "serial_fraction_cpu": 1 - task_cpu / whole["cpu"]}


def study_speedup(rounds: int) -> dict[str, Any]:
    """The 16-case sweep command with ``--workers 1`` and with every core, alternating, each a fresh process.

    Whole commands (interpreter start-up included), timed from here; median of ``rounds``
    ratios, with and without plots. Then each variant once more under a tracer: the serial
    fraction (which does not depend on the machine's load as much as the wall times do) and
    the speed-up Amdahl's law predicts from the serial run's fraction on this many cores.
    """
    from pneumarm.study.backends import default_workers

    cores = default_workers()
    report: dict[str, Any] = {"cases": 16, "workers": cores,
                              "command": "pneumarm " + " ".join(STUDY_COMMAND) + " --out DIR --workers N"}
    with tempfile.TemporaryDirectory() as folder:
        for variant, extra in (("", []), ("no_plots_", ["--no-plots"])):
            times: dict[int, list[float]] = {1: [], cores: []}
            loads = [os.getloadavg()[0]]
            for _ in range(rounds):
                for workers in (1, cores):
                    command = [sys.executable, "-c", "import sys; from pneumarm.cli import main; sys.exit(main())",
                               *STUDY_COMMAND, *extra, "--workers", str(workers), "--out", f"{folder}/w{workers}"]
                    started = time.perf_counter()
                    subprocess.run(command, check=True, capture_output=True)
                    times[workers].append(time.perf_counter() - started)
                loads.append(os.getloadavg()[0])
            ratios = [a / b for a, b in zip(times[1], times[cores])]
            traced = {workers: _traced_sweep([*STUDY_COMMAND, *extra, "--workers", str(workers), "--out",
                                              f"{folder}/t{workers}"], folder) for workers in (1, cores)}
            serial = traced[1]["serial_fraction_cpu"]
            report.update({f"{variant}serial_s": times[1], f"{variant}parallel_s": times[cores],
                           f"{variant}speedup_median": statistics.median(ratios),
                           f"{variant}speedup_min": min(ratios), f"{variant}speedup_max": max(ratios),
                           f"{variant}load_average_1min": loads,
                           f"{variant}traced_serial": traced[1], f"{variant}traced_parallel": traced[cores],
                           f"{variant}amdahl_speedup": 1 / (serial + (1 - serial) / cores)})
    return report


def print_study(study: dict[str, Any]) -> None:
    for variant, name in (("", "with plots"), ("no_plots_", "without plots")):
        serial, parallel = study[f"{variant}traced_serial"], study[f"{variant}traced_parallel"]
        loads = ", ".join(f"{x:.1f}" for x in study[f"{variant}load_average_1min"])
        print(f"study {name}: workers 1 {statistics.median(study[f'{variant}serial_s']):.1f} s vs workers "
              f"{study['workers']} {statistics.median(study[f'{variant}parallel_s']):.1f} s -> speed-up "
              f"{study[f'{variant}speedup_median']:.2f}x (min {study[f'{variant}speedup_min']:.2f}, max "
              f"{study[f'{variant}speedup_max']:.2f}; target >= 1.8x on 2 cores; load average {loads})")
        print(f"  serial fraction: workers 1 {serial['serial_fraction_cpu']:.0%} of {serial['cpu_s']:.1f} CPU s "
              f"outside cases and plots (Amdahl on {study['workers']} cores: at most "
              f"{study[f'{variant}amdahl_speedup']:.2f}x); workers {study['workers']}: no case or plot running for "
              f"{parallel['serial_fraction_wall']:.0%} of its {parallel['wall_s']:.1f} s, "
              f"{parallel['serial_fraction_cpu']:.0%} of {parallel['cpu_s']:.1f} CPU s outside them")


SCALING_COMMAND = ["sweep", "pick_and_place", "--set", "sensors.position_noise=2e-5", "--no-plots", "--overwrite"]

# ``pneumarm sweep`` (argv) traced for the scaling figures: every case's worker, wall span and CPU
# time (run_case, wherever it runs), this process's CPU time when the backend starts running
# the cases and when it has finished them, and at the end the command's wall and CPU time
# (this process and its reaped workers).
SCALING_TRACER = """
import json, os, resource, sys, time
started = time.time()
log = os.environ["PNEUMARM_BENCH_TRACE"]
from pneumarm.study import backends

def record(**entry):
    with open(log, "a") as out:
        out.write(json.dumps(entry) + chr(10))

inner_case = backends.run_case
def run_case(*args, **kwargs):
    t0, c0 = time.time(), time.process_time()
    try:
        return inner_case(*args, **kwargs)
    finally:
        record(pid=os.getpid(), t0=t0, t1=time.time(), cpu=time.process_time() - c0)
run_case.__module__, run_case.__qualname__ = backends.__name__, "run_case"  # picklable by name
backends.run_case = run_case

inner_run = backends.LocalBackend.run
def run(self, *args, **kwargs):
    record(phase="run", at=time.time(), cpu=time.process_time())
    try:
        return inner_run(self, *args, **kwargs)
    finally:
        record(phase="ran", at=time.time(), cpu=time.process_time())
backends.LocalBackend.run = run
from pneumarm.cli import main
code = main(sys.argv[1:])
usage = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
record(started=started, ended=time.time(), cpu=sum(u.ru_utime + u.ru_stime for u in usage),
       own_cpu=time.process_time())
sys.exit(code)
"""


def exact_step_settings(timestep: float) -> list[str]:
    """``--set`` items for the arm at ``timestep`` [s] with exact valve edges on every joint."""
    items = [f"timestep={timestep:g}"] + [f"{joint}.pwm_edges=exact" for joint in load_model("mm2_arm").parameters]
    return [a for item in items for a in ("--set", item)]


def _scaling_sweep(cases: int, workers: int, folder: str, extra: Sequence[str] = ()) -> dict[str, Any]:
    """One traced ``pneumarm sweep pick_and_place --repeat CASES`` on ``workers``: its times, CPU and critical path.

    ``critical_path_cpu_s``: the time the command would take on ``workers`` otherwise idle
    cores, from CPU times: this process's CPU time up to the first case and after the last
    (start-up, imports, validation, forking the workers; the table) plus, for the cases, the
    busiest worker's case CPU time or, if longer, all case CPU time and this process's own
    meanwhile (writing each case's rows) shared over the cores (with one worker, the command's
    whole CPU time). Other jobs on the machine lengthen the wall time, not this.
    """
    log = Path(folder) / f"trace{workers}.jsonl"
    log.unlink(missing_ok=True)
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", SCALING_TRACER, *SCALING_COMMAND, *extra, "--repeat", str(cases), "--workers",
                    str(workers), "--out", f"{folder}/w{workers}"], check=True, capture_output=True,
                   env={**os.environ, "PNEUMARM_BENCH_TRACE": str(log)})
    wall = time.perf_counter() - started
    records = [json.loads(line) for line in log.read_text().splitlines()]
    whole = next(r for r in records if "started" in r)
    run = next(r for r in records if r.get("phase") == "run")
    ran = next(r for r in records if r.get("phase") == "ran")
    tasks = [r for r in records if "t0" in r]
    per_worker: dict[int, float] = {}
    for task in tasks:
        per_worker[task["pid"]] = per_worker.get(task["pid"], 0.0) + task["cpu"]
    case_cpu = [t["cpu"] for t in tasks]
    if workers == 1:
        critical = whole["cpu"]
    else:
        shared = (sum(case_cpu) + ran["cpu"] - run["cpu"]) / workers
        critical = run["cpu"] + max(max(per_worker.values()), shared) + (whole["own_cpu"] - ran["cpu"])
    return {"cases": cases, "workers": workers, "wall_s": wall, "cpu_s": whole["cpu"],
            "case_cpu_s": sum(case_cpu), "case_cpu_median_s": statistics.median(case_cpu),
            "before_cases_cpu_s": run["cpu"], "after_cases_cpu_s": whole["own_cpu"] - ran["cpu"],
            "parent_cpu_during_cases_s": ran["cpu"] - run["cpu"] if workers > 1 else 0.0,
            "worker_case_cpu_s": sorted(per_worker.values()), "critical_path_cpu_s": critical,
            "cases_per_hour": 3600.0 * cases / wall}


def study_scaling(small: int, large: int, rounds: int, large_rounds: int, extra: Sequence[str] = ()
                  ) -> dict[str, Any]:
    """``pneumarm sweep pick_and_place --repeat N --set sensors.position_noise=2e-5 --no-plots`` on 1 and 2 workers.

    After a warm-up command, ``rounds`` rounds of ``small`` cases and ``large_rounds`` of
    ``large`` cases, the worker counts alternating within each round (1, 2, then 2, 1 in the
    next), each a fresh traced process (:func:`_scaling_sweep`). Per size: the medians of the
    wall times and of their ratios (the speed-up; parallel efficiency = speed-up / 2), the
    cases per hour, and the same speed-up from the critical path in CPU time, which the other
    jobs on a shared machine disturb far less; the serial CPU time (outside the cases) and
    the speed-up Amdahl's law allows from it.
    """
    report: dict[str, Any] = {"command": "pneumarm " + " ".join([*SCALING_COMMAND, *extra])
                              + " --repeat N --workers W",
                              "load_average_before": list(os.getloadavg())}
    with tempfile.TemporaryDirectory() as folder:
        _scaling_sweep(2, 2, folder, extra)  # warm-up: numba's cache, the file cache
        import pandas as pd  # the sweep's own table reader; only this bench needs it

        simulated = float(pd.read_parquet(Path(folder) / "w2" / "results.parquet")["simulated_time_s"].iloc[0])
        report["engine"] = engine_bound(simulated, _scaling_timestep(extra))
        for cases, count in ((small, rounds), (large, large_rounds)):
            if count <= 0:
                continue
            runs: dict[int, list[dict[str, Any]]] = {1: [], 2: []}
            loads = [os.getloadavg()[0]]
            for r in range(count):
                for workers in ((1, 2) if r % 2 == 0 else (2, 1)):
                    runs[workers].append(_scaling_sweep(cases, workers, folder, extra))
                loads.append(os.getloadavg()[0])
            wall = [a["wall_s"] / b["wall_s"] for a, b in zip(runs[1], runs[2])]
            cpu = [a["critical_path_cpu_s"] / b["critical_path_cpu_s"] for a, b in zip(runs[1], runs[2])]
            serial = [(a["cpu_s"] - a["case_cpu_s"]) / a["cpu_s"] for a in runs[1]]
            s = statistics.median(serial)
            report[str(cases)] = {
                "cases": cases, "rounds": count, "load_average_1min": loads, "runs": runs,
                "wall_1_s": statistics.median(r["wall_s"] for r in runs[1]),
                "wall_2_s": statistics.median(r["wall_s"] for r in runs[2]),
                "cases_per_hour_1": statistics.median(r["cases_per_hour"] for r in runs[1]),
                "cases_per_hour_2": statistics.median(r["cases_per_hour"] for r in runs[2]),
                "speedup_median": statistics.median(wall), "speedup_min": min(wall), "speedup_max": max(wall),
                "efficiency_median": statistics.median(wall) / 2,
                "cpu_speedup_median": statistics.median(cpu), "cpu_speedup_min": min(cpu),
                "idle_cases_per_hour_1": 3600.0 * cases / statistics.median(r["critical_path_cpu_s"] for r in runs[1]),
                "idle_cases_per_hour_2": 3600.0 * cases / statistics.median(r["critical_path_cpu_s"] for r in runs[2]),
                "cpu_efficiency_median": statistics.median(cpu) / 2,
                "case_cpu_median_s": statistics.median(r["case_cpu_median_s"] for r in runs[1] + runs[2]),
                "cpu_1_s": statistics.median(r["cpu_s"] for r in runs[1]),
                "cpu_2_s": statistics.median(r["cpu_s"] for r in runs[2]),
                "serial_cpu_1_s": statistics.median(a["cpu_s"] - a["case_cpu_s"] for a in runs[1]),
                "serial_fraction_1": s, "amdahl_speedup": 1 / (s + (1 - s) / 2)}
    report["load_average_after"] = list(os.getloadavg())
    return report


def _scaling_timestep(extra: Sequence[str]) -> float:
    """The arm's time step [s] in the scaling commands: ``--set timestep=DT`` in ``extra``, else the shipped one."""
    for item in extra:
        if item.startswith("timestep="):
            return float(item.split("=", 1)[1])
    return float(load_model("mm2_arm").model.opt.timestep)


def engine_bound(simulated: float, timestep: float, rounds: int = 5, steps: int = 40_000) -> dict[str, Any]:
    """What MuJoCo alone allows: the arm's motor twin (no pneumatics, no controller) timed in CPU time.

    ``simulated``: a case's simulated time [s]; ``timestep`` [s]. The twin rests at home under its
    bias forces (no grip contacts: pick_and_place holds the box for part of the run, so the bound
    is on the generous side). Returns its steps per CPU second (median of ``rounds``), the CPU
    seconds a case's steps take and the cases per hour that gives on every core at efficiency 1.
    """
    twin = motor_twin("mm2_arm")
    twin.opt.timestep = timestep
    torques = holding_controls("mm2_arm", twin)[1]
    rate = statistics.median(_physics_rates(twin, torques, steps)[1] for _ in range(rounds))
    per_case = simulated / timestep / rate
    cores = os.cpu_count() or 1
    return {"timestep_s": timestep, "simulated_s": simulated, "steps_per_cpu_s": rate, "case_cpu_s": per_case,
            "cores": cores, "cases_per_hour": 3600.0 * cores / per_case}


def print_study_scaling(report: dict[str, Any], targets: dict[int, float]) -> None:
    print(f"command: {report['command']} (load average before {report['load_average_before'][0]:.1f}, after "
          f"{report['load_average_after'][0]:.1f} on {os.cpu_count()} cores)")
    engine = report["engine"]
    print(f"engine: the arm's motor twin (MuJoCo alone) {engine['steps_per_cpu_s']:,.0f} steps per CPU s at "
          f"{engine['timestep_s'] * 1e3:g} ms -> {engine['case_cpu_s']:.2f} CPU s for a case's "
          f"{engine['simulated_s']:g} s -> at most {engine['cases_per_hour']:,.0f} cases/h on {engine['cores']} cores")
    for entry in report.values():
        if not isinstance(entry, dict) or "cases" not in entry:
            continue
        n = entry["cases"]
        target = targets.get(n)
        goal = f"; target >= {target}x" if target else ""
        loads = ", ".join(f"{x:.1f}" for x in entry["load_average_1min"])
        print(f"{n} cases ({entry['rounds']} rounds, load average {loads}):")
        print(f"  wall: 1 worker {entry['wall_1_s']:.1f} s ({entry['cases_per_hour_1']:,.0f} cases/h), 2 workers "
              f"{entry['wall_2_s']:.1f} s ({entry['cases_per_hour_2']:,.0f} cases/h) -> speed-up "
              f"{entry['speedup_median']:.2f}x (min {entry['speedup_min']:.2f}, max {entry['speedup_max']:.2f}), "
              f"parallel efficiency {entry['efficiency_median']:.2f}{goal}")
        print(f"  CPU: per case {entry['case_cpu_median_s']:.2f} s; command 1 worker {entry['cpu_1_s']:.1f} s, "
              f"2 workers {entry['cpu_2_s']:.1f} s; critical path -> speed-up {entry['cpu_speedup_median']:.2f}x "
              f"(min {entry['cpu_speedup_min']:.2f}), efficiency {entry['cpu_efficiency_median']:.2f}; on idle cores "
              f"{entry['idle_cases_per_hour_1']:,.0f} cases/h on 1 worker, {entry['idle_cases_per_hour_2']:,.0f} on 2")
        print(f"  serial: {entry['serial_cpu_1_s']:.2f} CPU s outside the cases with 1 worker "
              f"({entry['serial_fraction_1']:.1%}): Amdahl on 2 cores at most {entry['amdahl_speedup']:.2f}x")
        print(f"  a case costs {entry['case_cpu_median_s'] / engine['case_cpu_s']:.2f}x the motor twin's steps")


LONG_MOTION = """format = "pneumarm-motion"
version = 1
model = "mm2_arm"
description = "Memory check: two moves, then a long hold."

[[step]]
kind = "move"
duration_s = 2.0
targets = {{ lift_mm = 100.0 }}

[[step]]
kind = "move"
duration_s = 2.0
targets = {{ extend_mm = 120.0, base_yaw_deg = 30.0 }}

[[step]]
kind = "hold"
duration_s = {hold}
"""


# ``pneumarm run`` as the command runs it, then the process's own peak (whole process: every
# thread, the libraries' allocators and mapped code) written to the file named in argv[1].
RUN_CHILD = """
import resource, sys
from pneumarm.cli import main
from pneumarm.simulation.memory import peak_resident_memory
code = main(sys.argv[2:])
with open(sys.argv[1], "w") as out:
    out.write(f"{peak_resident_memory() / 1024.0} {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}")
sys.exit(code)
"""


def _run_command(arguments: list[str], report: Path) -> tuple[float, float, float]:
    """``pneumarm`` ``arguments`` in a fresh process: (its own peak RSS, its ru_maxrss, wall) in [MB], [MB], [s]."""
    started = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-c", RUN_CHILD, str(report), *arguments],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert child.stderr is not None
    error = child.stderr.read()  # read to the end first, so that the child never blocks on a full pipe
    _, status, _ = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - started
    if child.returncode != 0:
        raise RuntimeError(f"pneumarm {arguments[0]} exited {child.returncode}: {error.decode()[-2000:]}")
    own, maxrss = report.read_text().split()
    return float(own) / 1024.0, int(maxrss) / 1024.0, wall


def long_run_memory(simulated: float) -> dict[str, float]:
    """Peak RSS of ``pneumarm run`` on an arm motion of ``simulated`` [s], as a whole fresh process.

    A 10 s run of the same motion goes first, so that numba's cache holds every kernel the run
    needs (a user's first run after installing compiles them, which costs about 100 MB more).
    The peak is the child's own ``VmHWM`` (:func:`pneumarm.simulation.memory.peak_resident_memory`),
    beside its ``ru_maxrss``, which Linux makes at least this bench's own peak at ``exec``.
    """
    with tempfile.TemporaryDirectory() as scratch:
        motion, out, report = Path(scratch) / "long.toml", Path(scratch) / "run", Path(scratch) / "peak"
        motion.write_text(LONG_MOTION.format(hold=6.0))
        _run_command(["-q", "run", str(motion), "--out", str(out)], report)
        motion.write_text(LONG_MOTION.format(hold=simulated - 4.0))
        peak, own, wall = _run_command(["-q", "run", str(motion), "--out", str(out), "--overwrite"], report)
        summary = json.loads((out / "summary.json").read_text())
        size = sum(p.stat().st_size for p in out.iterdir())
    return {"peak_rss_MB": peak, "child_ru_maxrss_MB": own, "simulated_s": summary["simulated_time_s"],
            "samples": summary["samples"], "output_MB": size / 1e6, "wall_s": wall}


VECTOR_SIZES = (1, 2, 4, 8, 16)
SINGLE_ENV_TODAY = {"single_axis": 486.0, "mm2_arm": 455.0}
"""Env-steps/s of one environment before the vector env (the Python loop, 20 ms actions): the target is 3x."""


def _env_steps_per_second(env: Any, actions: np.ndarray) -> tuple[float, float]:
    """Env-steps per second of wall time and of this process's CPU time over ``actions`` (steps, N, n)."""
    per_step = 1 if actions.ndim == 2 else actions.shape[1]
    batch = actions if actions.ndim == 3 else actions[:, None, :]
    start, cpu = time.perf_counter(), time.process_time()
    for action in (actions if actions.ndim == 2 else batch):
        env.step(action)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    count = len(actions) * per_step
    return count / wall, count / cpu


def vector_env_rates(model_name: str, sizes: tuple[int, ...], rounds: int, env_steps: int) -> dict[str, Any]:
    """Env-steps/s of one environment, N separate ones (SyncVectorEnv) and the vector env, alternating.

    The episodes run long enough that no reset falls in a timed stretch; each variant steps
    ``env_steps`` env-steps per round (``env_steps / N`` vector steps), random duties.
    """
    import gymnasium

    from pneumarm.adapters.gym_env import ENV_IDS
    from pneumarm.adapters.gym_vector_env import PneumaticArmVectorEnv, default_threads

    env_id = next(i for i, m in ENV_IDS.items() if m == model_name)
    long = {"episode_duration": 1e6}
    single = gymnasium.make(env_id, **long)
    single.reset(seed=0)
    rng = np.random.default_rng(0)
    rows = []
    try:
        for n in sizes:
            separate = gymnasium.make_vec(env_id, num_envs=n, vectorization_mode="sync", **long)
            vector = PneumaticArmVectorEnv(n, model_name, **long)
            one_thread = PneumaticArmVectorEnv(n, model_name, threads=1, **long)
            variants = {"single": single, "separate": separate, "vector": vector, "vector_1_thread": one_thread}
            for env in (separate, vector, one_thread):
                env.reset(seed=0)
            joints = single.action_space.shape[0]
            steps = max(4, env_steps // n)
            rates: dict[str, list[float]] = {f"{k}{s}": [] for k in variants for s in ("", "_cpu")}
            for env in variants.values():  # warm-up (compiles or loads the loops)
                shape = (2, joints) if env is single else (2, n, joints)
                _env_steps_per_second(env, rng.uniform(0.0, 1.0, shape))
            for _ in range(rounds):
                for name, env in variants.items():
                    count = max(4, env_steps) if env is single else steps
                    shape = (count, joints) if env is single else (count, n, joints)
                    wall, cpu = _env_steps_per_second(env, rng.uniform(0.0, 1.0, shape))
                    rates[name].append(wall)
                    rates[f"{name}_cpu"].append(cpu)
            for env in (separate, vector, one_thread):
                env.close()
            row: dict[str, Any] = {"num_envs": n, **{f"{k}_env_steps_per_s_median": statistics.median(v)
                                                    for k, v in rates.items()}}
            for name in ("separate", "vector", "vector_1_thread"):
                ratios = [a / b for a, b in zip(rates[name], rates["single"])]
                row[f"{name}_to_single_ratio_median"] = statistics.median(ratios)
                row[f"{name}_to_single_ratio_min"] = min(ratios)
            rows.append(row)
    finally:
        single.close()
    share = vector_env_gil_share(model_name, max(sizes), max(4, 4 * env_steps // max(sizes)))
    return {"model": model_name, "env_id": env_id, "action_period_s": 0.02, "threads": default_threads(),
            "gil_share": share,
            "rounds": rounds, "env_steps_per_variant": env_steps, "rows": rows,
            "single_env_today": SINGLE_ENV_TODAY[model_name],
            "target_env_steps_per_s": 3 * SINGLE_ENV_TODAY[model_name],
            "load_average_after": os.getloadavg()}


def vector_env_gil_share(model_name: str, num_envs: int, vector_steps: int) -> dict[str, float]:
    """How much of a vector step holds the GIL, and the rate Amdahl's law allows on every core.

    The vector env on one thread, in CPU time: the share spent in the compiled chunk loop (which
    releases the GIL, so threads run it in parallel) against the whole step (the rest, Python,
    runs one thread at a time). A load-independent bound for an idle machine, not a measurement.
    """
    from pneumarm.adapters.gym_vector_env import PneumaticArmVectorEnv, default_threads
    from pneumarm.simulation import native_loop

    env = PneumaticArmVectorEnv(num_envs, model_name, threads=1, episode_duration=1e6)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    joints = env.single_action_space.shape[0]
    compiled = [0.0]
    original = native_loop.chunk_function

    def timed(kernel: Any, nogil: bool = False) -> Any:
        loop = original(kernel, nogil)

        def call(*args: Any) -> None:
            start = time.thread_time()
            loop(*args)
            compiled[0] += time.thread_time() - start
        return call

    try:
        env.step(rng.uniform(0.0, 1.0, (num_envs, joints)))
        native_loop.chunk_function = timed  # type: ignore[assignment]
        start = time.thread_time()
        for _ in range(vector_steps):
            env.step(rng.uniform(0.0, 1.0, (num_envs, joints)))
        total = time.thread_time() - start
    finally:
        native_loop.chunk_function = original  # type: ignore[assignment]
        env.close()
    serial = 1.0 - compiled[0] / total
    rate = vector_steps * num_envs / total
    cores = default_threads()
    return {"num_envs": num_envs, "cpu_env_steps_per_s": rate, "gil_share": serial, "cores": cores,
            "amdahl_env_steps_per_s": rate / (serial + (1.0 - serial) / cores)}


def print_vector_env(result: dict[str, Any]) -> None:
    print(f"== vector env, {result['env_id']} ({result['action_period_s'] * 1e3:g} ms actions, "
          f"{result['threads']} threads, {result['rounds']} alternating rounds of {result['env_steps_per_variant']} "
          f"env-steps; load average now {result['load_average_after'][0]:.1f})")
    print("   N |  1 env | N separate (x1) | vector (x1) | vector 1 thread (x1) | CPU s: 1 env, vector")
    for row in result["rows"]:
        print(f"{row['num_envs']:4d} | {row['single_env_steps_per_s_median']:6,.0f} | "
              f"{row['separate_env_steps_per_s_median']:6,.0f} ({row['separate_to_single_ratio_median']:.2f}) | "
              f"{row['vector_env_steps_per_s_median']:6,.0f} ({row['vector_to_single_ratio_median']:.2f}) | "
              f"{row['vector_1_thread_env_steps_per_s_median']:6,.0f} "
              f"({row['vector_1_thread_to_single_ratio_median']:.2f})          | "
              f"{row['single_cpu_env_steps_per_s_median']:6,.0f}, {row['vector_cpu_env_steps_per_s_median']:6,.0f}")
    best = max(result["rows"], key=lambda r: r["vector_env_steps_per_s_median"])
    share = result["gil_share"]
    print(f"GIL: one thread steps {share['cpu_env_steps_per_s']:,.0f} env-steps per CPU s at N = {share['num_envs']}, "
          f"{share['gil_share']:.0%} of it in Python (holding the GIL), the rest in the compiled loop -> "
          f"Amdahl's bound on {share['cores']} idle cores {share['amdahl_env_steps_per_s']:,.0f} env-steps/s")
    print(f"target: >= {result['target_env_steps_per_s']:,.0f} env-steps/s "
          f"(3x today's {result['single_env_today']:,.0f}); "
          f"best vector env {best['vector_env_steps_per_s_median']:,.0f} at N = {best['num_envs']} "
          f"(x{best['vector_to_single_ratio_median']:.2f} the single env measured alongside)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    parser.add_argument("--quick", action="store_true", help="fewer rounds (smoke test)")
    parser.add_argument("--study", action="store_true", help="only the study speed-up (key study)")
    parser.add_argument("--closed-loop", action="store_true",
                        help="only the physics and closed-loop figures (no memory or study runs)")
    parser.add_argument("--vector-env", action="store_true",
                        help="only the env-steps/s of the Gymnasium environments (key vector_env)")
    parser.add_argument("--memory", action="store_true", help="only the memory figures")
    parser.add_argument("--study-scaling", action="store_true",
                        help="only pick_and_place studies on 1 and 2 workers (key study_scaling)")
    parser.add_argument("--cases", type=int, default=200,
                        help="cases of the large --study-scaling study (default 200; 0: only the 8-case one)")
    parser.add_argument("--convergence", type=Path, metavar="FILE",
                        help="with --study-scaling: also print the chosen steps of scripts/convergence.py --json FILE")
    parser.add_argument("--exact-step", type=float, metavar="DT",
                        help="--study-scaling at time step DT [s] with exact valve edges (key study_scaling_exact)")
    parser.add_argument("--memory-hour", action="store_true",
                        help="also the hour-long arm run's memory (key long_run_memory_1h; about 6 minutes)")
    args = parser.parse_args()
    if args.vector_env:
        return _vector_env_only(args)
    if args.study_scaling:
        return _study_scaling_only(args)
    rounds, steps, repeats = (3, 20000, 2) if args.quick else (9, 100000, 5)
    report: dict[str, object] = {"mujoco_version": mujoco.__version__}
    targets = {"physics_ratio_min_target": 0.8, "single_axis_rtf_target": 20.0, "arm_rtf_target": 10.0,
               "peak_memory_MB_target": 300.0,
               "closed_loop_to_physics_ratio_target": 0.9, "study_speedup_target": 1.8,
               "long_run_peak_memory_MB_target": 350.0, "long_run_1h_peak_memory_MB_target": 400.0}
    report["targets"] = targets
    for name in ("single_axis", "mm2_arm"):
        if args.study or name not in available_models():
            continue
        print(f"== {name}")
        entry: dict[str, object] = {}
        report[name] = entry
        if not args.memory:
            _speed(name, entry, args, rounds, steps, repeats)
            if args.closed_loop:
                continue
        memory = peak_memory(name)
        print(f"memory: 60 s simulated ({memory['samples']} samples recorded): peak RSS "
              f"{memory['peak_rss_MB']:.0f} MB (after imports {memory['import_rss_MB']:.0f} MB; target < 300 MB)")
        entry["memory"] = memory
        if name == "mm2_arm":
            long = long_run_memory(120.0 if args.quick else 1200.0)
            target = "" if args.quick else "; target <= 350 MB"
            print(f"memory: pneumarm run, {long['simulated_s'] / 60:.0f} min arm motion ({long['samples']:,} samples, "
                  f"{long['output_MB']:.0f} MB written, {long['wall_s']:.0f} s): peak RSS {long['peak_rss_MB']:.0f} MB"
                  f" (its ru_maxrss, this bench's peak folded in, {long['child_ru_maxrss_MB']:.0f} MB){target}")
            entry["long_run_memory"] = long
            if args.memory_hour:
                hour = long_run_memory(3600.0)
                print(f"memory: pneumarm run, {hour['simulated_s'] / 60:.0f} min arm motion ({hour['samples']:,} "
                      f"samples, {hour['output_MB']:.0f} MB written, {hour['wall_s']:.0f} s): peak RSS "
                      f"{hour['peak_rss_MB']:.0f} MB (its ru_maxrss {hour['child_ru_maxrss_MB']:.0f} MB); "
                      "target <= 400 MB")
                entry["long_run_memory_1h"] = hour
    if not (args.closed_loop or args.memory):
        print("== study (16-case single-axis sweep, whole commands)")
        study = study_speedup(2 if args.quick else 3)
        print_study(study)
        report["study"] = study
    report["load_average"] = os.getloadavg()
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


SCALING_TARGETS = {8: 1.8, 200: 1.9}
"""Speed-up on 2 workers over 1 wanted at 8 and 200 pick-and-place cases."""


def print_convergence(path: Path) -> dict[str, Any]:
    """The chosen time steps of a ``scripts/convergence.py --json`` report: {case: {mode: {placement: step [s]}}}."""
    report = json.loads(path.read_text())
    chosen: dict[str, Any] = {}
    for case, entry in report.items():
        seeded = "seeds" in entry
        mode = f"{entry['seeds']} seeds" if seeded else "one run"
        largest = entry.get("largest") or {}
        chosen[case] = {"mode": mode, "largest": largest, "reference_timestep": entry["reference_timestep"]}
        steps = ", ".join(f"{edges} {'none' if t is None else f'{t * 1e3:g} ms'}" for edges, t in largest.items())
        rule = "without a resolved difference" if seeded else "within the tolerance"
        print(f"convergence ({path.name}, {case}, {mode}, reference {entry['reference_timestep'] * 1e3:g} ms): "
              f"largest step {rule}, with every smaller one: {steps}")
    return chosen


def _study_scaling_only(args: argparse.Namespace) -> int:
    report: dict[str, Any] = {"mujoco_version": mujoco.__version__, "targets": SCALING_TARGETS}
    if args.convergence:
        report["convergence"] = print_convergence(args.convergence)
    extra = exact_step_settings(args.exact_step) if args.exact_step else []
    scaling = study_scaling(8, args.cases, 2 if args.quick else 3, 1 if args.cases else 0, extra)
    print_study_scaling(scaling, SCALING_TARGETS)
    report["study_scaling_exact" if extra else "study_scaling"] = scaling
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _vector_env_only(args: argparse.Namespace) -> int:
    report: dict[str, Any] = {"mujoco_version": mujoco.__version__, "load_average_before": os.getloadavg()}
    print(f"load average {report['load_average_before'][0]:.1f} on {os.cpu_count()} cores")
    sizes = (1, 2, 4) if args.quick else VECTOR_SIZES
    rounds, env_steps = (2, 60) if args.quick else (3, 200)
    single = vector_env_rates("single_axis", sizes, rounds, env_steps)
    print_vector_env(single)
    arm = vector_env_rates("mm2_arm", (1, 4) if not args.quick else (1,), rounds, env_steps)
    print_vector_env(arm)
    report["vector_env"] = {"single_axis": single, "mm2_arm": arm}
    report["load_average"] = os.getloadavg()
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _speed(name: str, entry: dict[str, object], args: argparse.Namespace, rounds: int, steps: int,
           repeats: int) -> None:
    """The physics ratio and the closed-loop figures of model ``name`` into ``entry``."""
    ratio = physics_ratio(name, rounds, steps)
    print(f"physics: pneumatic {ratio['pneumatic_steps_per_s']:,.0f} steps/s vs motor "
          f"{ratio['motor_steps_per_s']:,.0f} steps/s at dt = {ratio['timestep_s'] * 1e3:g} ms -> ratio "
          f"{ratio['ratio_median']:.2f} (min {ratio['ratio_min']:.2f}, max {ratio['ratio_max']:.2f}; "
          f"target >= 0.8); every physics feature on: {ratio['features_steps_per_s']:,.0f} steps/s -> ratio "
          f"{ratio['features_ratio_median']:.2f} (min {ratio['features_ratio_min']:.2f}; target >= 0.8); "
          f"all but the shared supply: {ratio['features_without_supply_ratio_median']:.2f}; with a tube on every "
          f"valve: {ratio['features_with_tube_ratio_median']:.2f}")
    entry["physics"] = ratio
    if name == "single_axis":
        loop = closed_loop_single_axis(repeats)
        print(f"closed loop, 25 mm step, controller at 1 kHz: {loop['real_time_factor_median']:.1f}x real "
              f"time (min {loop['real_time_factor_min']:.1f}x; target >= 20x)")
    else:
        loop = closed_loop_motion("pick_and_place", repeats)
        print(f"closed loop, pick_and_place, 5 controllers at 1 kHz: {loop['real_time_factor_median']:.1f}x "
              f"real time (min {loop['real_time_factor_min']:.1f}x; target >= 10x)")
    ratios = closed_loop_against_physics(name, rounds, 1.0 if args.quick else 3.0)
    print(f"closed loop vs physics alone ({ratios['ratio_simulated_s']:g} s simulated, alternating rounds): "
          f"native {ratios['native_real_time_factor_median']:.1f}x, Python loop "
          f"{ratios['python_real_time_factor_median']:.1f}x, physics "
          f"{ratios['physics_real_time_factor_median']:.1f}x "
          f"-> native/physics {ratios['native_to_physics_ratio_median']:.2f} (min "
          f"{ratios['native_to_physics_ratio_min']:.2f}; target >= 0.9), Python/physics "
          f"{ratios['python_to_physics_ratio_median']:.2f}; native/physics in CPU time "
          f"{ratios['native_to_physics_cpu_ratio_median']:.2f}")
    loop.update(ratios)
    entry["closed_loop"] = loop
    featured = closed_loop_against_physics(name, rounds, 1.0 if args.quick else 3.0, features=True)
    print(f"closed loop vs physics alone, every physics feature on: native "
          f"{featured['native_real_time_factor_median']:.1f}x, physics "
          f"{featured['physics_real_time_factor_median']:.1f}x "
          f"-> native/physics {featured['native_to_physics_ratio_median']:.2f} (min "
          f"{featured['native_to_physics_ratio_min']:.2f}; target >= 0.9); in CPU time "
          f"{featured['native_to_physics_cpu_ratio_median']:.2f}")
    entry["closed_loop_features"] = featured


if __name__ == "__main__":
    sys.exit(main())
