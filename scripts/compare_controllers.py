"""Compare the shipped controllers on the same arm motions; prints a Markdown table.

Controllers: the paper's cascade, the cascade with the arm's options beyond the paper
(``[cascade_options]`` of models/mm2_arm/pneumatics.toml) and the sliding-mode controller.

Every motion runs time-scaled to the capability bound (so all controllers see the same, feasible
reference). Per motion and controller: worst |error| of the slide and hinge joints at the end of
their settling windows, the longest settle time (after the move's end), air drawn, valve
switches, and how many moves missed their tolerance.

    python scripts/compare_controllers.py [--random N]
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from pneumarm_controllers import PwmCascadeController, SlidingModeController

from pneumarm.experiment.run import cascade_options
from pneumarm.model.loader import load_model
from pneumarm.testing import random_arm_motion, simulate

MOTIONS = ["step_base_yaw", "step_lift", "step_extend", "step_wrist_roll", "coordinated", "pick_and_place"]
CONTROLLERS = {
    "pwm_cascade (paper)": lambda: PwmCascadeController(),
    "pwm_cascade, arm options": lambda: PwmCascadeController(**cascade_options(load_model("mm2_arm"))),
    "sliding_mode": lambda: SlidingModeController(),
}


def row(summary: dict[str, Any]) -> list[str]:
    records = [r for move in summary["moves"] for r in move["joints"].values()]
    slide = max((abs(r["error"]) * 1e3 for r in records if r["unit"] == "m"), default=0.0)
    hinge = max((math.degrees(abs(r["error"])) for r in records if r["unit"] == "rad"), default=0.0)
    settles = [r["settle_s"] for r in records]
    settle = "never" if any(s is None for s in settles) else f"{max(settles):.2f}"
    missed = sum(not r["passed"] for r in records)
    return [f"{slide:.3f}", f"{hinge:.3f}", settle, f"{summary['air_consumed_total_kg'] * 1e3:.2f}",
            str(sum(summary["valve_switches"].values())), f"{missed}/{len(records)}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=3, help="also this many seeded random workspace motions")
    args = parser.parse_args()
    motions: list[Any] = list(MOTIONS) + [random_arm_motion(seed) for seed in range(1, args.random + 1)]
    print("| motion | controller | worst error mm | worst error deg | worst settle s | air g | valve switches "
          "| moves missed |")
    print("|---|---|---|---|---|---|---|---|")
    for motion in motions:
        name = motion if isinstance(motion, str) else motion.source
        for label, make in CONTROLLERS.items():
            summary = simulate(motion, controller=make(), time_scale=True).summary
            print(f"| {name} | {label} | " + " | ".join(row(summary)) + " |", flush=True)


if __name__ == "__main__":
    main()
