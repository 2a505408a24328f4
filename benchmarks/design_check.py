"""The design ranking against reality, by simulation (issue: experimental design).

    python benchmarks/design_check.py --out benchmarks/results/design_check.csv

A campaign of unbounded replica set-ups (4 x 30 blows, K_v 6, K_z 15, 0.3 mm photo
error, 5 % increment scatter) is fitted; ``design.expected_information`` ranks a
default grid of candidate series (8 drop heights x 8 impactor diameters, unbounded,
30 blows) by the expected gain about K_v/K_z. For the best-, the median- and the
worst-ranked candidate, each replication draws a world from the posterior (the
population prefactors, a new bed preparation from the fitted spreads, the fitted
increment scatter and photo error), simulates that series, adds it to the campaign
and refits (``design.check_by_refit``). Printed per candidate: the sd of K_v/K_z
before, predicted after and realised after (mean over replications), the realised
shrinkage against the predicted one, and the ratio realised / predicted sd.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from granular_hammer.analysis import design
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.precision import enable_float64

enable_float64()  # the package computes in float64 (granular_hammer.precision)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=4)
    parser.add_argument("--impacts", type=int, default=30)
    parser.add_argument("--replications", type=int, default=4)
    parser.add_argument("--points", type=int, default=8)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    settings = InferenceSettings(chains=2, warmup=300, draws=400, hierarchical=False,
                                 chain_method="vectorized", progress_bar=False)
    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].iloc[:args.experiments]
    data = simulate_dataset(table.reset_index(drop=True), 6.0, 15.0, n_impacts=args.impacts,
                            noise_m=3e-4, increment_scatter=0.05, seed=args.seed,
                            solver="closed_form")
    start = time.perf_counter()
    idata, summary, _, _ = infer(data, settings)
    before = float(summary.loc["K_v/K_z", "sd"])
    candidates = design.default_candidates(data, n_impacts=args.impacts, points=args.points,
                                           confined=False)
    t0 = time.perf_counter()
    ranked = design.expected_information(idata.posterior, candidates, "K_v/K_z")
    rank_s = time.perf_counter() - t0
    chosen = ranked.iloc[[0, len(ranked) // 2, len(ranked) - 1]]
    print(f"campaign {args.experiments} x {args.impacts}: sd of K_v/K_z {before:.4g}; "
          f"{len(ranked)} candidates ranked in {rank_s:.1f} s", flush=True)
    check = design.check_by_refit(data, settings, idata.posterior, chosen,
                                  replications=args.replications, seed=args.seed,
                                  say=lambda line: print(line, flush=True))
    check["rank"] = check["candidate"].map(dict(zip(ranked["experiment_id"], ranked["rank"],
                                                    strict=True)))
    check["sd_before"] = before
    per = check.groupby(["rank", "candidate"]).agg(
        eig_nats=("eig_nats", "first"), predicted_sd=("predicted_sd", "first"),
        realised_sd=("realised_sd", "mean"), realised_sd_spread=("realised_sd", "std"),
        max_r_hat=("max_r_hat", "max")).reset_index()
    per["predicted_shrinkage"] = 1.0 - per["predicted_sd"] / before
    per["realised_shrinkage"] = 1.0 - per["realised_sd"] / before
    per["ratio_realised_to_predicted_sd"] = per["realised_sd"] / per["predicted_sd"]
    print(per.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    print(f"total {time.perf_counter() - start:.0f} s")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        check.to_csv(args.out, index=False)
        per.to_csv(args.out.with_name(args.out.stem + "_summary.csv"), index=False)


if __name__ == "__main__":
    main()
