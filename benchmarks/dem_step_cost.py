"""What a DEM time step costs under each contact law of the stiffness study (issue 37.5):
the study's 40 mm tube bed (the 12000 N/m pour, 18,130 grains) at rest, read once per
contact model and stepped on one thread, side by side in one run.

    .venv/bin/python benchmarks/dem_step_cost.py --out benchmarks/results/dem_step_cost.csv

Per model: the time step, the wall clock per step, and the wall clock per millisecond
simulated, with its ratio to Hooke at 768000 N/m. A static bed has fewer contacts
changing than a blow, so the absolute costs are lower bounds; the ratios are what the
campaign's plan uses (its cost per blow is steps per blow times the cost per step).
Needs the DEM extra and the pour (`data/dem/stiffness/beds/tube40_k012000.restart.gz`,
made by `data/dem/stiffness/lanes.sh` where missing).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd

from granular_hammer.dem.bed import integrate_all
from granular_hammer.dem.lammps import common_setup, read_restart
from granular_hammer.dem.spec import load_campaign
from granular_hammer.dem.store import gunzip_file

HERE = Path(__file__).resolve().parent.parent / "data" / "dem" / "stiffness"
MODELS = {  # label -> spec whose material it takes, and the contact law put in it
    "hooke 768000 N/m": ("tube40_k768000.toml", None),
    "hooke 1536000 N/m": ("tube40_k1536000.toml", None),
    "hertz E = 63 GPa": ("tube40_hertz_e63.toml", None),
    "hertz_viscoelastic E = 63 GPa": ("tube40_hertz_e63.toml", "hertz_viscoelastic"),
}


def step_cost(spec: Path, restart: Path, steps: int, law: str | None = None) -> dict:
    campaign = load_campaign(spec)
    bed = next(iter(campaign.beds.values()))
    material = campaign.material
    if law is not None:
        material = replace(material, contact_law=law)
    lmp = read_restart(restart)
    try:
        top = lmp.extract_box()[1][2]
        common_setup(lmp, bed, material, material.friction, top)
        integrate_all(lmp)
        lmp.command("run 200")  # neighbour lists and contact histories built
        started = time.perf_counter()
        lmp.command(f"run {steps}")
        seconds = time.perf_counter() - started
    finally:
        lmp.close()
    dt = material.contact()["time_step"]
    return {"time_step_us": 1e6 * dt, "wall_us_per_step": 1e6 * seconds / steps,
            "wall_s_per_simulated_ms": seconds / (steps * dt) * 1e-3}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--out", default=None)
    parser.add_argument("--restart", type=Path, default=HERE / "beds" / "tube40_k012000.restart.gz",
                        help="the bed (a .restart.gz), e.g. the pour settled again under Hertz "
                        "contacts: tube40_hertz_e63/state/beds/tube40.restart.gz")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        raw = gunzip_file(args.restart, Path(scratch))
        rows = [{"model": label, **step_cost(HERE / spec, raw, args.steps, law)}
                for label, (spec, law) in MODELS.items()]
    table = pd.DataFrame(rows)
    reference = table.loc[0, "wall_s_per_simulated_ms"]
    table["cost_per_simulated_ms_vs_hooke_768000"] = table["wall_s_per_simulated_ms"] / reference
    print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    if args.out:
        table.to_csv(args.out, index=False, float_format="%.6g")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
