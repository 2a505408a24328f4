"""Summarise a DEM stiffness study (issue 37.3): per folder the depth gained over the
common blows, late-blow rebound/set, force-based K_z, energy check, rest-rule check and
cost; the verdict (the two stiffest within 5 %, against the control's spread) and the
rigid-limit extrapolation. Writes study.json, study.md, depths.csv and study.png.

    .venv/bin/python scripts/dem_study.py data/dem/stiffness \
        --control tube40_k012000,tube40_k012000_resettled
    .venv/bin/python scripts/dem_study.py data/dem/stiffness \
        --pattern "tube40_k[01][49][28]000" --tag _stiffest   # 48000 and 192000 only
    .venv/bin/python scripts/dem_study.py data/dem/stiffness \
        --control tube40_k012000,tube40_k012000_resettled \
        --check damping=tube40_k768000,tube40_k768000_tau10 \
        --check "time step=tube40_k768000,tube40_k768000_dt24" \
        --compare "Hertz at glass's modulus=tube40_k1536000,tube40_hertz_e63"

The stiffness ladder (and its common blows) is the Hooke folders'; a Hertz folder is
in the table and compared by ``--compare`` (no rule judges that pair: it says where
glass's own elasticity puts the depth against the stiffest Hooke contacts). The Hertz
folders of one contact law are a ladder of their own, by Young's modulus
(``tube40_hertzve_e04``, ``_e16``, ``_e63``), judged by the same rule over the blows
its two stiffest members share (a softer one still short of them is left out and
named; ``ladders`` in study.json, a paragraph of study.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from granular_hammer.dem import convergence, early_stop
from granular_hammer.viz.dem_study import study_figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study", type=Path, help="folder holding the study's campaign folders")
    parser.add_argument("--pattern", default="tube40_*", help="campaign folders to read")
    parser.add_argument("--control", default=None,
                        help="two folders at the same stiffness, comma separated")
    parser.add_argument("--blows", type=int, default=None, help="common blows (default: all)")
    parser.add_argument("--tag", default="", help="written as study<TAG>.json/.md (and "
                        "depths<TAG>.csv), e.g. _stiffest for a pair read apart")
    parser.add_argument("--check", action="append", default=[], metavar="NAME=A,B",
                        help="a protocol check: folders A and B at one stiffness that "
                        "differ in one setting (the drag, the time step), judged over the "
                        "common blows and left out of the stiffness verdict; repeatable")
    parser.add_argument("--compare", action="append", default=[], metavar="NAME=A,B",
                        help="two folders side by side over their common blows, with the "
                        "control's spread, judged by no rule (e.g. a Hertz folder against "
                        "the stiffest Hooke one); repeatable")
    args = parser.parse_args()
    folders = sorted(p for p in args.study.glob(args.pattern)
                     if (p / "experiments.csv").exists())
    control = tuple(args.control.split(",")) if args.control else None
    if control and not all((args.study / c / "experiments.csv").exists() for c in control):
        control = None  # the control has not run yet
    checks, compared = ([(name, pair) for name, pair in
                         ((n, tuple(pair.split(","))) for n, pair in
                          (c.split("=", 1) for c in given))
                         if all((args.study / f / "experiments.csv").exists() for f in pair)]
                        for given in (args.check, args.compare))
    # a check's second folder is the same stiffness under another protocol: not a
    # stiffness of the study, and its blows do not set the study's common blows; nor
    # do a Hertz folder's (the ladder is the Hooke folders')
    protocol = {pair[1] for _, pair in checks}
    states = {f: convergence.read_folder(f)["state"] for f in folders}
    laws = {f: convergence.contact_law(state) for f, state in states.items()}
    stiffnesses = [f for f in folders if f.name not in protocol and laws[f] == "hooke"]
    blows = args.blows or convergence.common_blows(stiffnesses)
    table = convergence.study_table(folders, blows)
    result = convergence.verdict(table[~table["folder"].isin(protocol)], control)
    result["ladders"] = {}
    for law in sorted(set(laws.values()) - {"hooke"}):
        members = [f for f in folders if f.name not in protocol and laws[f] == law]
        # over the blows its two stiffest share: a softer member still running is left
        # out (and named) until it gets there, rather than cutting the verdict's blows
        column = convergence.LADDERS[law].column
        stiffest = sorted(members, key=lambda f: convergence.stiffness_settings(
            states[f])[column])[-2:]
        rows = convergence.study_table(
            [*members, *(args.study / c for c in control or ())],
            convergence.common_blows(stiffest))
        result["ladders"][law] = convergence.verdict(rows, control, law=law)
    result["checks"] = {}
    for name, pair in checks:  # each over its own pair's (and the control's) common blows
        members = [args.study / f for f in dict.fromkeys([*pair, *(control or ())])]
        result["checks"][name] = convergence.pair_check(
            convergence.study_table(members), pair, control)
    result["comparisons"] = {}
    for name, pair in compared:
        members = [args.study / f for f in dict.fromkeys([*pair, *(control or ())])]
        result["comparisons"][name] = convergence.pair_check(
            convergence.study_table(members), pair, control)
    result["control"] = list(control) if control else None
    result["folders"] = table.to_dict(orient="records")
    (args.study / f"study{args.tag}.json").write_text(json.dumps(result, indent=2) + "\n")
    text = convergence.study_markdown(table) + "\n\n" + convergence.verdict_markdown(result)
    for law, ladder in result["ladders"].items():
        name = {"hertz": "Hertz (pair granular)", "hertz_viscoelastic": "Viscoelastic Hertz"}
        text += (f"\n\n**{name.get(law, law)} contacts, by Young's modulus** (the same "
                 "rule, over the blows its two stiffest share): "
                 + convergence.verdict_markdown(ladder))
    for name, check in result["checks"].items():
        text += "\n\n" + convergence.pair_check_markdown(name, check)
    for name, comparison in result["comparisons"].items():
        text += "\n\n" + convergence.pair_check_markdown(name, comparison, judged=False)
    (args.study / f"study{args.tag}.md").write_text(text + "\n")
    depths = convergence.depth_table(folders)
    depths.to_csv(args.study / f"depths{args.tag}.csv", float_format="%.9g")
    study_figure(depths, table, {"hooke": result, **result["ladders"]},
                 args.study / f"study{args.tag}.png")
    early = early_stop.early_stop_table(folders)
    if len(early):
        text += ("\n\nA blow ended a fixed lag after its first stop, against the rest rule "
                 "(issue 37.5; `depth_after_stop_m`):\n\n" + early_stop.early_stop_markdown(early))
        (args.study / f"study{args.tag}.md").write_text(text + "\n")
    print(text)
    print({k: v for k, v in result.items() if k != "folders"})


if __name__ == "__main__":
    main()
