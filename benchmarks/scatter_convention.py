"""What the process-noise convention does to K_z: data whose increment factors have
mean one, fitted by the model, whose factors have median one.

    python benchmarks/scatter_convention.py --out benchmarks/results/scatter_convention.csv

The model (``inference/kalman.py``) multiplies each blow's increment by ``exp(eta)``,
``eta ~ N(0, s^2)``: median one, mean ``exp(s^2 / 2)`` (1.0113 at s = 0.15). Data
made with factors of mean one (``exp(eta - s^2 / 2)``) have every increment about 1 %
smaller on average than the model expects at the same K_v and K_z. Per seed, this
simulates the regime benchmark's campaign (``benchmarks/regimes.py``: 12 unbounded
set-ups x 100 blows, K_v 4.5, K_z 11, 0.3 mm photo error rounded to 0.1 mm, no
preparation scatter) with impact scatter ``--scatter`` under both conventions from
the same random numbers, fits each with ``infer`` at its defaults, and prints the
posterior of K_z, K_v and s against the truth: the shift of K_z in its posterior sd
and in per cent, and whether the truth lies inside the 94 % interval.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))  # the regime benchmark's campaign

from regimes import campaign  # noqa: E402

from granular_hammer.data.synthetic import SCATTER_CONVENTIONS  # noqa: E402
from granular_hammer.inference import sites  # noqa: E402
from granular_hammer.inference.fit import InferenceSettings, infer  # noqa: E402

TRUTH = {sites.K_V: 4.5, sites.K_Z: 11.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--scatter", type=float, default=0.15, help="impact scatter s")
    parser.add_argument("--impacts", type=int, default=100)
    parser.add_argument("--out", default=None, help="CSV of the fits")
    args = parser.parse_args()
    rows = []
    for seed in range(args.seeds):
        for convention in SCATTER_CONVENTIONS:
            data = campaign(0.0, args.scatter, n_impacts=args.impacts, seed=seed,
                            kv=TRUTH[sites.K_V], kz=TRUTH[sites.K_Z],
                            scatter_convention=convention)
            _, table, diagnostics, _ = infer(data, InferenceSettings(progress_bar=False,
                                                                     seed=seed))
            row = {"seed": seed, "convention": convention, "path": diagnostics.path,
                   "ok": diagnostics.ok, "scatter_true": args.scatter,
                   "scatter_mean": table.loc[sites.SCATTER, "mean"]}
            for name, truth in TRUTH.items():
                mean, sd = table.loc[name, "mean"], table.loc[name, "sd"]
                row.update({f"{name}_mean": mean, f"{name}_sd": sd,
                            f"{name}_shift_sd": (mean - truth) / sd,
                            f"{name}_shift_percent": 100 * (mean / truth - 1),
                            f"{name}_inside_94": bool(table.loc[name, "hdi_3%"] <= truth
                                                      <= table.loc[name, "hdi_97%"])})
            rows.append(row)
            print(f"seed {seed} {convention:>10}: K_z {row['K_z_mean']:.3f} +- "
                  f"{row['K_z_sd']:.3f} ({row['K_z_shift_percent']:+.1f} %, "
                  f"{row['K_z_shift_sd']:+.2f} sd), K_v {row['K_v_mean']:.3f} +- "
                  f"{row['K_v_sd']:.3f}, s {row['scatter_mean']:.3f}, {diagnostics.path}, "
                  f"verdict {'OK' if diagnostics.ok else 'CHECK'}", flush=True)
    table = pd.DataFrame(rows)
    columns = ["K_z_shift_percent", "K_z_shift_sd", "K_v_shift_percent", "K_v_shift_sd",
               "K_z_inside_94", "K_v_inside_94"]
    print(table.groupby("convention")[columns].mean().to_string(float_format="%.2f"))
    paired = (table[table.convention == "mean-one"].set_index("seed")["K_z_mean"]
              / table[table.convention == "median-one"].set_index("seed")["K_z_mean"])
    print(f"K_z(mean-one data) / K_z(median-one data), same random numbers: "
          f"{np.mean(paired):.4f} (seeds {', '.join(f'{v:.4f}' for v in paired)}); the "
          f"factors' means differ by exp(s^2/2) = {np.exp(args.scatter**2 / 2):.4f}")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.out, index=False, float_format="%.6g")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
