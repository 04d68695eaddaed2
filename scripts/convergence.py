"""Time-step convergence of the step responses and the arm's motion, for both PWM edge placements.

For each case and each ``pwm_edges`` ("step", "exact") the case runs at every time step of the
ladder and its metrics are compared with a reference run at a quarter of the shipped step (exact
edges: the more accurate of the two at any step). A time step passes when

- the final error (steady-state error of a step, final error of every move) is within
  0.02 mm / 0.01 deg of the reference's;
- rise, overshoot and settling time are within 10 % of the reference's, with a floor of one
  recorded sample (1 ms) for times and of 0.02 mm / 0.01 deg for overshoots (10 % of a
  near-zero figure is below what the recording resolves).

Prints one table per case and the largest passing step of each mode. Usage::

    python scripts/convergence.py                          # step:end:0.025 step:mid:0.025 pick_and_place
    python scripts/convergence.py --case step:end:0.025 --timesteps 1e-4,2e-4,5e-4
    python scripts/convergence.py --json convergence.json
    python scripts/convergence.py --seeds 64               # the arm motion over 64 sensor-noise seeds

``--seeds N`` judges an arm motion over a Monte Carlo of N sensor-noise seeds instead of one run
(``pneumarm sweep MOTION --repeat N --set sensors.position_noise=...`` at each step, on the study
workers): one run's final errors jump by several allowances between neighbouring time steps,
the reference's own included, because a stick-slip joint under a sampled, switching controller
stops wherever the path leaves it, so a per-run comparison has no limit to converge to. What a
study reads is the distribution. Per metric (every move's error, overshoot and settling time),
the mean over the seeds is compared with the reference's: the difference's 90 % confidence
interval (+-1.645 standard errors, the seeds independent) is *within* the allowance
(equivalent), *outside* it (differs), or straddles it (unresolved: more seeds needed). A step is
equivalent when every metric is; it differs when any metric does. The share of runs passing
``--check`` and the mean air are printed beside them.

The time steps must divide the control period (1 ms) and every carrier period.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pneumarm_controllers.pwm_cascade import PwmCascadeController

from pneumarm.errors import SimulationError
from pneumarm.experiment.run import RunSettings, run_motion
from pneumarm.experiment.scenarios import run_step
from pneumarm.model.loader import PneumaticModel, load_model

POSITION_TOLERANCE = {"m": 2e-5, "rad": math.radians(0.01)}
"""Allowed change of a final error: 0.02 mm, 0.01 deg."""
RELATIVE = 0.10
"""Allowed relative change of rise, overshoot and settling time."""
TIME_FLOOR = 1e-3
"""Smallest allowed change of a time metric: one recorded sample [s]."""
LADDERS = {"single_axis": (1e-4, 2e-4, 2.5e-4, 5e-4, 1e-3), "mm2_arm": (2e-4, 2.5e-4, 5e-4, 1e-3)}
"""Time steps [s] per model: the divisors of the 1 ms control period from the shipped one up (the
arm's from its former 0.2 ms, below the shipped 0.25 ms; the reference is a quarter of the first)."""


def with_edges(model: PneumaticModel, edges: str) -> PneumaticModel:
    return model.with_parameters(**{j: dataclasses.replace(p, pwm_edges=edges) for j, p in model.parameters.items()})


def step_metrics(case: str, edges: str, timestep: float) -> dict[str, tuple[float, str, str]]:
    """{name: (value, kind, unit)} of a single-axis step ``step:<end|mid>:<size m>``."""
    _, start, size = case.split(":")
    model = with_edges(load_model("single_axis"), edges)
    result = run_step(PwmCascadeController(), start, float(size), model=model, timestep=timestep)
    if result.recording.status != "ok":
        raise SimulationError(result.recording.failure or result.recording.status)
    m = result.metrics
    step = abs(float(size))
    return {"e_ss": (m.e_ss_m, "error", "m"), "rise": (m.rise_s, "time", "s"),
            "overshoot": (m.overshoot_pct / 100.0 * step, "overshoot", "m"), "settle": (m.settle_s, "time", "s")}


def motion_metrics(case: str, edges: str, timestep: float) -> dict[str, tuple[float, str, str]]:
    """{"<move>.<joint>.<metric>": (value, kind, unit)} of every moved joint of a shipped motion."""
    model = with_edges(load_model("mm2_arm"), edges)
    result = run_motion(case, None, model=model, settings=RunSettings(timestep=timestep), progress=None,
                        plots=False)
    if result.recording.status != "ok":
        raise SimulationError(result.recording.failure or result.recording.status)
    out: dict[str, tuple[float, str, str]] = {}
    for move in result.summary["moves"]:
        for joint, r in move["joints"].items():
            key = f"{move['step']}.{joint}"
            out[f"{key}.error"] = (r["error"], "error", r["unit"])
            out[f"{key}.overshoot"] = (r["overshoot"], "overshoot", r["unit"])
            settle = r["settle_s"]
            out[f"{key}.settle"] = (math.nan if settle is None else settle, "time", "s")
    return out


def allowed(kind: str, unit: str, reference: float) -> float:
    if kind == "error":
        return POSITION_TOLERANCE[unit]
    if kind == "overshoot":
        return max(RELATIVE * abs(reference), POSITION_TOLERANCE[unit])
    return max(RELATIVE * abs(reference), TIME_FLOOR)


def compare(run: dict[str, tuple[float, str, str]], reference: dict[str, tuple[float, str, str]]
            ) -> tuple[bool, dict[str, float], str]:
    """(passes, worst deviation / allowance per metric kind, the worst metric's name)."""
    worst: dict[str, float] = {}
    name, ratio_max = "", 0.0
    for key, (ref, kind, unit) in reference.items():
        value = run[key][0]
        if math.isnan(ref) and math.isnan(value):
            ratio = 0.0
        elif math.isnan(ref) or math.isnan(value):
            ratio = math.inf
        else:
            ratio = abs(value - ref) / allowed(kind, unit, ref)
        worst[kind] = max(worst.get(kind, 0.0), ratio)
        if ratio > ratio_max:
            name, ratio_max = key, ratio
    return all(r <= 1.0 for r in worst.values()), worst, name


def seeded_metrics(case: str, edges: str, timestep: float, seeds: int, noise: float, workers: int | None
                   ) -> tuple[dict[str, tuple[list[float], str, str]], float, float, float]:
    """({metric: (values over the seeds, kind, unit)}, share passing --check, mean air [kg], wall [s])."""
    import pandas as pd

    assignments = [f"sensors.position_noise={noise:g}", f"timestep={timestep:g}"]
    assignments += [f"{joint}.pwm_edges={edges}" for joint in load_model("mm2_arm").parameters]
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "pneumarm", "-q", "sweep", case, "--repeat", str(seeds), "--no-plots",
                   "--out", folder, *(a for item in assignments for a in ("--set", item))]
        if workers is not None:
            command += ["--workers", str(workers)]
        began = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - began
        table = pd.read_parquet(Path(folder) / "results.parquet")
    if (table["status"] != "ok").any():
        raise SimulationError(f"{(table['status'] != 'ok').sum()} rows not ok")
    out: dict[str, tuple[list[float], str, str]] = {}
    for (step, joint), rows in table.sort_values("seed").groupby(["step", "joint"]):
        unit = str(rows["unit"].iloc[0])
        key = f"{step}.{joint}"
        out[f"{key}.error"] = (rows["error"].tolist(), "error", unit)
        out[f"{key}.overshoot"] = (rows["overshoot"].tolist(), "overshoot", unit)
        out[f"{key}.settle"] = (rows["settle_s"].astype(float).tolist(), "time", "s")
    cases = table.groupby("seed").first()
    return out, float(cases["check_passed"].mean()), float(cases["air_consumed_kg"].mean()), wall


