"""Summarise a DEM stiffness study (issue 37.3): per folder the depth gained over the
common blows, late-blow rebound/set, force-based K_z, energy check, rest-rule check and
cost; the verdict (the two stiffest within 5 %, against the control's spread) and the
rigid-limit extrapolation. Writes study.json, study.md and depths.csv.

    .venv/bin/python scripts/dem_study.py data/dem/stiffness \
        --control tube40_k012000,tube40_k012000_resettled
    .venv/bin/python scripts/dem_study.py data/dem/stiffness \
        --pattern "tube40_k[01][49][28]000" --tag _stiffest   # 48000 and 192000 only
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from granular_hammer.dem import convergence


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study", type=Path, help="folder holding the study's campaign folders")
    parser.add_argument("--pattern", default="tube40_k*", help="campaign folders to read")
    parser.add_argument("--control", default=None,
                        help="two folders at the same stiffness, comma separated")
    parser.add_argument("--blows", type=int, default=None, help="common blows (default: all)")
    parser.add_argument("--tag", default="", help="written as study<TAG>.json/.md (and "
                        "depths<TAG>.csv), e.g. _stiffest for a pair read apart")
    args = parser.parse_args()
    folders = sorted(p for p in args.study.glob(args.pattern)
                     if (p / "experiments.csv").exists())
    control = tuple(args.control.split(",")) if args.control else None
    if control and not all((args.study / c / "experiments.csv").exists() for c in control):
        control = None  # the control has not run yet
    table = convergence.study_table(folders, args.blows)
    result = convergence.verdict(table, control)
    result["control"] = list(control) if control else None
    result["folders"] = table.to_dict(orient="records")
    (args.study / f"study{args.tag}.json").write_text(json.dumps(result, indent=2) + "\n")
    text = convergence.study_markdown(table) + "\n\n" + convergence.verdict_markdown(result)
    (args.study / f"study{args.tag}.md").write_text(text + "\n")
    convergence.depth_table(folders).to_csv(args.study / f"depths{args.tag}.csv",
                                            float_format="%.9g")
    early = convergence.early_stop_table(folders)
    if len(early):
        text += ("\n\nA blow ended a fixed lag after its first stop, against the rest rule "
                 "(issue 37.5; `depth_after_stop_m`):\n\n" + convergence.early_stop_markdown(early))
        (args.study / f"study{args.tag}.md").write_text(text + "\n")
    print(text)
    print({k: v for k, v in result.items() if k != "folders"})


if __name__ == "__main__":
    main()
