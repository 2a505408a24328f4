"""Simulation-based calibration (Talts et al. 2018) of the two noise models.

Each replication draws the pooled model's parameters (K_v, K_z, photo error sigma,
increment scatter) from the priors, simulates a small campaign **with process
noise** (each blow's increment scattered, photo error, a few missed photos),
fits it with the process-noise model and with the measurement-only model, and
records the rank of the truth among thinned posterior draws and whether the
central 50% and 94% intervals cover it. A calibrated model gives uniform ranks
and coverage at the nominal rates; the measurement-only model, misspecified for
such data, is expected to under-cover.

    python benchmarks/sbc.py --replications 40 --out benchmarks/results/sbc
    # or one process per core, then pool:
    python benchmarks/sbc.py --replications 20 --seed 1 --out /tmp/sbc1 &
    python benchmarks/sbc.py --replications 20 --seed 2 --out /tmp/sbc2
    python benchmarks/sbc.py --merge /tmp/sbc1 /tmp/sbc2 --out benchmarks/results/sbc

writes ``sbc_replications.csv`` (one row per replication, model and parameter),
``sbc_coverage.csv`` (coverage with binomial sd, chi-square of the rank
histogram) and ``sbc_ranks.png``. ``--quick`` is a smoke run (tests use it).
``--law lateral+hardening`` calibrates the history term instead: beta is drawn from
its prior too, the campaign is simulated and fitted with that law, and beta joins
the parameters checked (``--noise process`` fits only the process-noise model).
``--default-path`` fits as ``infer`` does by default (4 chains, 150 warm-up,
``draws="auto"``, ``--sampler auto``: importance sampling at the Laplace
approximation where its checks hold, NUTS otherwise; pooled, since the truth is drawn
from the pooled prior), and the tables count the fits per path:

    python benchmarks/sbc.py --default-path --noise process --replications 100 \
        --out benchmarks/results/sbc_default_path
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

import granular_hammer as gh  # noqa: F401  (enables float64)
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.schema import DataError, DataWarning
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.inference.model import Priors
from granular_hammer.physics.parameters import ImpactorCannotStopError
from granular_hammer.precision import enable_float64

enable_float64()  # the package computes in float64 (granular_hammer.precision)

EXPERIMENTS = ["fig2a_h100", "fig2a_h400", "fig2b_d16", "fig2c_steel"]
PARAMETERS = ["K_v", "K_z", "K_v_over_K_z"]


def draw_truth(rng: np.random.Generator, priors: Priors,
               hardening: bool = False) -> dict[str, float]:
    """One draw of the pooled process-noise model's prior (with beta where the law has
    the history term)."""
    kv = math.exp(rng.normal(*priors.log_inertial))
    kz = math.exp(rng.normal(*priors.log_friction))
    truth = {"K_v": kv, "K_z": kz, "K_v_over_K_z": kv / kz,
             "sigma_m": math.exp(rng.normal(*priors.log_noise)),
             "increment_scatter": abs(rng.normal(0.0, priors.increment_scatter))}
    if hardening:
        kind, loc, scale = priors.law_prior("beta")  # the law table's: normal
        truth["beta"] = float(rng.normal(loc, scale))
    return truth


def parameters_of(law: str) -> list[str]:
    """The parameters whose calibration a run with ``law`` checks."""
    return PARAMETERS + (["beta"] if law == "lateral+hardening" else [])


def rank_and_coverage(draws: np.ndarray, truth: float) -> dict[str, float]:
    lo50, hi50, lo94, hi94 = np.quantile(draws, [0.25, 0.75, 0.03, 0.97])
    return {"rank": int(np.sum(draws < truth)), "n_draws": int(draws.size),
            "in50": bool(lo50 <= truth <= hi50), "in94": bool(lo94 <= truth <= hi94),
            "posterior_mean": float(draws.mean()), "posterior_sd": float(draws.std())}


def run(replications: int, n_impacts: int, warmup: int, draws, chains: int, thin: int,
        seed: int, out: Path, law: str = "lateral",
        noise_models: tuple[str, ...] = ("process", "measurement"),
        sampler: str = "nuts") -> pd.DataFrame:
    priors = Priors()
    table = replica_experiments()
    table = table[table["experiment_id"].isin(EXPERIMENTS)].reset_index(drop=True)
    rng = np.random.default_rng(seed)
    rows, skipped = [], []
    out.mkdir(parents=True, exist_ok=True)
    names = parameters_of(law)
    for r in range(replications):
        truth = draw_truth(rng, priors, hardening="beta" in names)
        try:
            with warnings.catch_warnings():
                # a depth that rises by more than the noise the data checks assume is
                # what a prior draw of a large photo error does: expected here
                warnings.simplefilter("ignore", DataWarning)
                data = simulate_dataset(table, truth["K_v"], truth["K_z"],
                                        n_impacts=n_impacts, noise_m=truth["sigma_m"],
                                        increment_scatter=truth["increment_scatter"],
                                        missing_fraction=0.03, seed=seed * 100_000 + r,
                                        solver="closed_form", law=law,
                                        law_parameters={"beta": truth.get("beta", 0.0)})
        except (ImpactorCannotStopError, DataError, RuntimeError) as err:
            # A prior draw whose photo error puts a depth above z0 is refused by the data
            # checks: skipped and counted (a small conditioning of the prior on the data);
            # so is one whose bed softens so fast (beta << 0) that a blow fails to solve.
            print(f"[{r + 1}/{replications}] skipped: {err}", flush=True)
            skipped.append(r)
            continue
        for noise in noise_models:
            # One chain: numpyro's single-chain progress-bar loop reuses the compiled
            # sampler from one fit to the next (its silent loop recompiles each time).
            settings = InferenceSettings(chains=chains, warmup=warmup, draws=draws,
                                         seed=seed + r, hierarchical=False, noise=noise,
                                         progress_bar=chains == 1, law=law, sampler=sampler)
            start = time.perf_counter()
            idata, summary, diagnostics, _ = infer(data, settings)
            seconds = time.perf_counter() - start
            for name in names:
                values = np.asarray(idata.posterior[name]).reshape(chains, -1)[:, ::thin]
                row = {"replication": r, "model": noise, "parameter": name,
                       "truth": truth[name], "sigma_true_m": truth["sigma_m"],
                       "scatter_true": truth["increment_scatter"],
                       "divergences": diagnostics.divergences,
                       "max_r_hat": diagnostics.max_r_hat, "seconds": seconds,
                       "path": diagnostics.path, "verdict_ok": diagnostics.ok}
                row.update(rank_and_coverage(values.ravel(), truth[name]))
                rows.append(row)
        frame = pd.DataFrame(rows)
        frame.to_csv(out / "sbc_replications.csv", index=False)  # survives an interruption
        done = frame[frame.replication == r]
        print(f"[{r + 1}/{replications}] K_v={truth['K_v']:.3g} K_z={truth['K_z']:.3g} "
              f"sigma={1e3 * truth['sigma_m']:.2g} mm scatter={truth['increment_scatter']:.2g}: "
              + "; ".join(f"{m} 94%-cover {int(g.in94.sum())}/{len(g)} ({g.seconds.iloc[0]:.0f} s)"
                          for m, g in done.groupby("model")), flush=True)
    (out / "sbc_skipped.txt").write_text(f"{len(skipped)} of {replications} draws skipped\n")
    return pd.DataFrame(rows)


def coverage_table(frame: pd.DataFrame, bins: int = 10) -> pd.DataFrame:
    from scipy.stats import chi2

    rows = []
    for (model, name), g in frame.groupby(["model", "parameter"]):
        n = len(g)
        counts = np.histogram(g["rank"] / g["n_draws"], bins=bins, range=(0, 1))[0]
        expected = n / bins
        stat = float(np.sum((counts - expected) ** 2 / expected))
        rows.append({"model": model, "parameter": name, "replications": n,
                     "coverage50": g.in50.mean(),
                     "coverage50_sd": math.sqrt(0.25 / n),
                     "coverage94": g.in94.mean(),
                     "coverage94_sd": math.sqrt(0.94 * 0.06 / n),
                     "rank_chi2": stat, "rank_chi2_p": float(chi2.sf(stat, bins - 1)),
                     "divergent_fits": int((g.divergences > 0).sum()),
                     "importance_fits": int((g["path"] == "importance").sum())
                     if "path" in g else 0,
                     "fits_not_ok": int((~g["verdict_ok"].astype(bool)).sum())
                     if "verdict_ok" in g else 0,
                     "median_seconds": float(g.seconds.median())})
    return pd.DataFrame(rows)


def rank_plot(frame: pd.DataFrame, path: Path, bins: int = 10) -> None:
    from granular_hammer.viz.plots import pyplot

    plt = pyplot()
    models = sorted(frame.model.unique())
    names = [name for name in PARAMETERS + ["beta"] if name in set(frame.parameter)]
    fig, axes = plt.subplots(len(models), len(names), figsize=(3.4 * len(names),
                                                               3 * len(models)),
                             squeeze=False)
    for i, model in enumerate(models):
        for j, name in enumerate(names):
            g = frame[(frame.model == model) & (frame.parameter == name)]
            ax = axes[i, j]
            ax.hist(g["rank"] / g["n_draws"], bins=bins, range=(0, 1), color="C0", alpha=0.8)
            n = len(g)
            ax.axhline(n / bins, color="k", lw=1)
            band = 1.96 * math.sqrt(n / bins * (1 - 1 / bins))
            ax.axhspan(n / bins - band, n / bins + band, color="0.85", zorder=0)
            ax.set_title(f"{model}: {name.replace('_over_', '/')} "
                         f"(94% cover {g.in94.mean():.2f})", fontsize=9)
            ax.set_xlabel("normalised rank of the truth")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_summary(frame: pd.DataFrame, out: Path) -> None:
    """``sbc_coverage.csv`` and ``sbc_ranks.png`` from the per-replication rows."""
    table = coverage_table(frame)
    table.to_csv(out / "sbc_coverage.csv", index=False, float_format="%.4g")
    rank_plot(frame, out / "sbc_ranks.png")
    print(table.to_string(index=False, float_format=lambda x: f"{x:.3g}"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--replications", type=int, default=40)
    parser.add_argument("--impacts", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--draws", default="200", help="draws per chain, or auto")
    parser.add_argument("--chains", type=int, default=2)
    parser.add_argument("--thin", type=int, default=4)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="benchmarks/results/sbc")
    parser.add_argument("--quick", action="store_true", help="2 replications, tiny chains")
    parser.add_argument("--law", default="lateral", choices=["lateral", "lateral+hardening"],
                        help="the open-bed law simulated and fitted (lateral+hardening: "
                             "beta drawn from its prior and checked too)")
    parser.add_argument("--noise", default="process,measurement",
                        help="noise models to fit, comma separated")
    parser.add_argument("--sampler", default="nuts", choices=["auto", "nuts", "importance"])
    parser.add_argument("--default-path", action="store_true",
                        help="fit as infer does by default: 4 chains, 150 warm-up, draws "
                             "auto, sampler auto (overrides those options)")
    parser.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                        help="only pool the sbc_replications.csv of earlier runs (e.g. one "
                             "per core, different --seed) into --out")
    args = parser.parse_args(argv)
    if args.merge:
        frames = []
        for k, folder in enumerate(args.merge):
            frame = pd.read_csv(Path(folder) / "sbc_replications.csv")
            frame["replication"] = frame["replication"] + 100_000 * k
            frames.append(frame)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        frame = pd.concat(frames, ignore_index=True)
        frame.to_csv(out / "sbc_replications.csv", index=False)
        write_summary(frame, out)
        return 0
    if args.default_path:
        args.chains, args.warmup, args.draws, args.sampler = 4, 150, "auto", "auto"
    if args.quick:
        args.replications, args.impacts, args.thin = 2, 15, 1
        if not args.default_path:
            args.warmup, args.draws = 40, 40
    draws = args.draws if args.draws == "auto" else int(args.draws)
    out = Path(args.out)
    frame = run(args.replications, args.impacts, args.warmup, draws, args.chains,
                args.thin, args.seed, out, args.law, tuple(args.noise.split(",")),
                args.sampler)
    write_summary(frame, out)
    print(f"wrote {out / 'sbc_replications.csv'}, {out / 'sbc_coverage.csv'}, "
          f"{out / 'sbc_ranks.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