def _mean_and_variance(values: list[float]) -> tuple[float, float, int]:
    finite = [v for v in values if not math.isnan(v)]
    if len(finite) < 2:
        return math.nan, math.nan, len(finite)
    return statistics.fmean(finite), statistics.variance(finite), len(finite)


Z90 = 1.645
"""Half-width of a two-sided 90 % normal interval in standard errors (two one-sided 5 % tests)."""


def compare_seeded(run: dict[str, tuple[list[float], str, str]],
                   reference: dict[str, tuple[list[float], str, str]]) -> tuple[str, dict[str, Any]]:
    """(verdict, {worst |difference| / allowance, worst (|difference| + Z90 SE) / allowance, metric names}).

    verdict: "equivalent" (every interval within its allowance), "differs" (some interval
    entirely outside it) or "unresolved".
    """
    verdicts, worst_shift, worst_bound, shift_name, bound_name = [], 0.0, 0.0, "", ""
    differing: dict[str, dict[str, float]] = {}
    for key, (ref_values, kind, unit) in reference.items():
        ref_mean, ref_var, ref_n = _mean_and_variance(ref_values)
        mean, var, n = _mean_and_variance(run[key][0])
        if math.isnan(ref_mean) and math.isnan(mean):
            continue  # e.g. a joint that never overshoots in either
        if math.isnan(ref_mean) or math.isnan(mean):
            verdicts.append("unresolved")
            continue
        allowance = allowed(kind, unit, ref_mean)
        shift = abs(mean - ref_mean)
        half = Z90 * math.sqrt(var / n + ref_var / ref_n)
        verdicts.append("equivalent" if shift + half <= allowance else "differs" if shift - half > allowance
                        else "unresolved")
        if verdicts[-1] == "differs":
            differing[key] = {"reference_mean": ref_mean, "mean": mean, "allowance": allowance, "half_width": half}
        if shift / allowance > worst_shift:
            worst_shift, shift_name = shift / allowance, key
        if (shift + half) / allowance > worst_bound:
            worst_bound, bound_name = (shift + half) / allowance, key
    verdict = ("differs" if "differs" in verdicts else "equivalent" if all(v == "equivalent" for v in verdicts)
               else "unresolved")
    return verdict, {"worst_shift": worst_shift, "worst_shift_metric": shift_name, "worst_bound": worst_bound,
                     "worst_bound_metric": bound_name, "differing": differing,
                     "counts": {v: verdicts.count(v) for v in ("equivalent", "unresolved", "differs")}}


