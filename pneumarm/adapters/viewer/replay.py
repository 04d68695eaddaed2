"""Replays of recorded runs as meshcat animations (play, pause, scrub), live or as one HTML file.

A replay shows a :class:`RecordedRun`: made in memory from a run's recording and summary
(:meth:`RecordedRun.from_recording`), or read by :func:`load_run` from a run folder
(``docs/run-format.md``, through :func:`pneumarm.load_run`): its summary names the model (a
folder under ``models/``), its time series holds ``time`` (N,) [s], ``qpos`` (N, nq) (the full
qpos of the model's MJCF scene) and, per pneumatic joint ``j``, ``j.command`` [m|rad],
``j.pressure`` [Pa] and ``j.valve`` (1 supply, 0 exhaust).

The page shows the overlay of :mod:`pneumarm.adapters.viewer.hud`: the model and motion as title, the
simulated time and per joint the position, error, pressure and valve of the frame shown.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pneumarm.adapters.viewer import hud
from pneumarm.adapters.viewer._iframe import iframe
from pneumarm.adapters.viewer._models import model_files, pressure_ranges
from pneumarm.adapters.viewer.scene import ArmScene
from pneumarm.adapters.viewer.server import MeshcatSession, meshcat_animation
from pneumarm.errors import ParameterError
from pneumarm.model.joint_kind import display_unit
from pneumarm.simulation.recording import Recording
from pneumarm.simulation.runfolder import load_run as load_saved_run

__all__ = ["RecordedRun", "Replay", "animation_frame_indices", "export_html", "load_run", "replay", "replay_html"]

DEFAULT_FPS = 30
_WAIT_POLL_S = 0.5


@dataclass(frozen=True, kw_only=True)
class RecordedRun:
    """The parts of a recorded run that a replay shows.

    Attributes:
        folder: The run folder.
        model: Model name (from ``summary.json``).
        time: Sample times in [s], shape (N,).
        qpos: Full MuJoCo qpos per sample, shape (N, nq).
        joints: Pneumatic joints (those with a ``<joint>.pressure`` column).
        pressure, command, valve: Per joint, shape (N,): [Pa], [m|rad], 1 supply / 0 exhaust.
        motion: Name of the motion (from ``summary.json``; "" if not known).
        goal: Per joint, shape (N,): the target of the move in progress [m|rad] (from the summary's
            moves; the command between moves), where the ghost is drawn. Empty: the command.
        valves: Per joint with a valve circuit beyond the paper's, each valve's recorded state
            (``<joint>.valve_<valve>``, docs/run-format.md) by valve name, shape (N,): one lamp each.
        pressure2: Chamber-2 pressure [Pa] per joint whose circuit gives it a state, shape (N,).
    """

    folder: Path | None
    model: str
    time: np.ndarray
    qpos: np.ndarray
    joints: tuple[str, ...]
    pressure: dict[str, np.ndarray]
    command: dict[str, np.ndarray]
    valve: dict[str, np.ndarray]
    motion: str = ""
    goal: dict[str, np.ndarray] = field(default_factory=dict)
    valves: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    pressure2: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_recording(cls, recording: Recording, summary: Mapping[str, Any], folder: str | Path | None = None
                       ) -> RecordedRun:
        """The replay's view of a run held in memory.

        Args:
            recording: A :class:`pneumarm.simulation.recording.Recording` (``times``, ``qpos``, ``joints``,
                ``signal(name, joint)``).
            summary: The run's summary (``"model"``, optionally ``"motion"``).
            folder: Where the run is stored, if anywhere.

        Raises:
            ParameterError: if the summary names no model or the recording is empty.
        """
        if "model" not in summary:
            raise ParameterError("summary: no 'model' entry")
        if recording.size == 0:
            raise ParameterError("recording: no samples (size 0)")
        return cls._of(recording, summary, None if folder is None else Path(folder), copy=True)

    @classmethod
    def _of(cls, recording: Recording, summary: Mapping[str, Any], folder: Path | None, *, copy: bool
            ) -> RecordedRun:
        """The replay's columns of ``recording`` (copied, if ``copy``, so that later changes to it do not show)."""
        def column(values: np.ndarray) -> np.ndarray:
            return np.array(values, dtype=np.float64) if copy else np.asarray(values, dtype=np.float64)

        joints = tuple(recording.joints)
        time = column(recording.times)
        command = {j: column(recording.signal("command", j)) for j in joints}
        circuit = {j: recording.circuit_signals(j) for j in joints}
        valves = {j: {name.removeprefix("valve_"): column(recording.signal(name, j)) for name in names
                      if name.startswith("valve_")} for j, names in circuit.items() if names}
        pressure2 = {j: column(recording.signal("pressure2", j)) for j, names in circuit.items()
                     if "pressure2" in names}
        return cls(valves=valves, pressure2=pressure2, folder=folder, model=str(summary["model"]),
                   motion=str(summary.get("motion") or ""),
                   time=time, qpos=column(recording.qpos), joints=joints, command=command,
                   pressure={j: column(recording.signal("pressure", j)) for j in joints},
                   valve={j: column(recording.signal("valve", j)) for j in joints},
                   goal=move_goals(time, command, summary.get("moves") or ()))

    def _repr_html_(self) -> str:
        """The replay inline, as :func:`pneumarm.adapters.viewer.embed_html` makes it (Jupyter shows it)."""
        page, _ = replay_html(self, fps=float(DEFAULT_FPS))
        return iframe(page)


