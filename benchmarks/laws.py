"""Fit time of each friction law on the same data, side by side in one process.

    python benchmarks/laws.py                                  # 6 experiments x 60 blows
    python benchmarks/laws.py --out benchmarks/results/laws.csv

The data are simulated with the power law (n = 1.6, K_v = 6, K_z = 15, 0.2 mm photo
error, 3 % increment scatter) on unbounded replica set-ups. Each row is one
``granular_hammer.inference.infer`` (pooled prefactors, process noise, the same
chains, warm-up and draws), timed from the call to the summary: ``lateral`` with the
closed form (the reference), ``lateral`` with diffrax (the same law through the
integrator: what the integrator itself costs), ``lateral+tip`` and
``lateral+hardening`` (closed form, one more parameter each) and ``power`` (no closed
form: by quadrature of the solution's
integral form, the default, and with diffrax; the Kalman filter's slope comes from
the equation, so the solver is differentiated once, by the Jacobian).
Every fit is run twice and the second (compiled) time is reported with the first;
the ratio column is the second time over lateral/closed form's.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.precision import enable_float64

enable_float64()  # the package computes in float64 (granular_hammer.precision)

CANDIDATES = [("lateral", "closed_form"), ("lateral", "diffrax"),
              ("lateral+tip", "closed_form"), ("lateral+hardening", "closed_form"),
              ("power", "quadrature"), ("power", "diffrax")]


def campaign(n_experiments: int, n_impacts: int, seed: int = 0):
    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].iloc[:n_experiments]
    return simulate_dataset(table.reset_index(drop=True), 6.0, 15.0, n_impacts=n_impacts,
                            noise_m=2e-4, increment_scatter=0.03, seed=seed, solver="diffrax",
                            law="power", law_parameters={"n": 1.6})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=6)
    parser.add_argument("--impacts", type=int, default=60)
    parser.add_argument("--chains", type=int, default=2)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    data = campaign(args.experiments, args.impacts)
    base = InferenceSettings(chains=args.chains, warmup=args.warmup, draws=args.draws,
                             hierarchical=False, chain_method="vectorized", progress_bar=False)
    rows = []
    for law, solver in CANDIDATES:
        settings = replace(base, law=law, solver=solver)
        times = []
        for _ in range(2):
            start = time.perf_counter()
            idata, table, diagnostics, _ = infer(data, settings)
            times.append(time.perf_counter() - start)
        steps = float(np.asarray(idata.sample_stats["n_steps"]).mean())
        extra = {"power": "n", "lateral+tip": "K_p", "lateral+hardening": "beta"}.get(law)
        rows.append({
            "law": law, "solver": solver, "first_s": times[0], "second_s": times[1],
            "leapfrog_per_iteration": steps, "min_ess_bulk": diagnostics.min_ess_bulk,
            "max_r_hat": diagnostics.max_r_hat, "divergences": diagnostics.divergences,
            "K_z": table.loc["K_z", "mean"],
            "extra": f"{extra} = {table.loc[extra, 'mean']:.3f} +- {table.loc[extra, 'sd']:.3f}"
            if extra else ""})
        print(f"{law:12s} {solver:12s} {times[0]:7.1f} s first, {times[1]:7.1f} s compiled, "
              f"{steps:5.1f} leapfrog/iteration, R-hat {diagnostics.max_r_hat:.3f}, "
              f"{rows[-1]['extra']}", flush=True)
    frame = pd.DataFrame(rows)
    frame["ratio_to_closed_form_lateral"] = frame["second_s"] / frame["second_s"].iloc[0]
    print(frame.to_string(index=False, float_format=lambda x: f"{x:.3g}"))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        frame.to_csv(args.out, index=False, float_format="%.6g")


if __name__ == "__main__":
    main()
