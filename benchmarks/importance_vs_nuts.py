"""The importance path against a long NUTS run: equal, not just faster (issue 38.6).

    python benchmarks/importance_vs_nuts.py --out benchmarks/results/importance_vs_nuts.csv

Per data set (the regimes of ``benchmarks/regimes.py``: zero scatter, 15 % / 15 %,
confined; and the shipped replica), ``infer`` at its defaults with ``--sampler
importance`` (importance sampling first; it says so where it falls back to NUTS),
then NUTS with 4 chains x (500 warm-up + 2000 draws). For every summary row the
importance mean's distance from NUTS's in NUTS's posterior sd, and the relative
difference of the sds; printed per data set: the largest of each, over all rows and
over the population-level rows, against the targets 0.1 sd and 10 %. NUTS's own
Monte Carlo error is in both (with 8000 draws, about 0.02 sd in a mean and 1-2 % in
an sd for ESS of a few thousand).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))  # the regime benchmark's campaign

from regimes import REGIMES, campaign  # noqa: E402

from granular_hammer.data.schema import load_dataset  # noqa: E402
from granular_hammer.data.shipped import shipped_data_dir  # noqa: E402
from granular_hammer.inference import sites  # noqa: E402
from granular_hammer.inference.fit import InferenceSettings, infer  # noqa: E402

POPULATION = (sites.K_V, sites.K_Z, sites.RATIO, sites.A, sites.B, sites.NOISE,
              sites.SCATTER, sites.TAU_K_V, sites.TAU_K_Z, sites.LAMBDA_OVER_D)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="zero,large,confined,replica")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    import numpyro

    numpyro.set_host_device_count(4)
    base = InferenceSettings(progress_bar=False, seed=args.seed)
    rows = []
    for name in args.data.split(","):
        data = (load_dataset(shipped_data_dir()) if name == "replica"
                else campaign(*REGIMES[name], confined=name == "confined"))
        quick = infer(data, replace(base, sampler="importance"))
        long = infer(data, replace(base, sampler="nuts", warmup=500, draws=2000,
                                   seed=args.seed + 1))
        a, b = quick.summary, long.summary
        common = [row for row in a.index if row in b.index]
        shift = ((a.loc[common, "mean"] - b.loc[common, "mean"]) / b.loc[common, "sd"]).abs()
        spread = (a.loc[common, "sd"] / b.loc[common, "sd"] - 1.0).abs()
        population = [r for r in common if r in {sites.DISPLAY_NAMES.get(p, p)
                                                 for p in POPULATION}]
        row = {"data": name, "path": quick.diagnostics.path,
               "pareto_k": quick.diagnostics.pareto_k, "ok": quick.diagnostics.ok,
               "nuts_ok": long.diagnostics.ok, "nuts_min_ess_bulk": long.diagnostics.min_ess_bulk,
               "rows": len(common),
               "max_mean_shift_sd": float(shift.max()),
               "worst_mean_row": str(shift.idxmax()),
               "max_sd_relative": float(spread.max()), "worst_sd_row": str(spread.idxmax()),
               "population_max_mean_shift_sd": float(shift[population].max()),
               "population_max_sd_relative": float(spread[population].max()),
               "within_targets": bool(shift.max() <= 0.1 and spread.max() <= 0.1)}
        rows.append(row)
        print(f"{name:9s} {row['path']} (k-hat {row['pareto_k']:.2f}, verdict "
              f"{'OK' if row['ok'] else 'CHECK'}): {len(common)} rows, mean shift <= "
              f"{row['max_mean_shift_sd']:.3f} sd ({row['worst_mean_row']}), sd within "
              f"{100 * row['max_sd_relative']:.1f} % ({row['worst_sd_row']}); population "
              f"{row['population_max_mean_shift_sd']:.3f} sd, "
              f"{100 * row['population_max_sd_relative']:.1f} %", flush=True)
    table = pd.DataFrame(rows)
    print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.out, index=False, float_format="%.6g")
        print(f"wrote {args.out}")
    return int(not np.all(table["within_targets"]))


if __name__ == "__main__":
    main()
