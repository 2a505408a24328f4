"""What the history term's per-blow factor costs a law that does not use it: the
Kalman-filter likelihood's value and gradient, side by side in one process.

    python benchmarks/hardening_cost.py                      # 13 replica series x 100 blows
    python benchmarks/hardening_cost.py --out benchmarks/results/hardening_cost.csv

The impact chain multiplies blow N's friction by N^beta only where a law that can
occur has the history term (``laws.may_harden``, static, from ``LawChoice.used``).
Both rows evaluate the same lateral-law likelihood of the same data: ``skipped``
with the laws that occur (``used = (lateral,)``: no factor), ``computed`` with
lateral+hardening declared possible (``used = (lateral, lateral+hardening)``, beta
absent: the factor N^0 = 1 is computed at every blow). Timings alternate between the
two, ``--repeats`` rounds of ``--calls`` calls each, and the minimum per call is
reported; the likelihoods must agree to the last digit (they are the same model).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.kalman import SeriesParameters
from granular_hammer.inference.likelihood import campaign_log_likelihood
from granular_hammer.physics.laws import LATERAL, LATERAL_HARDENING, law_choice
from granular_hammer.precision import enable_float64

enable_float64()  # the package computes in float64 (granular_hammer.precision)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impacts", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--calls", type=int, default=20)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].reset_index(drop=True)
    data = simulate_dataset(table, 6.0, 15.0, n_impacts=args.impacts, noise_m=2e-4,
                            increment_scatter=0.03, seed=0, solver="closed_form")
    depth, mask = (jnp.asarray(x) for x in data.padded())
    experiments = data.experiment_batch()
    n = depth.shape[0]
    lateral = np.full(n, LATERAL.index)

    def program(used):
        choice = law_choice(lateral, used)

        def log_lik(kv, kz):
            p = SeriesParameters(kv, kz, None, jnp.full(n, 2e-4), jnp.full(n, 0.03))
            return jnp.sum(campaign_log_likelihood(p, experiments, depth, mask, choice))

        return jax.jit(jax.value_and_grad(log_lik, argnums=(0, 1)))

    kv, kz = jnp.full(n, 6.0), jnp.full(n, 15.0)
    programs = {"skipped": program([LATERAL.index]),
                "computed": program([LATERAL.index, LATERAL_HARDENING.index])}
    values = {name: float(jax.block_until_ready(g(kv, kz))[0]) for name, g in programs.items()}
    best = {name: np.inf for name in programs}
    for _ in range(args.repeats):
        for name, g in programs.items():  # alternating: the machine's drift hits both
            start = time.perf_counter()
            for _ in range(args.calls):
                jax.block_until_ready(g(kv, kz))
            best[name] = min(best[name], (time.perf_counter() - start) / args.calls)
    rows = [{"factor": name, "series": n, "impacts": args.impacts,
             "ms_per_value_and_grad": 1e3 * best[name], "log_likelihood": values[name],
             "ratio": best[name] / best["skipped"]} for name in programs]
    frame = pd.DataFrame(rows)
    print(frame.to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    if values["skipped"] != values["computed"]:
        raise SystemExit(f"the two likelihoods differ: {values}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        frame.to_csv(args.out, index=False)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
