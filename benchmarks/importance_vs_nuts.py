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
an sd for ESS of a few thousand), and for some rows much more: a spread that a few
series barely pin down has a posterior tail like |tau|^-(n-1) out to its prior's
scale, so its sd rests on rare draws (on four clean tubes, two runs of 4 x 3000 NUTS
draws gave tau_K_z sds of 0.0061 and 0.0080, ArviZ's mcse_sd 0.0025). So each row is
also judged against the Monte Carlo error of the comparison (``--mc-aware``, the
default): a row passes where its difference is within the target or within twice the
two runs' combined error (NUTS's ``mcse_mean``/``mcse_sd``; the importance path's the
same scaled by sqrt(NUTS's ESS / its own), the shape of the posterior being the same),
and ``--nuts-seeds 2`` runs a second long NUTS to show what the reference itself can
tell (NUTS against NUTS, the same rule). ``--importance-seeds 0,1,2`` runs the
importance path at several seeds against the same long run (a bias shows as the same
sign at every seed; chance does not).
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


MEAN_TARGET, SD_TARGET = 0.1, 0.1
"""The issue's targets: means within 0.1 NUTS sd, sds within 10 %."""


def row_differences(a: pd.DataFrame, b: pd.DataFrame) -> pd.DataFrame:
    """Per summary row of both ``a`` (the run judged) and ``b`` (the long NUTS run): the
    mean's shift in ``b``'s sd, the sds' relative difference, the Monte Carlo error of
    each (``b``'s ``mcse_mean``/``mcse_sd``; ``a``'s the same scaled by sqrt(ess_b /
    ess_a)), and whether the row is within the target or twice that error."""
    common = [row for row in a.index if row in b.index]
    a, b = a.loc[common], b.loc[common]
    # rows the importance path does not judge (z_c, N_c) have no ESS of their own: the
    # median of the judged ones
    ess_a = a["ess_bulk"].fillna(a["ess_bulk"].median()).clip(lower=1.0)
    scale = np.sqrt(b["ess_bulk"] / ess_a)
    out = pd.DataFrame(index=common)
    out["mean_shift_sd"] = ((a["mean"] - b["mean"]) / b["sd"]).abs()
    out["sd_relative"] = (a["sd"] / b["sd"] - 1.0).abs()
    out["mean_mc_sd"] = np.hypot(1.0, scale) * b["mcse_mean"] / b["sd"]
    out["sd_mc_relative"] = np.hypot(1.0, scale) * b["mcse_sd"] / b["sd"]
    out["within"] = ((out["mean_shift_sd"] <= np.maximum(MEAN_TARGET, 2 * out["mean_mc_sd"]))
                     & (out["sd_relative"] <= np.maximum(SD_TARGET, 2 * out["sd_mc_relative"])))
    return out


def _compare(name: str, label: str, fit, long) -> dict:
    d = row_differences(fit.summary, long.summary)
    population = [r for r in d.index if r in {sites.DISPLAY_NAMES.get(p, p)
                                              for p in POPULATION}]
    worst_sd = d["sd_relative"].idxmax()
    return {"data": name, "run": label, "path": fit.diagnostics.path,
            "pareto_k": fit.diagnostics.pareto_k, "ok": fit.diagnostics.ok,
            "nuts_ok": long.diagnostics.ok, "nuts_min_ess_bulk": long.diagnostics.min_ess_bulk,
            "rows": len(d),
            "max_mean_shift_sd": float(d["mean_shift_sd"].max()),
            "worst_mean_row": str(d["mean_shift_sd"].idxmax()),
            "max_sd_relative": float(d["sd_relative"].max()), "worst_sd_row": str(worst_sd),
            "worst_sd_row_mc_relative": float(d.loc[worst_sd, "sd_mc_relative"]),
            "population_max_mean_shift_sd": float(d.loc[population, "mean_shift_sd"].max()),
            "population_max_sd_relative": float(d.loc[population, "sd_relative"].max()),
            "within_targets": bool(d["mean_shift_sd"].max() <= MEAN_TARGET
                                   and d["sd_relative"].max() <= SD_TARGET),
            "rows_beyond_mc": ";".join(d.index[~d["within"]]),
            "within_targets_or_mc_error": bool(d["within"].all())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="zero,large,confined,replica")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    parser.add_argument("--rows-out", default=None,
                        help="also write every row's differences here (csv)")
    parser.add_argument("--nuts-seeds", type=int, default=1,
                        help="long NUTS runs (a second one: NUTS against NUTS)")
    parser.add_argument("--importance-seeds", default=None,
                        help="the importance path at each of these seeds (comma-separated; "
                        "default: --seed), each against the same long NUTS run")
    args = parser.parse_args()
    import numpyro

    numpyro.set_host_device_count(4)
    base = InferenceSettings(progress_bar=False, seed=args.seed)
    rows, per_row = [], []
    for name in args.data.split(","):
        data = (load_dataset(shipped_data_dir()) if name == "replica"
                else campaign(*REGIMES[name], confined=name == "confined"))
        seeds = ([int(v) for v in args.importance_seeds.split(",")] if args.importance_seeds
                 else [args.seed])
        quick = [infer(data, replace(base, sampler="importance", seed=seed)) for seed in seeds]
        longs = [infer(data, replace(base, sampler="nuts", warmup=500, draws=2000,
                                     seed=args.seed + 1 + i)) for i in range(args.nuts_seeds)]
        pairs = [("importance" if len(seeds) == 1 else f"importance seed {seed}", fit, longs[0])
                 for seed, fit in zip(seeds, quick, strict=True)]
        pairs += [(f"nuts seed {args.seed + 2 + i}", other, longs[0])
                  for i, other in enumerate(longs[1:])]
        for label, fit, long in pairs:
            rows.append(_compare(name, label, fit, long))
            d = row_differences(fit.summary, long.summary)
            for column in ("mean", "sd", "hdi_3%", "hdi_97%"):
                d[f"{column}_run"] = fit.summary.loc[d.index, column]
                d[f"{column}_nuts"] = long.summary.loc[d.index, column]
            per_row.append(d.rename_axis("row").reset_index().assign(data=name, run=label))
            row = rows[-1]
            print(f"{name:9s} {label} [{row['path']}] (k-hat {row['pareto_k']:.2f}, verdict "
                  f"{'OK' if row['ok'] else 'CHECK'}): {row['rows']} rows, mean shift <= "
                  f"{row['max_mean_shift_sd']:.3f} sd ({row['worst_mean_row']}), sd within "
                  f"{100 * row['max_sd_relative']:.1f} % ({row['worst_sd_row']}); population "
                  f"{row['population_max_mean_shift_sd']:.3f} sd, "
                  f"{100 * row['population_max_sd_relative']:.1f} %; beyond target and MC "
                  f"error: {row['rows_beyond_mc'] or 'none'}", flush=True)
    table = pd.DataFrame(rows)
    print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.out, index=False, float_format="%.6g")
        print(f"wrote {args.out}")
    if args.rows_out:
        pd.concat(per_row).to_csv(args.rows_out, index=False, float_format="%.6g")
        print(f"wrote {args.rows_out}")
    return int(not np.all(table["within_targets_or_mc_error"]))


if __name__ == "__main__":
    main()
