"""A live meshcat view of a running simulation, paced by the wall clock.

The simulator calls :meth:`LiveViewer.update` every frame of simulated time (about 1/30 s). The
viewer holds each frame until its wall-clock time (simulated time divided by ``speed``) has come,
and drops frames that come too late, so the view never lags behind the simulation.
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pneumarm.adapters.viewer import hud
from pneumarm.adapters.viewer._models import model_files
from pneumarm.adapters.viewer._models import pressure_ranges as read_pressure_ranges
from pneumarm.adapters.viewer.scene import ArmScene, JointValues
from pneumarm.adapters.viewer.scene import qpos_by_joint as joint_positions
from pneumarm.adapters.viewer.server import MeshcatSession
from pneumarm.errors import ParameterError

if TYPE_CHECKING:  # the viewer imports the simulation core only when it observes a run
    from pneumarm.motion.trajectory import Trajectory
    from pneumarm.simulation.simulator import Simulator

__all__ = ["FramePacer", "LiveViewer", "open_live_viewer"]


@dataclass
class FramePacer:
    """Decides when a frame of simulated time is shown: on time, late, or dropped.

    Args:
        speed: Simulated seconds per wall-clock second (``math.inf``: no pacing).
        max_lag_s: A frame later than this in [s] of wall time is dropped.
        max_gap_s: If no frame was shown for this long in [s], the next one is shown anyway and
            the clock re-anchored (the simulation runs slower than ``speed``).
        clock: Wall clock in [s].
        sleep: Waits the given [s].
    """

    speed: float = 1.0
    max_lag_s: float = 0.05
    max_gap_s: float = 0.25
    clock: Callable[[], float] = wallclock.monotonic
    sleep: Callable[[float], None] = wallclock.sleep

    def __post_init__(self) -> None:
        if not self.speed > 0.0:
            raise ParameterError(f"FramePacer.speed = {self.speed!r}: must be > 0 (math.inf: no pacing)")
        if not self.max_lag_s > 0.0:
            raise ParameterError(f"FramePacer.max_lag_s = {self.max_lag_s!r} s: must be > 0")
        if not self.max_gap_s >= self.max_lag_s:
            raise ParameterError(f"FramePacer.max_gap_s = {self.max_gap_s!r} s: must be >= max_lag_s "
                                 f"({self.max_lag_s!r} s)")
        self.reset()

    def reset(self) -> None:
        """Forget the clock anchor: the next frame is shown at once."""
        self._anchor: tuple[float, float] | None = None
        self._last_sim: float = -math.inf
        self._last_shown: float = -math.inf
        self.shown = 0
        self.dropped = 0

    def wait(self, sim_time: float) -> bool:
        """Wait until ``sim_time`` [s] is due; False if the frame is too late and should be dropped."""
        now = self.clock()
        if self._anchor is None or sim_time < self._last_sim or math.isinf(self.speed):
            self._anchor = (sim_time, now)
        self._last_sim = sim_time
        anchor_sim, anchor_wall = self._anchor
        due = anchor_wall + (sim_time - anchor_sim) / self.speed
        if now < due:
            self.sleep(due - now)
        elif now - due > self.max_lag_s:
            if now - self._last_shown < self.max_gap_s:
                self.dropped += 1
                return False
            self._anchor = (sim_time, now)
        self._last_shown = self.clock()
        self.shown += 1
        return True


class LiveViewer:
    """A meshcat server and the arm's scene, updated from a running simulation.

    Args:
        model: A model name under ``models/`` (e.g. ``"mm2_arm"``), a model folder, or a URDF path.
            The model's MJCF scene and ``pneumatics.toml`` are used when present.
        speed: Simulated seconds shown per wall-clock second (``math.inf``: as fast as it comes).
        session: An open :class:`MeshcatSession` to draw into (not closed by :meth:`close`);
            default: start one.
        pressure_ranges: (atmospheric, supply) pressure in [Pa] per pneumatic joint; default:
            from the model's ``pneumatics.toml``.
        pacer: Frame timing (default ``FramePacer(speed)``).
        motion: Name of the motion shown, for the page title ("" if none).
        scene_options: Passed on to :class:`ArmScene` (``actuator_visuals``, ``tool_links``).
    """

    def __init__(self, model: str | Path, speed: float = 1.0, *, session: MeshcatSession | None = None,
                 pressure_ranges: Mapping[str, tuple[float, float]] | None = None,
                 pacer: FramePacer | None = None, motion: str = "", **scene_options: Any) -> None:
        files = model_files(model)
        if pressure_ranges is None:
            pressure_ranges = {} if files.pneumatics is None else read_pressure_ranges(files.pneumatics)
        self.pacer = pacer if pacer is not None else FramePacer(speed=speed)
        self._owns_session = session is None
        self._trajectory: Trajectory | None = None
        self.session = MeshcatSession() if session is None else session
        try:
            self.scene = ArmScene(self.session.visualizer, files.urdf, mjcf=files.mjcf,
                                  pressure_ranges=pressure_ranges, **scene_options)
            self.scene.frame_camera()
            self.title = f"pneumarm · {files.name}" + (f": {motion}" if motion else "")
            speed_text = "as fast as simulated" if math.isinf(self.pacer.speed) else f"speed {self.pacer.speed:g}x"
            hud.send_layout(self.session.visualizer, title=self.title,
                            subtitle=f"live simulation, {speed_text}",
                            joints=[(j, self.scene.joint_kind(j)) for j in self.scene.readout_joints],
                            pressure_ranges=self.scene.pressure_ranges)
        except BaseException:
            self.close()
            raise

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Show each move's target as the ghost (a :class:`pneumarm.motion.trajectory.Trajectory`).

        Without a trajectory, :meth:`observe` shows the reference of the moment, which leads the
        arm only by its tracking lag. ``run_motion`` calls this for an observer that has it.
        """
        self._trajectory = trajectory

    def __call__(self, simulator: Simulator) -> bool:
        """Same as :meth:`observe` (a viewer can be passed as ``observer`` itself)."""
        return self.observe(simulator)

    @property
    def web_url(self) -> str:
        """Address of the viewer page (loopback)."""
        return self.session.web_url

    @property
    def url(self) -> str:
        """Same as :attr:`web_url`."""
        return self.session.web_url

    def update(self, time: float, qpos_by_joint: JointValues, pressures: Mapping[str, float] | None = None,
               valve_open: Mapping[str, bool] | None = None,
               targets: Mapping[str, float] | None = None, goals: Mapping[str, float] | None = None, *,
               valve_states: Mapping[str, Mapping[str, float]] | None = None,
               pressures2: Mapping[str, float] | None = None) -> bool:
        """Show one frame when it is due (blocks until then); returns False if it was dropped.

        Args:
            time: Simulated time in [s].
            qpos_by_joint: Joint positions by name in [m] or [rad] (a free joint: its 7-vector),
                or the full MuJoCo ``qpos`` of the model's MJCF scene (also poses the object).
            pressures: Chamber-1 pressure in [Pa] per pneumatic joint.
            valve_open: Per pneumatic joint, True while the valve connects chamber 1 to the supply.
            targets: Commanded position x_d per joint in [m] or [rad]: the readout's error is
                x_d - x.
            goals: Where the ghost is drawn, per joint in [m] or [rad] (e.g. the target of the
                move in progress); default: ``targets``.
            valve_states: Per joint with several valves (the scene's ``valves``), each valve's
                state (:func:`~pneumarm.adapters.viewer.scene.valve_color`).
            pressures2: Chamber-2 pressure in [Pa] per joint whose chamber 2 has its own state
                (the readout shows it after chamber 1's).
        """
        if not self.pacer.wait(time):
            return False
        ghost = targets if goals is None else {**(targets or {}), **goals}
        self.scene.show(qpos_by_joint, pressures, valve_open, ghost, valve_states)
        positions = {j: self.scene.configuration[j] for j in self.scene.readout_joints
                     if j in self.scene.configuration}
        kinds = {j: self.scene.joint_kind(j) for j in self.scene.readout_joints}
        rows = hud.joint_rows(kinds, positions, targets or {}, pressures or {}, valve_open or {})
        for joint, pressure in (pressures2 or {}).items():
            if joint in rows:
                rows[joint]["pressure2_kpa"] = float(pressure) / 1e3
        for joint, states in (valve_states or {}).items():
            if joint in rows:
                rows[joint]["valve_text"] = hud.valve_text(states)
        hud.send_state(self.session.visualizer, time, rows)
        return True

    def observe(self, simulator: Simulator) -> bool:
        """Show the current state of a running ``pneumarm.simulation.simulator.Simulator`` (an observer).

        Pass it as ``Simulator.run(..., observer=viewer.observe)``. Reads the simulator's time,
        ``data.qpos`` (by joint name, through the simulator's own model), chamber pressures, PWM
        duties (valve state at the current carrier phase) and reference positions (of the joints
        under position control; with :meth:`set_trajectory`, the target of the move in progress).

        Returns:
            False if the frame was dropped (see :meth:`update`).
        """
        from pneumarm.control.protocol import MODE_POSITION  # the viewer needs the core only when observing it
        from pneumarm.physics.pwm import valve_is_open

        time = float(simulator.time)
        shown = [j for j in simulator.joints if j in self.scene.pressure_ranges]
        index = {j: k for k, j in enumerate(simulator.joints)}
        pressure, duty = simulator.chamber_pressures(), simulator.valve_duty
        periods = {j: simulator.pneumatic.parameters[j].pwm_period for j in shown}
        valves = {j: valve_is_open(time, float(duty[index[j]]), periods[j]) for j in shown}
        # A circuit beyond the paper's: a lamp per valve (the run's circuits may differ from the model files').
        states = {j: named for j, named in simulator.valve_states().items() if j in self.scene.pressure_ranges}
        self.scene.set_valves({j: tuple(states.get(j, ())) for j in shown})
        second = simulator.chamber2_pressures()
        pressures2 = {j: float(second[index[j]]) for j in states}
        # A joint under force control (a gripper gripping) has no position target: no ghost, no error.
        reference = simulator.reference
        targets = {j: float(reference.position[index[j]]) for j in simulator.joints
                   if j in self.scene.configuration and int(reference.mode[index[j]]) == MODE_POSITION}
        goals = None
        if self._trajectory is not None:
            segment_targets = self._trajectory.segment_at(time).targets
            goals = {j: float(segment_targets[j]) for j in targets if j in segment_targets}
        # Only a circuit's joints pass the keywords: an update() of an earlier signature keeps working.
        positions, pressures = joint_positions(simulator.model, simulator.data.qpos), {
            j: float(pressure[index[j]]) for j in shown}
        if states:
            return self.update(time, positions, pressures, valves, targets, goals, valve_states=states,
                               pressures2=pressures2)
        return self.update(time, positions, pressures, valves, targets, goals)

    def open_browser(self) -> None:
        """Open the viewer page in the user's web browser."""
        self.session.open_browser()

    def close(self) -> None:
        """Stop the server if this viewer started it."""
        if self._owns_session:
            self.session.close()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_live_viewer(model_name: str | Path, speed: float = 1.0, open_browser: bool = False,
                     motion: str = "") -> LiveViewer:
    """Start a meshcat server with the model drawn, ready for :meth:`LiveViewer.update` calls.

    Args:
        model_name: Model name under ``models/`` (e.g. ``"mm2_arm"``), model folder, or URDF path.
        speed: Simulated seconds per wall-clock second (1: real time).
        open_browser: Also open the page in the user's web browser.
        motion: Name of the motion shown, for the page title.

    Returns:
        The viewer; its ``web_url`` is the page to open. Close it (or use it as a context
        manager) to stop the server.
    """
    viewer = LiveViewer(model_name, speed=speed, motion=motion)
    if open_browser:
        viewer.open_browser()
    return viewer
