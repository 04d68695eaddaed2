"""Time the demo's MP4 with the video defaults against the earlier settings, side by side.

The earlier settings: the model's 4x anti-aliasing, floor reflections and x264's "medium" preset.
Both variants render the same frames (the pick-and-place demo at 30 fps, 640x480) in turn, so that
the machine's load affects both alike; the ratio is the figure to quote.

    python scripts/bench_render.py [--rounds 2]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from pneumarm.adapters.render import render_video
from pneumarm.experiment.run import run_motion

VARIANTS = {
    "defaults": {},
    "earlier": {"samples": None, "reflections": True, "preset": "medium"},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    result = run_motion("pick_and_place", None, progress=None)
    rec, model = result.recording, result.model.model
    times: dict[str, list[float]] = {name: [] for name in VARIANTS}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.rounds):
            for name, options in VARIANTS.items():
                start = time.perf_counter()
                render_video(model, rec.times, rec.qpos[: rec.size], Path(folder) / f"{name}.mp4", **options)
                times[name].append(time.perf_counter() - start)
                print(f"{name:9s} {times[name][-1]:6.1f} s", flush=True)
    median = {name: statistics.median(values) for name, values in times.items()}
    frames = round((rec.times[-1] - rec.times[0]) * 30)
    print(f"demo MP4, {frames} frames 640x480: defaults {median['defaults']:.1f} s, earlier settings "
          f"{median['earlier']:.1f} s, ratio {median['earlier'] / median['defaults']:.1f}x")


if __name__ == "__main__":
    main()
