"""The DEM campaign's status tables, from its own records (provenance.json and the
data set), in the form data/dem/README.md shows them.

    .venv/bin/python scripts/dem_status.py [DATA]            # print the tables
    .venv/bin/python scripts/dem_status.py [DATA] --write    # replace them in DATA/README.md

One table of series (blows done, status, first and last depth, wall clock per blow
and in all, of one core) and one of beds (grains, packing fraction, pour and settling
time), then the campaign's cost so far. ``--write`` replaces the two tables in the
README (each from its header row to the first line that is not a table row) and
nothing else: the prose around them stays the session's to write.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

import pandas as pd

SERIES_HEADER = "| series | bed | blows | status | z0 -> z_N (mm) | s per blow | core-hours |"
BEDS_HEADER = "| bed | grains | packing fraction | pour and settling (s of one core) |"


def series_table(data: Path, provenance: dict) -> list[str]:
    experiments = pd.read_csv(data / "experiments.csv").set_index("experiment_id")
    impacts = pd.read_csv(data / "impacts.csv")
    spec = data / "spec.toml"
    spec_blows = ({s["id"]: s.get("blows") for s in tomllib.loads(spec.read_text())["series"]}
                  if spec.exists() else {})
    lines = [SERIES_HEADER, "|---|---|---|---|---|---|---|"]
    for name, series in provenance["series"].items():
        depths = impacts.loc[impacts["experiment_id"] == name, "depth_m"].to_numpy()
        z0 = experiments.loc[name, "initial_depth_m"]
        wall = series.get("wall_clock_s", [])
        of = spec_blows.get(name) or series["blows_done"]
        last = f"{1e3 * depths[-1]:.2f}" if len(depths) else "-"
        spread = f"{min(wall):.0f}-{max(wall):.0f}" if wall else "-"
        lines.append(f"| `{name}` | `{series['bed']}` | {series['blows_done']} of {of} | "
                     f"{series['status']} | {1e3 * z0:.1f} -> {last} | {spread} | "
                     f"{sum(wall) / 3600:.1f} |")
    return lines


def beds_table(provenance: dict) -> list[str]:
    lines = [BEDS_HEADER, "|---|---|---|---|"]
    for name, bed in provenance["beds"].items():
        measured = bed.get("measured") or {}
        if not measured:
            lines.append(f"| `{name}` | - | - | not poured yet |")
            continue
        lines.append(f"| `{name}` | {measured['grains']:,} | "
                     f"{measured['packing_fraction']:.3f} | {measured['wall_clock_s']:.0f} |")
    return lines


def cost_line(provenance: dict) -> str:
    cost = provenance["cost"]
    beds = sum((b.get("measured") or {}).get("wall_clock_s", 0.0)
               for b in provenance["beds"].values())
    total = cost["wall_clock_s"]
    return (f"campaign cost so far: {total:,.0f} s of one core ({total / 3600:.1f} core-hours), "
            f"{total - beds:,.0f} s of them for {cost['blows']} blows and {beds:,.0f} s for "
            f"the {len(provenance['beds'])} beds")


def replace_table(text: str, header: str, table: list[str], where: Path) -> str:
    lines = text.split("\n")
    if header not in lines:
        sys.exit(f"{where}: no table with the header {header!r} to replace")
    start = lines.index(header)
    end = start
    while end < len(lines) and lines[end].startswith("|"):
        end += 1
    return "\n".join(lines[:start] + table + lines[end:])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data", nargs="?", default="data/dem", type=Path)
    parser.add_argument("--write", action="store_true",
                        help="replace the two tables in DATA/README.md")
    args = parser.parse_args(argv)
    provenance = json.loads((args.data / "provenance.json").read_text())
    series, beds = series_table(args.data, provenance), beds_table(provenance)
    if args.write:
        readme = args.data / "README.md"
        text = replace_table(readme.read_text(), SERIES_HEADER, series, readme)
        text = replace_table(text, BEDS_HEADER, beds, readme)
        readme.write_text(text)
        print(f"wrote the status tables in {readme}")
    print("\n".join(series + [""] + beds + [""]))
    print(cost_line(provenance))


if __name__ == "__main__":
    main()