def seeded_study(case: str, ladder: tuple[float, ...], seeds: int, noise: float, workers: int | None
                 ) -> dict[str, Any]:
    """The arm motion's Monte Carlo at every step of the ladder, both placements, against exact edges at ladder[0]/4."""
    reference_step = ladder[0] / 4.0
    reference, ref_pass, ref_air, ref_wall = seeded_metrics(case, "exact", reference_step, seeds, noise, workers)
    print(f"\n## {case}, {seeds} seeds (position noise {noise:g}): reference pwm_edges = exact at "
          f"{reference_step * 1e3:g} ms: {ref_pass:.0%} pass --check, air {ref_air * 1e3:.3f} g ({ref_wall:.0f} s)",
          flush=True)
    print("| time step | pwm_edges | verdict | worst mean shift / allowance | worst bound (+1.645 SE) | "
          "metrics equivalent / unresolved / differ | pass --check | air | wall |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for edges in ("step", "exact"):
        for timestep in ladder:
            metrics, share, air, wall = seeded_metrics(case, edges, timestep, seeds, noise, workers)
            verdict, worst = compare_seeded(metrics, reference)
            counts = worst["counts"]
            rows.append({"timestep": timestep, "edges": edges, "verdict": verdict, **worst, "check_passed": share,
                         "air_kg": air, "wall_s": wall})
            print(f"| {timestep * 1e3:g} ms | {edges} | {verdict} | {worst['worst_shift']:.2f} "
                  f"({worst['worst_shift_metric']}) | {worst['worst_bound']:.2f} ({worst['worst_bound_metric']}) | "
                  f"{counts['equivalent']} / {counts['unresolved']} / {counts['differs']} | {share:.0%} | "
                  f"{air * 1e3:.3f} g ({(air / ref_air - 1) * 100:+.2f} %) | {wall:.0f} s |", flush=True)
            for key, d in worst["differing"].items():
                scale, unit = (1e3, "ms") if key.endswith(".settle") else (1e3, "mm or mrad")
                print(f"|   | | differs: {key} | mean {d['mean'] * scale:.3f} against "
                      f"{d['reference_mean'] * scale:.3f} {unit} (+-{d['half_width'] * scale:.3f}; "
                      f"allowance {d['allowance'] * scale:.3f}) | | | | | |")
    # The largest step at which it and every smaller step of the ladder show no resolved difference.
    largest: dict[str, float | None] = {}
    for edges in ("step", "exact"):
        largest[edges] = None
        for timestep in ladder:
            if next(r["verdict"] for r in rows if r["edges"] == edges and r["timestep"] == timestep) == "differs":
                break
            largest[edges] = timestep
    print("largest time step without a resolved difference, with every smaller one: " + ", ".join(
        f"{edges} {'none' if t is None else f'{t * 1e3:g} ms'}" for edges, t in largest.items()))
    return {"seeds": seeds, "position_noise": noise, "reference_timestep": reference_step, "reference": reference,
            "reference_check_passed": ref_pass, "reference_air_kg": ref_air, "rows": rows, "largest": largest}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", action="append", help="step:<end|mid>:<size m> or a shipped arm motion")
    parser.add_argument("--timesteps", help="comma-separated time steps [s] (default: the model's ladder)")
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--check-reference", action="store_true",
                        help="also compare exact edges at half the reference step and step edges at the reference "
                             "step with the reference (how far the reference itself is converged)")
    parser.add_argument("--seeds", type=int, help="judge arm motions over this many sensor-noise seeds (see above)")
    parser.add_argument("--noise", type=float, default=2e-5,
                        help="position noise of the seeded runs [m or rad] (default: %(default)s)")
    parser.add_argument("--workers", type=int, help="study workers for the seeded runs (default: every core)")
    args = parser.parse_args(argv)
    if args.seeds is not None and args.seeds < 2:
        # One seed has no spread: every interval would be undefined and the verdict vacuous.
        parser.error(f"--seeds {args.seeds}: need at least 2 (a mean's standard error needs two runs)")
    cases = args.case or ["step:end:0.025", "step:mid:0.025", "pick_and_place"]
    report: dict[str, Any] = {}
    for case in cases:
        single = case.startswith("step:")
        if args.seeds and not single:
            ladder = (tuple(float(x) for x in args.timesteps.split(",")) if args.timesteps else LADDERS["mm2_arm"])
            report[case] = seeded_study(case, ladder, args.seeds, args.noise, args.workers)
            continue
        measure = step_metrics if single else motion_metrics
        ladder = (tuple(float(x) for x in args.timesteps.split(",")) if args.timesteps
                  else LADDERS["single_axis" if single else "mm2_arm"])
        reference_step = ladder[0] / 4.0
        began = time.perf_counter()
        reference = measure(case, "exact", reference_step)
        rows = []
        print(f"\n## {case}: reference pwm_edges = exact at {reference_step * 1e3:g} ms "
              f"({time.perf_counter() - began:.0f} s)", flush=True)
        print("| time step | pwm_edges | final error | overshoot | rise, settling | worst metric | passes |")
        print("|---|---|---|---|---|---|---|")
        runs = [(edges, timestep) for edges in ("step", "exact") for timestep in ladder]
        if args.check_reference:
            runs += [("step", reference_step), ("exact", reference_step / 2.0)]
        for edges, timestep in runs:
            try:
                passes, worst, name = compare(measure(case, edges, timestep), reference)
            except SimulationError as error:
                passes, worst, name = False, {}, f"failed: {str(error)[:60]}"
            rows.append({"timestep": timestep, "edges": edges, "passes": passes, "worst": worst, "metric": name})
            print(f"| {timestep * 1e3:g} ms | {edges} | {worst.get('error', math.nan):.2f} | "
                  f"{worst.get('overshoot', math.nan):.2f} | {worst.get('time', math.nan):.2f} | {name} | "
                  f"{'yes' if passes else 'no'} |", flush=True)
        # The largest step at which it and every smaller step of the ladder pass.
        largest: dict[str, float | None] = {}
        for edges in ("step", "exact"):
            largest[edges] = None
            for timestep in ladder:
                if not next(r["passes"] for r in rows if r["edges"] == edges and r["timestep"] == timestep):
                    break
                largest[edges] = timestep
        print("largest time step passing with every smaller one: " + ", ".join(
            f"{edges} {'none' if t is None else f'{t * 1e3:g} ms'}" for edges, t in largest.items()))
        report[case] = {"reference_timestep": reference_step, "reference": reference, "rows": rows,
                        "largest": largest}
    print("\n(columns: the worst |change| / allowance of each kind; <= 1 passes)")
    if args.json:
        with open(args.json, "w") as stream:
            json.dump(report, stream, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