def move_goals(time: np.ndarray, command: Mapping[str, np.ndarray], moves: Any) -> dict[str, np.ndarray]:
    """Per joint and sample, the target of the move in progress [m|rad], else the command.

    Args:
        time: Sample times in [s], shape (N,).
        command: Commanded x_d per joint, shape (N,) (NaN while not position-controlled).
        moves: ``summary["moves"]``: dicts with ``t_start_s``, ``t_end_s`` and per joint a
            ``target`` under ``joints``.
    """
    goals = {j: np.array(c, dtype=np.float64) for j, c in command.items()}
    for move in moves:
        try:
            start, end = float(move["t_start_s"]), float(move["t_end_s"])
            targets = {j: float(r["target"]) for j, r in move["joints"].items()}
        except (KeyError, TypeError, ValueError):
            continue  # not a move entry this viewer understands: the ghost follows the command there
        during = (time >= start - 1e-12) & (time < end - 1e-12)
        for joint, target in targets.items():
            if joint in goals:
                goals[joint][during & np.isfinite(goals[joint])] = target
    return goals


def load_run(run_dir: str | Path, fps: float | None = None) -> RecordedRun:
    """Read the parts of a run folder a replay shows (through :func:`pneumarm.load_run`).

    Args:
        run_dir: The run folder.
        fps: If given, keep only the samples an animation at this frame rate shows (and the
            last), read row group by row group: a replay of a long run then holds its frames,
            not the whole run. The animation built from them is the same.

    Raises:
        ParameterError: if the folder is not a complete recorded run or holds no samples.
    """
    saved = load_saved_run(run_dir)
    rec = saved.recording
    if rec.size == 0:
        raise ParameterError(f"{rec.path}: holds no samples: nothing to replay")
    if fps is not None:
        shown = np.unique(np.append(animation_frame_indices(rec.times, fps), rec.size - 1))
        rec.clear_cache()
        rec = rec.take(shown)
    return RecordedRun._of(rec, saved.summary, saved.folder, copy=False)


def animation_frame_indices(time: np.ndarray, fps: float = DEFAULT_FPS) -> np.ndarray:
    """Sample shown in each animation frame: the last sample at or before ``time[0] + k / fps``.

    There are ``floor(duration * fps) + 1`` frames, the first at the first sample.
    """
    if not fps > 0.0:
        raise ParameterError(f"fps = {fps!r}: must be > 0")
    time = np.asarray(time, dtype=np.float64)
    duration = float(time[-1] - time[0])
    # A duration a rounding error short of a whole frame still gets that frame.
    count = math.floor(duration * fps + 1e-9) + 1
    frame_times = time[0] + np.arange(count) / fps
    indices: np.ndarray = np.clip(np.searchsorted(time, frame_times + 1e-9, side="right") - 1, 0, len(time) - 1)
    return indices


@dataclass
class Replay:
    """A replay loaded into a meshcat server: open ``web_url``, then play, pause and scrub.

    Attributes:
        session: The server holding the animation (closed by :meth:`close` if the replay started it).
        scene: The arm's scene.
        run: The recorded run.
        frames: Number of animation frames.
        fps: Animation frame rate in [1/s].
    """

    session: MeshcatSession
    scene: ArmScene
    run: RecordedRun
    frames: int
    fps: float
    owns_session: bool = True

    @property
    def web_url(self) -> str:
        return self.session.web_url

    @property
    def duration(self) -> float:
        """Length of the animation in [s]."""
        return (self.frames - 1) / self.fps

    def close(self) -> None:
        if self.owns_session:
            self.session.close()

    def __enter__(self) -> Replay:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _frame_state(run: RecordedRun, i: int) -> tuple[dict[str, float], dict[str, bool], dict[str, float]]:
    pressures = {j: float(run.pressure[j][i]) for j in run.joints}
    valves = {j: bool(run.valve[j][i] > 0.5) for j in run.joints}
    # NaN: the joint is not position-controlled then (a gripper gripping); its ghost follows it.
    goal = run.goal or run.command
    targets = {j: float(goal[j][i]) for j in run.joints if j in goal and np.isfinite(goal[j][i])}
    return pressures, valves, targets


