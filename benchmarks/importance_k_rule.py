"""Which k-hat should the importance path accept on confined data? (issue 38.6)

    .venv/bin/python benchmarks/importance_k_rule.py --data-seeds 0,1,2 --seeds 0,1,2,3 \
        --k-max 0.7,0.5 --out benchmarks/results/importance_k_rule.csv

Runs ``infer`` at its defaults on the confined regime of ``regimes.py`` (four clean
tubes) for each data seed, fit seed and acceptance threshold on confined data
(``importance.CONFINED_K_MAX``), and records per fit: the path taken, every
importance round's draws and k-hat (from the module's log), K_z's posterior sd and
the time. On the path NUTS takes, its sd is the reference for that data set; with
``--nuts-reference`` a forced NUTS fit per data set is added. Times are comparable
only within one run (shared cores).
"""

from __future__ import annotations

import argparse
import io
import logging
import math
import re
import sys
import time
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))  # the regime benchmark's campaign

from regimes import REGIMES, campaign  # noqa: E402

import granular_hammer as gh  # noqa: E402
from granular_hammer.inference import importance  # noqa: E402
from granular_hammer.inference.fit import InferenceSettings, infer  # noqa: E402

ROUND = re.compile(r"importance round (\d+): (\d+) draws, Pareto k-hat ([\d.]+)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data-seeds", default="0,1,2")
    parser.add_argument("--seeds", default="0,1,2,3")
    parser.add_argument("--k-max", default="0.7,0.5",
                        help="acceptance thresholds on confined data, comma-separated")
    parser.add_argument("--nuts-reference", action="store_true",
                        help="also one forced NUTS fit per data set (seed 0)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    gh.enable_float64()
    log = io.StringIO()
    handler = logging.StreamHandler(log)
    logger = logging.getLogger("granular_hammer.inference.importance")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    rows = []
    default = importance.CONFINED_K_MAX
    for data_seed in (int(v) for v in args.data_seeds.split(",")):
        data = campaign(*REGIMES["confined"], confined=True, seed=data_seed)
        infer(data, InferenceSettings(seed=99))  # compiles everything the fits use
        runs = [(float(k), seed, "auto") for seed in (int(v) for v in args.seeds.split(","))
                for k in args.k_max.split(",")]
        if args.nuts_reference:
            runs.append((float("nan"), 0, "nuts"))
        for k_max, seed, sampler in runs:
            importance.CONFINED_K_MAX = default if math.isnan(k_max) else k_max
            log.truncate(0)
            log.seek(0)
            start = time.perf_counter()
            _, table, diagnostics, _ = infer(data, InferenceSettings(seed=seed, sampler=sampler))
            seconds = time.perf_counter() - start
            rounds = [(int(n), float(k)) for _, n, k in ROUND.findall(log.getvalue())]
            row = {"data_seed": data_seed, "seed": seed, "sampler": sampler, "k_max": k_max,
                   "path": diagnostics.path, "pareto_k": diagnostics.pareto_k,
                   "ok": diagnostics.ok, "rounds": ";".join(f"{n}@{k:.2f}" for n, k in rounds),
                   "K_z_sd": float(table.loc["K_z", "sd"]), "seconds": seconds}
            rows.append(row)
            print(", ".join(f"{key} {value}" for key, value in row.items()), flush=True)
    importance.CONFINED_K_MAX = default
    if args.out:
        pd.DataFrame(rows).to_csv(args.out, index=False)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
