"""Recorded runs shown inline in Jupyter: the replay page embedded in an ``<iframe srcdoc>``.

The embedded page is the self-contained replay of :func:`pneumarm.adapters.viewer.replay_html` (meshcat's
viewer, the scene, the animation and the overlay, all inline): it needs no server once made, and
no network, so a saved notebook keeps working.
"""

from __future__ import annotations

import html
from typing import Any

from pneumarm.errors import ParameterError

__all__ = ["IFRAME_HEIGHT_PX", "embed_html", "iframe"]

IFRAME_HEIGHT_PX = 560


def iframe(page: str, height_px: int = IFRAME_HEIGHT_PX) -> str:
    """An ``<iframe>`` that holds ``page`` (a whole HTML document) in its ``srcdoc`` attribute."""
    if not (isinstance(height_px, int) and height_px > 0):
        raise ParameterError(f"height_px = {height_px!r}: must be a positive integer")
    return (f'<iframe srcdoc="{html.escape(page, quote=True)}" style="width: 100%; height: {height_px}px; '
            'border: 0;" sandbox="allow-scripts" title="pneumarm replay"></iframe>')


def embed_html(run: Any, fps: float = 30.0, height_px: int = IFRAME_HEIGHT_PX) -> str:
    """The replay of ``run`` (a :class:`~pneumarm.adapters.viewer.RecordedRun` or a run folder) as an iframe."""
    from pneumarm.adapters.viewer.replay import replay_html

    page, _ = replay_html(run, fps=fps)
    return iframe(page, height_px)