def _frame_valves(run: RecordedRun, i: int) -> dict[str, dict[str, float]]:
    """Each valve's state at sample ``i`` of the joints with several valves."""
    return {j: {valve: float(states[i]) for valve, states in named.items()} for j, named in run.valves.items()}


def _build_animation(scene: ArmScene, run: RecordedRun, indices: np.ndarray, fps: float) -> Any:
    animation = meshcat_animation.Animation(default_framerate=fps)
    prefix = scene.prefix
    for frame, i in enumerate(indices):
        pressures, valves, targets = _frame_state(run, int(i))
        with animation.at_frame(scene.visualizer, frame) as keyframe:
            for link, pose in scene.link_poses(run.qpos[i]).items():
                keyframe[f"{prefix}/{link}"].set_transform(pose)
            for body, pose in scene.world_body_poses(run.qpos[i]).items():
                keyframe[f"{prefix}_world/{body}"].set_transform(pose)
            for link, pose in scene.target_poses(targets).items():
                keyframe[f"{prefix}_target/{link}"].set_transform(pose)
            for path, rgb in scene.pneumatic_colors(pressures, valves, _frame_valves(run, int(i))).items():
                # Colour tracks animate the mesh itself, the '<object>' child of a visual's node.
                keyframe[f"{path}/<object>"].set_property("material.color", "color", [float(c) for c in rgb])
    return animation


def _load_replay(session: MeshcatSession, run: RecordedRun, model: str | Path | None, fps: float,
                 play: bool) -> tuple[ArmScene, int]:
    files = model_files(run.model if model is None else model)
    if files.mjcf is None:
        raise ParameterError(f"model {files.name!r}: a replay needs the MJCF scene the run's qpos belongs to")
    ranges = pressure_ranges(files.pneumatics) if files.pneumatics is not None else {}
    missing = [j for j in run.joints if j not in ranges]
    if missing:
        raise ParameterError(f"run joints {missing}: not in {files.name}'s pneumatics.toml "
                             f"(has {list(ranges)})")
    scene = ArmScene(session.visualizer, files.urdf, mjcf=files.mjcf,
                     pressure_ranges={j: ranges[j] for j in run.joints},
                     valves={j: tuple(named) for j, named in run.valves.items()})
    if scene.model is not None and run.qpos.shape[1] != scene.model.nq:
        raise ParameterError(f"run qpos has {run.qpos.shape[1]} columns, "
                             f"{files.mjcf.name} has nq = {scene.model.nq}")
    indices = animation_frame_indices(run.time, fps)
    # Frame the whole run: the arm at every tenth frame (and the scene's other bodies).
    scene.frame_camera(configurations=[run.qpos[i] for i in indices[::10]] + [run.qpos[indices[-1]]])
    scene.show(run.qpos[indices[0]], *_frame_state(run, int(indices[0])), _frame_valves(run, int(indices[0])))
    animation = _build_animation(scene, run, indices, fps)
    session.visualizer.set_animation(animation, play=play, repetitions=1)
    _send_overlay(session, scene, run, indices, fps, files.name)
    return scene, len(indices)


def _send_overlay(session: MeshcatSession, scene: ArmScene, run: RecordedRun, indices: np.ndarray, fps: float,
                  model_name: str) -> None:
    """The page title and the readout of every animation frame."""
    joints = scene.readout_joints
    title = f"pneumarm · {model_name}" + (f": {run.motion}" if run.motion else "") + " (replay)"
    hud.send_layout(session.visualizer, title=title,
                    subtitle=f"recorded run, {len(indices)} frames at {fps:g} fps, {run.time[-1] - run.time[0]:.2f} s",
                    joints=[(j, scene.joint_kind(j)) for j in joints], pressure_ranges=scene.pressure_ranges)
    assert scene.model is not None
    series: dict[str, dict[str, np.ndarray]] = {}
    for joint in joints:
        scale, _ = display_unit(scene.joint_kind(joint))
        address = int(scene.model.jnt_qposadr[scene.model.joint(joint).id])
        position = run.qpos[indices, address]
        command = run.command[joint][indices] if joint in run.command else np.full(len(indices), np.nan)
        series[joint] = {
            "position": np.round(scale * position, 4),
            "error": np.round(scale * (command - position), 4),
            "pressure_kpa": np.round(run.pressure[joint][indices] / 1e3, 2) if joint in run.pressure
            else np.full(len(indices), np.nan),
            "valve": run.valve[joint][indices] > 0.5 if joint in run.valve else np.zeros(len(indices), bool),
        }
        if joint in run.pressure2:  # chamber 2 with its own pressure: its readout beside chamber 1's
            series[joint]["pressure2_kpa"] = np.round(run.pressure2[joint][indices] / 1e3, 2)
        if joint in run.valves:  # several valves: where each chamber is connected
            named = run.valves[joint]
            series[joint]["valve_text"] = np.array(
                [hud.valve_text({valve: float(states[i]) for valve, states in named.items()}) for i in indices])
    hud.send_timeline(session.visualizer, fps, run.time[indices], series)


