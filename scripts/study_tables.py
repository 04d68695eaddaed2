"""Print a study folder's results as a Markdown table, one row per case (the README's tables).

    python scripts/study_tables.py runs/fig8
    python scripts/study_tables.py runs/payload

Step studies: rise, overshoot, settling time, steady-state error, air and valve switches.
Motion studies: placement error (object to place target), worst |error| over the moves of the
slide joints [mm] and of the hinge joints [deg], cycle time (last move settled), air, switches.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from pneumarm.study import load
from pneumarm.study.plots import case_table


def _format(value: object) -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder")
    folder = Path(parser.parse_args().folder)
    definition = json.loads((folder / "study.json").read_text())["study"]
    swept = [k.strip() for group in (*definition["grid"], *definition["random"]) for k in group.split(",")[:1]]
    table = load(folder)
    cases, _ = case_table(table)
    columns: dict[str, object] = {}
    if "rise_s" in cases:
        columns = {"rise ms": cases["rise_s"] * 1e3, "overshoot %": cases["overshoot_pct"],
                   "settle ms": cases["settle_s"] * 1e3, "e_ss mm": cases["e_ss_m"] * 1e3}
    else:
        moves = table.dropna(subset=["move"])
        slide = moves[moves["unit"] == "m"].assign(e=lambda f: f["error"].abs()).groupby("case_id")["e"].max()
        hinge = moves[moves["unit"] == "rad"].assign(e=lambda f: f["error"].abs()).groupby("case_id")["e"].max()
        columns = {"placement mm": cases["placement_error_m"] * 1e3,
                   "worst slide mm": cases["case_id"].map(slide) * 1e3,
                   "worst hinge deg": cases["case_id"].map(hinge) * 180 / math.pi,
                   "cycle s": cases["cycle_time_s"]}
    columns.update({"air g": cases["air_consumed_kg"] * 1e3, "switches": cases["valve_switches"],
                    "status": cases["status"]})
    names = (["motion"] if cases["motion"].nunique() > 1 else []) + (
        ["controller"] if cases["controller"].nunique() > 1 else []) + swept
    header = names + list(columns)
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for i in range(len(cases)):
        cells = [_format(cases[n].iloc[i]) for n in names] + [_format(c.iloc[i]) for c in columns.values()]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
