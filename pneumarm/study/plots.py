"""Plots of a study's table in ``DIR/plots/``.

Every metric is taken per case (a motion's worst |error| per joint over its moves, its air use,
valve switches, placement error and cycle time; a step's metrics). Swept keys with numeric
values are axes; everything else that varies (controller, target, boolean or text keys) names
a series:

- one numeric axis: ``<metric>_vs_<key>.png``, one line per series (the mean over repeats);
- two: ``<metric>_heatmap_<series>.png``, a heat map per series (blank where undefined);
- more: ``<metric>_vs_<key>.png`` per axis, averaged over the other axes (said in the title);
- random keys: ``<metric>_vs_<key>.png`` scatter plots; random keys or repeats:
  ``<metric>_distribution.png``, a histogram per series.
Only cases with status ``ok`` are drawn.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pneumarm.errors import PneumarmError

__all__ = ["METRIC_LABELS", "axis_labels", "case_table", "plot_study"]

STEP_METRICS = ("delay_s", "rise_s", "overshoot_pct", "settle_s", "e_ss_m", "ripple_x_m", "ripple_p_Pa", "rest_s",
                "moved_m")
CASE_METRICS = ("air_consumed_kg", "valve_switches", "peak_switch_rate_per_s", "valve_life_h", "placement_error_m",
                "cycle_time_s", "supply_min_pressure_Pa")
METRIC_LABELS = {
    "delay_s": "delay [s]", "rise_s": "rise time [s]", "overshoot_pct": "overshoot [%]",
    "settle_s": "settling time [s]", "e_ss_m": "steady-state error [m]", "ripple_x_m": "position ripple [m]",
    "ripple_p_Pa": "pressure ripple [Pa]", "rest_s": "time to rest [s]", "moved_m": "largest travel [m]",
    "air_consumed_kg": "air used [kg]", "valve_switches": "valve switches [-]",
    "peak_switch_rate_per_s": "peak switching rate [1/s]", "valve_life_h": "shortest valve life [h]",
    "placement_error_m": "placement error [m]", "cycle_time_s": "cycle time [s]",
    "supply_min_pressure_Pa": "lowest shared-supply pressure [Pa]",
}
"""The quantity and unit of each metric column, for axes and titles (docs/study-format.md)."""


def axis_labels(table: Any, study: Any) -> dict[str, str]:
    """Column -> "quantity [unit]" for the study's swept keys and metric columns.

    Swept keys are labelled from the parameter registry of the table's models
    (:mod:`pneumarm.experiment.parameters`); a key it does not know keeps its name.
    """
    from pneumarm.experiment.parameters import parameters
    from pneumarm.study.execute import base_model

    labels = dict(METRIC_LABELS)
    if "joint" in table and "error" in table:  # the motions' worst_error_<joint>
        units = table.dropna(subset=["joint"]).groupby("joint")["unit"].first() if "unit" in table else {}
        for joint in table["joint"].dropna().unique():
            labels[f"worst_error_{joint}"] = f"worst |error| of {joint} [{dict(units).get(joint, 'm or rad')}]"
    for name in table["model"].dropna().unique() if "model" in table else ():
        controllers = study.controllers or (table["controller"].dropna().unique() if "controller" in table else ())
        for controller in controllers:
            try:
                known = parameters(base_model(str(name)), controller)
            except PneumarmError:  # an unloadable model or controller: its keys keep their names
                continue
            labels.update({key: p.label for key, p in known.items() if p.label and key not in labels})
    return labels


def case_table(table: Any) -> tuple[Any, list[str]]:
    """One row per case with its metrics; and the metric column names.

    For motions the per-move rows are reduced to ``worst_error_<joint>``, the largest |error|
    of the joint over the motion's moves (in [m] or [rad]).
    """
    cases = table.drop_duplicates("case_id").set_index("case_id")
    if "move" in cases:  # a motion case's first row holds its first move's results, not step metrics
        moving = cases["move"].notna()
        cases.loc[moving, [m for m in STEP_METRICS if m in cases]] = math.nan
    metrics = [m for m in STEP_METRICS if m in cases and cases[m].notna().any()]
    if "move" in table and "error" in table:
        moves = table.dropna(subset=["move"])
        worst = moves.assign(abs_error=moves["error"].abs()).pivot_table(
            index="case_id", columns="joint", values="abs_error", aggfunc="max")
        worst.columns = [f"worst_error_{j}" for j in worst.columns]
        cases = cases.join(worst)
        metrics += list(worst.columns)
    metrics += [m for m in CASE_METRICS if m in cases and cases[m].notna().any()]
    return cases.reset_index(), metrics


def _file(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def _numeric(values: Any) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_study(table: Any, study: Any, out: str | Path,
               map_function: Callable[[Callable[[str], list[Path]], list[str]], list[list[Path]]] | None = None
               ) -> list[Path]:
    """Write the study's plots into ``out``; return their paths.

    Args:
        table: The study's results.
        study: Its definition (which keys are swept, how).
        out: Folder for the PNG files (created).
        map_function: Draws the metrics' plots (one call per metric), e.g. on a worker pool;
            default: one after the other here.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases, metrics = case_table(table)
    cases = cases[cases["status"] == "ok"]
    if cases.empty or not metrics:
        return []
    columns = {dim: dim.split(",")[0].strip() for dim in study.dimensions}
    labels = axis_labels(table, study)
    labels.update({columns[d]: f"{labels.get(columns[d], columns[d])} (+{d.count(',')} linked)"
                   for d in study.dimensions if "," in d})
    grid_axes = [columns[d] for d in study.grid if _numeric(cases[columns[d]].dropna().unique())]
    random_axes = [columns[d] for d in study.random]
    named = [k for k in ("motion", "controller") if cases[k].nunique() > 1]
    keyed = [columns[d] for d in study.grid if columns[d] not in grid_axes]
    parts = [cases[k].astype(str) for k in named] + [k + "=" + cases[k].astype(str) for k in keyed]
    label = parts[0].str.cat(parts[1:], sep=" ") if parts else cases["controller"]
    keep = list(dict.fromkeys([*grid_axes, *random_axes, *metrics]))
    layout = _Layout(cases=cases[keep].assign(_series=label.values), grid_axes=grid_axes, random_axes=random_axes,
                     labels=labels, distributions=bool(random_axes) or study.repeat > 1, out=out)
    draw = functools.partial(_plot_metric, layout)
    done = (map_function or (lambda f, items: [f(i) for i in items]))(draw, metrics)
    return [path for paths in done for path in paths]


