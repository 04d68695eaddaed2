"""Meshcat views of pneumarm arms: live during a run, replays of recorded runs, exported HTML.

A thin adapter outside the simulation core (nothing in the core imports it):

* :class:`MeshcatSession`: a meshcat server owned by this process (loopback only, stopped on
  close, at exit and on SIGTERM, with timeouts instead of hangs).
* :class:`ArmScene`: the URDF's links posed by yourdfpy forward kinematics, the MJCF scene's
  table and object, actuator links tinted by chamber pressure, valve lamps, the target ghost.
* :func:`open_live_viewer` / :class:`LiveViewer`: per-frame updates paced by the wall clock.
* :func:`replay` / :func:`export_html` / :func:`replay_html`: recorded runs as meshcat animations
  (from a run folder or from a run in memory, :meth:`RecordedRun.from_recording`).
* :func:`embed_html`: a replay inline in Jupyter (``RecordedRun._repr_html_``).
* Every page shows an overlay (:mod:`pneumarm.adapters.viewer.hud`): title, colour bar, readout, time.
"""

from pneumarm.adapters.viewer.live import FramePacer, LiveViewer, open_live_viewer
from pneumarm.adapters.viewer.notebook import embed_html
from pneumarm.adapters.viewer.replay import (
    RecordedRun,
    Replay,
    animation_frame_indices,
    export_html,
    load_run,
    replay,
    replay_html,
)
from pneumarm.adapters.viewer.scene import ArmScene, pressure_color
from pneumarm.adapters.viewer.server import MeshcatSession, ViewerError, decode_static_html

__all__ = [
    "ArmScene",
    "FramePacer",
    "LiveViewer",
    "MeshcatSession",
    "RecordedRun",
    "Replay",
    "ViewerError",
    "animation_frame_indices",
    "decode_static_html",
    "embed_html",
    "export_html",
    "load_run",
    "open_live_viewer",
    "pressure_color",
    "replay",
    "replay_html",
]
