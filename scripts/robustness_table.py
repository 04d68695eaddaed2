"""The robustness study's summary per controller (the README's table) and its pass/fail plots.

    pneumarm sweep models/mm2_arm/studies/robustness.toml --out runs/robustness
    pneumarm sweep models/mm2_arm/studies/robustness_uncompensated.toml --out runs/robustness_uncompensated
    python scripts/robustness_table.py runs/robustness runs/robustness_uncompensated [--plots DIR]

Per controller (named with its study's options, e.g. ``pwm_cascade dead_time_compensation=true``;
several study folders are put together): cases, the share passing ``pneumarm run --check`` (a case that did not finish
counts as failed), the worst |error| over the moves of the slide joints [mm] and of the hinge
joints [deg], the air used [g] and the valve switches, each as median and worst over the cases.
Plots (in ``DIR``, default ``<first folder>/plots/robustness/``): pass/fail over the study's first
random axis and each other one (dead time x friction scale and x seal leakage in the shipped
study) and the worst slide and hinge errors over the first one, a panel per controller. The
engine's own plots (``<folder>/plots/``) draw every metric over every random axis.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path
from typing import Any

from pneumarm.study import load
from pneumarm.study.plots import axis_labels, case_table
from pneumarm.study.spec import Study

__all__ = ["main", "robustness_summary", "write_plots"]


def _label(controller: str, options: dict[str, Any]) -> str:
    """The controller with the options its study gives it (shared ones and its own table)."""
    own = {k: v for k, v in options.items() if not isinstance(v, dict)} | dict(options.get(controller) or {})
    return " ".join([controller, *(f"{k}={str(v).lower() if isinstance(v, bool) else v}"
                                   for k, v in sorted(own.items()))])


def _per_case(folders: list[Path]) -> tuple[Any, list[str], dict[str, str]]:
    """One row per case with ``passed``, ``slide_mm``, ``hinge_deg``, ``air_g``; the random axes; their labels."""
    import pandas as pd

    parts = [_one_folder(folder) for folder in folders]
    return pd.concat([p[0] for p in parts], ignore_index=True), parts[0][1], parts[0][2]


def _one_folder(folder: Path) -> tuple[Any, list[str], dict[str, str]]:
    definition = json.loads((folder / "study.json").read_text())["study"]
    axes = [group.split(",")[0].strip() for group in definition["random"]]
    table = load(folder)
    cases, _ = case_table(table)
    units = table.dropna(subset=["joint"]).groupby("joint")["unit"].first() if "unit" in table else {}
    slide = [f"worst_error_{j}" for j, u in dict(units).items() if u == "m" and f"worst_error_{j}" in cases]
    hinge = [f"worst_error_{j}" for j, u in dict(units).items() if u == "rad" and f"worst_error_{j}" in cases]
    ok = cases["status"] == "ok"
    passed = cases["check_passed"].astype("boolean").fillna(False) if "check_passed" in cases else ok & False
    cases = cases.assign(
        passed=(passed & ok).astype(bool),
        slide_mm=cases[slide].max(axis=1) * 1e3 if slide else math.nan,
        hinge_deg=cases[hinge].max(axis=1) * 180.0 / math.pi if hinge else math.nan,
        air_g=cases["air_consumed_kg"] * 1e3,
        # the lowest pressure of the shared supply over the run (NaN on fixed supplies)
        supply_kpa=cases["supply_min_pressure_Pa"] * 1e-3 if "supply_min_pressure_Pa" in cases else math.nan,
        controller=cases["controller"].map(lambda c: _label(c, definition.get("controller_options", {}))))
    study = Study(targets=definition["targets"], controllers=definition["controllers"],
                  random={k: tuple(v) for k, v in definition["random"].items()},
                  samples=definition["samples"] or 1)
    labels = axis_labels(table, study)
    for group in definition["random"]:  # linked keys: "<quantity>, N keys linked" (not one joint's name)
        keys = [k.strip() for k in group.split(",")]
        if len(keys) > 1:
            joint = keys[0].split(".")[0]
            quantity = re.sub(r"\b(\w+) \1\b", r"\1", labels.get(keys[0], keys[0]).replace(f" of {joint}", ""))
            labels[keys[0]] = f"{quantity} ({len(keys)} keys linked)"
    for unit, column, factor in (("m", "slide_mm", 1e3), ("rad", "hinge_deg", 180.0 / math.pi)):
        if "tolerance" in table:  # the moves' tolerance (the check's), drawn on the error plots
            tolerance = table[table["unit"] == unit]["tolerance"].max()
            labels[f"tolerance_{column}"] = "" if math.isnan(tolerance) else f"{tolerance * factor:.6g}"
    return cases, axes, labels


def robustness_summary(*folders: str | Path) -> list[dict[str, Any]]:
    """Per controller: ``controller``, ``cases``, ``not_ok`` (did not finish), ``passed`` (share in [0, 1]),
    and median/worst of ``slide_mm``, ``hinge_deg``, ``air_g``, ``switches`` and ``supply_kpa`` (the shared
    supply's lowest pressure; its worst is the minimum) over the finished cases."""
    cases, _, _ = _per_case([Path(f) for f in folders])
    rows = []
    for controller, group in cases.groupby("controller", sort=False):
        done = group[group["status"] == "ok"]
        row: dict[str, Any] = {"controller": controller, "cases": len(group), "not_ok": int(len(group) - len(done)),
                               "passed": float(group["passed"].mean())}
        for name, column in (("slide_mm", "slide_mm"), ("hinge_deg", "hinge_deg"), ("air_g", "air_g"),
                             ("switches", "valve_switches")):
            values = done[column].astype(float)
            row[f"{name}_median"] = float(values.median()) if len(values) else math.nan
            row[f"{name}_worst"] = float(values.max()) if len(values) else math.nan
        supply = done["supply_kpa"].astype(float).dropna()  # its worst is the lowest
        row["supply_kpa_median"] = float(supply.median()) if len(supply) else math.nan
        row["supply_kpa_worst"] = float(supply.min()) if len(supply) else math.nan
        rows.append(row)
    return rows


def _pair(row: dict[str, Any], name: str, digits: str) -> str:
    median, worst = row[f"{name}_median"], row[f"{name}_worst"]
    if math.isnan(median):
        return "-"
    return f"{median:{digits}} / {worst:{digits}}"


def markdown(rows: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table (median / worst per column)."""
    lines = ["| controller | cases | passes `--check` | worst slide error mm | worst hinge error deg | air g | "
             "valve switches | lowest supply kPa |", "|---|---:|---:|---:|---:|---:|---:|---:|",
             "| (median / worst over the cases) | | | | | | | |"]
    for r in rows:
        failed = f" ({r['not_ok']} did not finish)" if r["not_ok"] else ""
        lines.append(f"| {r['controller']} | {r['cases']}{failed} | {100 * r['passed']:.0f} % | "
                     f"{_pair(r, 'slide_mm', '.3g')} | {_pair(r, 'hinge_deg', '.3g')} | {_pair(r, 'air_g', '.1f')} | "
                     f"{_pair(r, 'switches', '.0f')} | {_pair(r, 'supply_kpa', '.0f')} |")
    return "\n".join(lines)


def write_plots(*folders: str | Path, out: str | Path | None = None) -> list[Path]:
    """Pass/fail over the first random axis and each other one, and the worst errors over the first, per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out) if out is not None else Path(folders[0]) / "plots" / "robustness"
    out.mkdir(parents=True, exist_ok=True)
    cases, axes, labels = _per_case([Path(f) for f in folders])
    if not axes:
        return []
    controllers = list(dict.fromkeys(cases["controller"]))
    written = []
    x = axes[0]
    scale = 1e3 if x.endswith("dead_time") else 1.0  # the dead time in ms
    x_label = labels.get(x, x).replace("[s]", "[ms]") if scale != 1.0 else labels.get(x, x)
    others = axes[1:][::-1]  # friction scale, then leakage in the shipped study
    if others:
        fig, panels = plt.subplots(len(others), len(controllers), figsize=(5 * len(controllers), 3.6 * len(others)),
                                   squeeze=False, sharex=True)
        for row, y in zip(panels, others):
            for ax, controller in zip(row, controllers):
                group = cases[cases["controller"] == controller]
                for passed, marker, colour, text in ((True, "o", "tab:green", "passes"),
                                                     (False, "x", "tab:red", "fails")):
                    part = group[group["passed"] == passed]
                    ax.scatter(part[x] * scale, part[y], marker=marker, c=colour, s=16, label=f"{text} ({len(part)})")
                ax.set_title(f"{controller}: {100 * group['passed'].mean():.0f} % pass --check", fontsize=9)
                ax.set_ylabel(labels.get(y, y), fontsize=8)
                ax.grid(alpha=0.3)
                ax.legend(fontsize=7)
        for ax in panels[-1]:
            ax.set_xlabel(x_label)
        fig.tight_layout()
        path = out / "robustness_check.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(path)
    fig, panels = plt.subplots(1, 2, figsize=(10, 4.2), squeeze=False)
    for ax, (column, quantity) in zip(panels[0], (("slide_mm", "worst slide |error| [mm]"),
                                                  ("hinge_deg", "worst hinge |error| [deg]"))):
        for controller in controllers:
            group = cases[(cases["controller"] == controller) & (cases["status"] == "ok")]
            ax.scatter(group[x] * scale, group[column], s=14, label=controller)
        if labels.get(f"tolerance_{column}"):
            ax.axhline(float(labels[f"tolerance_{column}"]), color="k", ls="--", lw=1, label="tolerance")
        if (cases[column] > 0).any():  # a motion that moves no joint of the kind leaves the panel empty
            ax.set_yscale("log")
        ax.set_xlabel(x_label)
        ax.set_ylabel(quantity)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "robustness_errors.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    written.append(path)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", help="study folders (their cases are put together)")
    parser.add_argument("--plots", help="folder of the plots (default <folder>/plots/robustness)")
    args = parser.parse_args()
    print(markdown(robustness_summary(*args.folders)))
    for path in write_plots(*args.folders, out=args.plots):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