def replay(run_dir: str | Path | RecordedRun, *, session: MeshcatSession | None = None, model: str | Path | None = None,
           fps: float = DEFAULT_FPS, play: bool = True, open_browser: bool = False,
           wait: bool = False) -> Replay:
    """Load a recorded run into a meshcat server as an animation.

    Args:
        run_dir: The run folder (``summary.json``, ``timeseries.parquet``), or a
            :class:`RecordedRun` (e.g. :meth:`RecordedRun.from_recording` of a run in memory).
        session: Server to use (default: start one; the returned replay then owns it).
        model: Model name or folder (default: the run's ``summary.json`` entry).
        fps: Animation frame rate in [1/s]; the time series is subsampled to it.
        play: Start playing as soon as a browser shows the page (meshcat scrubs only an
            animation that was started: with False, press play first).
        open_browser: Also open the page in the user's web browser.
        wait: Print the page's address and serve it until Ctrl-C (or until the server dies),
            then close the replay (for command-line use).

    Returns:
        The loaded replay; keep it (and the process) alive while the page is in use, then close
        it. With ``wait``, the replay is already closed.

    Raises:
        ViewerError: with ``wait``, if the server dies while serving.
    """
    run = run_dir if isinstance(run_dir, RecordedRun) else load_run(run_dir, fps=fps)
    owns = session is None
    session = MeshcatSession() if session is None else session
    try:
        scene, frames = _load_replay(session, run, model, fps, play)
    except BaseException:
        if owns:
            session.close()
        raise
    result = Replay(session=session, scene=scene, run=run, frames=frames, fps=fps, owns_session=owns)
    if open_browser:
        session.open_browser()
    if wait:
        with result:
            try:
                print(f"replay of {run.folder or run.model} ({frames} frames at {fps:g} fps): {session.web_url}  "
                      "(Ctrl-C to stop)", flush=True)
                while True:
                    time.sleep(_WAIT_POLL_S)
                    session.check_server()
            except KeyboardInterrupt:
                pass
    return result


def replay_html(run: str | Path | RecordedRun, *, model: str | Path | None = None,
                fps: float = DEFAULT_FPS) -> tuple[str, Replay]:
    """A recorded run as one self-contained HTML page (opens from disk, no server, no network).

    Returns:
        The page and the replay it shows (its session is already closed).
    """
    with replay(run, model=model, fps=fps, play=True) as loaded:
        page = loaded.session.static_html()
    return page, loaded


def export_html(run_dir: str | Path | RecordedRun, html_path: str | Path, *, model: str | Path | None = None,
                fps: float = DEFAULT_FPS) -> Replay:
    """Write a recorded run (a folder or a :class:`RecordedRun`) as one self-contained HTML file.

    The file opens from disk with no server and no network.

    Returns:
        The replay that was exported (its session is already closed); ``frames`` is the number
        of animation frames in the file.

    Raises:
        ParameterError: if ``html_path`` cannot be written (checked before the replay is
            built) or ``run_dir`` is not a recorded run.
    """
    path = Path(html_path)
    temporary = path.with_name(f".{path.name}.pneumarm-tmp")
    try:  # before the replay is built, so that a bad path fails at once
        if path.is_dir():
            raise IsADirectoryError(21, "is a folder")
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary.write_bytes(b"")
    except OSError as error:
        raise ParameterError(f"html_path = {str(path)!r}: cannot be written: {error.strerror or error}") from None
    try:
        html, loaded = replay_html(run_dir, model=model, fps=fps)
        temporary.write_text(html, encoding="utf-8")
        temporary.replace(path)
    except OSError as error:
        raise ParameterError(f"html_path = {str(path)!r}: cannot be written: {error.strerror or error}") from None
    finally:
        temporary.unlink(missing_ok=True)
    return loaded