@dataclass(frozen=True)
class _Layout:
    """What every metric's plots share (picklable, for worker processes)."""

    cases: Any
    grid_axes: list[str]
    random_axes: list[str]
    labels: dict[str, str]
    """Column -> "quantity [unit]" (:func:`axis_labels`)."""
    distributions: bool
    out: Path


def _plot_metric(layout: _Layout, metric: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import patheffects

    cases, grid_axes, random_axes, out = layout.cases, layout.grid_axes, layout.random_axes, layout.out
    written: list[Path] = []

    def name(column: str) -> str:
        return layout.labels.get(column, column)

    quantity = name(metric)

    def save(fig: Any, name: str) -> None:
        path = out / f"{_file(name)}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)

    data = cases.dropna(subset=[metric])
    if data.empty:
        return written
    if len(grid_axes) == 2:
        x_key, y_key = grid_axes
        # All ok cases, so a cell whose metric is undefined (never settled: NaN) stays, blank.
        for series, group in cases.groupby("_series"):
            grid = group.pivot_table(index=y_key, columns=x_key, values=metric, aggfunc="mean", dropna=False)
            fig, ax = plt.subplots(figsize=(6.5, 5))
            image = ax.imshow(grid.values, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(grid.columns)), [f"{v:g}" for v in grid.columns])
            ax.set_yticks(range(len(grid.index)), [f"{v:g}" for v in grid.index])
            for (i, j), value in _cells(grid.values):
                ax.text(j, i, f"{value:.3g}", ha="center", va="center", color="w", fontsize=8,
                        path_effects=[patheffects.withStroke(linewidth=2, foreground="k")])
            ax.set_xlabel(name(x_key))
            ax.set_ylabel(name(y_key))
            ax.set_title(f"{quantity} ({series})")
            fig.colorbar(image, ax=ax, label=quantity)
            save(fig, f"{metric}_heatmap_{series}")
    elif grid_axes:
        for axis in grid_axes:
            fig, ax = plt.subplots(figsize=(6.5, 4.5))
            for series, group in data.groupby("_series"):
                mean = group.groupby(axis)[metric].mean()
                ax.plot(mean.index, mean.values, marker="o", label=str(series))
            ax.set_xlabel(name(axis))
            ax.set_ylabel(quantity)
            others = [name(a) for a in grid_axes if a != axis]
            ax.set_title(quantity + (f" (mean over {', '.join(others)})" if others else ""))
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            save(fig, f"{metric}_vs_{axis}")
    for axis in random_axes:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        for series, group in data.groupby("_series"):
            ax.scatter(group[axis], group[metric], s=12, label=str(series))
        ax.set_xlabel(name(axis))
        ax.set_ylabel(quantity)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, f"{metric}_vs_{axis}")
    if layout.distributions:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        for series, group in data.groupby("_series"):
            ax.hist(group[metric], bins=max(5, int(math.sqrt(len(group)))), alpha=0.6, label=str(series))
        ax.set_xlabel(quantity)
        ax.set_ylabel("cases")
        ax.legend(fontsize=8)
        save(fig, f"{metric}_distribution")
    return written


def _cells(values: Any) -> Any:
    for i, row in enumerate(values):
        for j, value in enumerate(row):
            if not math.isnan(value):
                yield (i, j), value
