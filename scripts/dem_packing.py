#!/usr/bin/env python
"""How the blows changed the bed around the impactor, from the restart files that the
DEM campaign committed over its sessions (a finished series keeps none in its folder:
they are found in git's history).

    .venv/bin/python scripts/dem_packing.py [BED] [--out FILE.csv]

For every stiff-contact restart of a series in BED (default wide16_seed1) that git
holds, the solid fraction under the tip, deeper, beside the shaft and far from the
axis after that blow, against the pristine bed's at the same tip depth
(granular_hammer.dem.campaign.packing_after_blows). The bed's own restart is taken
from the working tree or, once the bed is finished and dropped, from git's history.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "data" / "dem"


def git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout


def blob_to(commit: str, path: str, dst: Path) -> Path:
    with open(dst, "wb") as f:
        subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:{path}"], check=True,
                       stdout=f)
    return dst


def restarts_in_history(folder: str) -> dict[int, tuple[str, str]]:
    """{blow: (commit, path)} of every blow_NNN.restart.gz under ``folder`` in git."""
    found = {}
    for commit in git("log", "--all", "--format=%h", "--", folder).split():
        for path in git("ls-tree", "-r", "--name-only", commit, "--", folder).split():
            match = re.search(r"blow_(\d{3})\.restart\.gz$", path)
            if match and int(match.group(1)) not in found:
                found[int(match.group(1))] = (commit, path)
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bed", nargs="?", default="wide16_seed1")
    parser.add_argument("--out", type=Path, default=None, help="CSV to write")
    args = parser.parse_args()
    from granular_hammer.dem.campaign import packing_after_blows
    from granular_hammer.dem.spec import load_campaign
    from granular_hammer.dem.store import material_settings

    campaign = load_campaign(OUT / "spec.toml")
    wanted = material_settings(campaign)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        bed_path = OUT / "state" / "beds" / f"{args.bed}.restart.gz"
        if not bed_path.exists():
            rel = bed_path.relative_to(ROOT).as_posix()
            commits = git("log", "--all", "--format=%h", "--", rel).split()
            held = [c for c in commits if rel in git("ls-tree", "-r", "--name-only", c, "--",
                                                        rel).split()]
            if not held:
                print(f"no restart of bed {args.bed} in the tree or in git", file=sys.stderr)
                return 2
            bed_path = blob_to(held[0], rel, scratch / "bed.restart.gz")
        restarts = []
        for series in campaign.series:
            if series.bed != args.bed:
                continue
            folder = f"data/dem/state/{series.id}"
            for blow, (commit, path) in sorted(restarts_in_history(folder).items()):
                state = json.loads(git("show", f"{commit}:{folder}/state.json"))
                if state.get("settings", {}).get("material") != wanted:
                    continue  # a restart of an earlier campaign (other contacts)
                dst = blob_to(commit, path, scratch / f"{series.id}_{blow:03d}.restart.gz")
                restarts.append((series.id, blow, dst))
        table = packing_after_blows(campaign, OUT, args.bed, bed_path, restarts)
    wide = table.pivot_table(index=["experiment_id", "blow", "tip_depth_m"], columns="region",
                             values="change").reset_index()
    print(f"change of the solid fraction against the pristine bed {args.bed} at the same tip "
          "depth [%]:")
    for row in wide.itertuples(index=False):
        cells = "  ".join(f"{name} {100 * getattr(row, name):+.1f}"
                          for name in ("under", "under_deeper", "beside", "far"))
        print(f"  {row.experiment_id} after blow {row.blow:2d} (tip {1e3 * row.tip_depth_m:.1f}"
              f" mm): {cells}")
    if args.out is not None:
        table.to_csv(args.out, index=False, float_format="%.6g")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
