"""Time to a converged posterior against a SciPy point fit, in three data regimes.

    python benchmarks/regimes.py --out benchmarks/results/regimes.csv

``--sampler`` picks the path (auto, the default: importance sampling at the Laplace
approximation where its checks hold, else NUTS; nuts; importance). Each regime is 12
unbounded replica set-ups x 100 blows of the paper's model (K_v
4.5, K_z 11, 0.3 mm photo error rounded to 0.1 mm) with a preparation-to-preparation
scatter of K_v and K_z and an impact-to-impact scatter of each increment of: zero
(clean data: the spreads' boundary), small (3 % each) and large (15 % each). Per
regime, in one process: the SciPy peer of ``benchmarks/inference.py`` (solve_ivp
with an event per blow, least_squares over log K_v, log K_z), then
``granular_hammer.inference.infer`` with the command line's model (hierarchical,
process noise) and the sampler settings given here (default: those of ``infer``,
4 chains, 150 warm-up, ``draws="auto"``: until every variable the verdict judges
has R-hat <= 1.01 and bulk and tail ESS >= 400), timed from the call to the summary. Printed:
seconds, leapfrog steps per iteration, divergences, max R-hat, min bulk and tail
ESS over the population-level parameters, ESS per second, and the ratio to the
point fit; converged says whether the targets hold. ``--data-seeds 0,1,2`` repeats
each regime on data sets simulated with those seeds. ``--repeat N`` times both N
times, alternating (the machine's load changes by 20-30 % within minutes), and
reports the medians; the first fit of the first regime includes the compilation.
Then, compiled: the same data fitted once more with seed + 1, which compiles nothing
(``posterior_compiled_s``, ``compiled_ratio_to_scipy``: the issue's "compiled and in
process" time).
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import replace
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.schema import Dataset
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference import sites
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.precision import enable_float64

enable_float64()  # the package computes in float64 (granular_hammer.precision)

REGIMES = {"zero": (0.0, 0.0), "small": (0.03, 0.03), "large": (0.15, 0.15),
           "confined": (0.0, 0.0)}
"""Preparation and impact scatter per regime; ``confined``: 4 tubes (d/D 0.30-0.40)."""


def campaign(preparation: float, scatter: float, n_experiments: int = 12,
             n_impacts: int = 100, seed: int = 0, kv: float = 4.5, kz: float = 11.0,
             confined: bool = False, scatter_convention: str = "median-one"):
    table = replica_experiments()
    lam = None
    if confined:  # four tubes, d/D 0.30-0.40, lambda = 0.25 D
        tube = table[table["container_diameter_m"].notna()].iloc[[0]]
        table = pd.concat([tube] * 4, ignore_index=True)
        ratios = np.linspace(0.30, 0.40, 4)
        table["container_diameter_m"] = table["impactor_diameter_m"] / ratios
        table["experiment_id"] = [f"tube_dD{r:.2f}" for r in ratios]
        n_experiments, lam = len(table), 0.25 * table["container_diameter_m"].to_numpy()
    else:
        table = table[table["container_diameter_m"].isna()].reset_index(drop=True)
        table = table.iloc[np.arange(n_experiments) % len(table)].reset_index(drop=True)
    table["experiment_id"] = [f"e{k:02d}_{i}" for k, i in enumerate(table["experiment_id"])]
    rng = np.random.default_rng(seed + 100)
    kv_e = kv * np.exp(preparation * rng.standard_normal(n_experiments))
    kz_e = kz * np.exp(preparation * rng.standard_normal(n_experiments))
    data = simulate_dataset(table, kv_e, kz_e, janssen_length=lam, n_impacts=n_impacts,
                            noise_m=3e-4, increment_scatter=scatter, seed=seed,
                            solver="closed_form", scatter_convention=scatter_convention)
    impacts = data.impacts.copy()
    impacts["depth_m"] = np.round(impacts["depth_m"] * 1e4) / 1e4  # photos to 0.1 mm
    return Dataset(data.experiments, impacts, f"regime p{preparation} s{scatter}")


TRUTH = {"K_v": 4.5, "K_z": 11.0}
"""The population values every regime is simulated at (:func:`campaign`'s defaults)."""


def truth_inside(table, confined: bool) -> bool:
    """Whether K_v, K_z (and lambda/D = 0.25 where confined) lie inside the summary's
    94 % intervals."""
    truth = dict(TRUTH, **({"lambda/D": 0.25} if confined else {}))
    return all(table.loc[name, "hdi_3%"] <= value <= table.loc[name, "hdi_97%"]
               for name, value in truth.items())


def command_seconds(data) -> tuple[tuple[float, float], tuple[float, float]]:
    """Wall clock of ``granular-hammer infer`` on ``data`` in a new process, with an
    empty compilation cache, then with the cache the first run left: ``((cold,
    warm) to exit, (cold, warm) to the posterior)``, the latter as the command
    prints it ("posterior in X s from the command's start": before it writes the
    outputs and plots)."""
    import os
    import re
    import subprocess
    import sys
    import tempfile

    from granular_hammer.cli import POSTERIOR_READY
    from granular_hammer.data.schema import write_dataset

    exe = Path(sys.executable).with_name("granular-hammer")
    seconds = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_dataset(data, Path(tmp) / "data")
        env = {**os.environ, "XDG_CACHE_HOME": str(Path(tmp) / "cache")}
        posterior = []
        for k in range(2):
            start = time.perf_counter()
            run = subprocess.run([str(exe), "infer", str(folder), "--out",
                                  str(Path(tmp) / f"out{k}")], env=env, check=True,
                                 capture_output=True, text=True)
            seconds.append(time.perf_counter() - start)
            found = re.search(re.escape(POSTERIOR_READY).replace(r"\{:\.1f\}", "([0-9.]+)"),
                              run.stdout)
            posterior.append(float(found.group(1)) if found else float("nan"))
    return (seconds[0], seconds[1]), (posterior[0], posterior[1])


def main() -> None:
    from inference import scipy_point_fit  # the peer of benchmarks/inference.py (same folder)

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--regimes", default="zero,small,large")
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=InferenceSettings.warmup)
    parser.add_argument("--draws", default="auto")
    parser.add_argument("--chain-method", default="parallel",
                        choices=["parallel", "vectorized", "sequential"])
    parser.add_argument("--seed", type=int, default=0, help="the sampler's seed (the data "
                        "stay the same)")
    parser.add_argument("--sampler", default="auto", choices=["auto", "nuts", "importance"],
                        help="auto (infer's default): importance sampling where its checks "
                             "hold, NUTS otherwise")
    parser.add_argument("--data-seeds", default="0", help="the data's seeds, comma-separated: "
                        "each regime once per data set (confined data is the fragile case: "
                        "whether importance sampling passes depends on the data)")
    parser.add_argument("--skip-scipy", action="store_true")
    parser.add_argument("--repeat", type=int, default=1,
                        help="time the point fit and the posterior this many times each, "
                             "alternating, and report the medians (the first posterior of the "
                             "first regime compiles: posterior_first_s)")
    parser.add_argument("--progress", action="store_true", help="the sampler's progress lines")
    parser.add_argument("--command", action="store_true",
                        help="also time the command line (`granular-hammer infer DIR --out "
                             "OUT` in a new process, from its start to its exit, outputs "
                             "and plots included): once with an empty compilation cache, "
                             "once with the cache that run left")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if args.chain_method == "parallel":
        import numpyro

        numpyro.set_host_device_count(args.chains)
    draws = args.draws if args.draws == "auto" else int(args.draws)
    print(f"device: {jax.devices()[0].device_kind} x {jax.local_device_count()}, "
          f"{platform.machine()}, jax {jax.__version__}; {args.chains} chains "
          f"{args.chain_method}, warm-up {args.warmup}, draws {draws}", flush=True)
    settings = InferenceSettings(chains=args.chains, warmup=args.warmup, draws=draws,
                                 chain_method=args.chain_method, progress_bar=args.progress,
                                 seed=args.seed, sampler=args.sampler)
    rows = []
    for name, data_seed in ((n, int(k)) for n in args.regimes.split(",")
                            for k in args.data_seeds.split(",")):
        data = campaign(*REGIMES[name], confined=name == "confined", seed=data_seed)
        scipy_seconds, posterior_seconds = [], []
        for _ in range(args.repeat):  # alternating, so that both see the same machine
            point = {"seconds": float("nan")} if args.skip_scipy else scipy_point_fit(data)
            scipy_seconds.append(point["seconds"])
            start = time.perf_counter()
            idata, table, diagnostics, _ = infer(data, settings)
            posterior_seconds.append(time.perf_counter() - start)
        # compiled: the same data once more with another seed (nothing left to compile)
        start = time.perf_counter()
        again = infer(data, replace(settings, seed=settings.seed + 1))
        compiled_seconds = time.perf_counter() - start
        seconds = float(np.median(posterior_seconds))
        point["seconds"] = float(np.median(scipy_seconds))
        population = [n for n in (sites.K_V, sites.K_Z, sites.RATIO, sites.A, sites.B,
                                  sites.NOISE, sites.SCATTER, sites.TAU_K_V, sites.TAU_K_Z)
                      if n in table.index or sites.DISPLAY_NAMES.get(n, n) in table.index]
        rows_ = table.loc[[sites.DISPLAY_NAMES.get(n, n) for n in population]]
        bulk, tail = float(rows_["ess_bulk"].min()), float(rows_["ess_tail"].min())
        r_hat = float(rows_["r_hat"].max())  # NaN on the importance path (no chains)
        divergences = int(np.asarray(idata.sample_stats["diverging"]).sum())
        steps = float(np.asarray(idata.sample_stats["n_steps"]).mean())
        converged = diagnostics.ok  # the verdict: k-hat and ESS, or R-hat, ESS, divergences
        row = {"regime": name, "data_seed": data_seed, "path": diagnostics.path,
               "pareto_k": diagnostics.pareto_k,
               "posterior_s": seconds, "scipy_s": point["seconds"],
               "posterior_first_s": posterior_seconds[0], "repeats": args.repeat,
               "ratio_to_scipy": seconds / point["seconds"],
               "posterior_compiled_s": compiled_seconds,
               "compiled_ratio_to_scipy": compiled_seconds / point["seconds"],
               "compiled_path": again.diagnostics.path, "compiled_ok": again.diagnostics.ok,
               "draws_per_chain": int(idata.posterior.sizes["draw"]),
               "leapfrog_per_iteration": steps, "divergences": divergences,
               "max_r_hat": r_hat, "min_ess_bulk": bulk, "min_ess_tail": tail,
               "ess_per_s": min(bulk, tail) / seconds, "converged": converged,
               "K_v": table.loc["K_v", "mean"], "K_v_sd": table.loc["K_v", "sd"],
               "K_z": table.loc["K_z", "mean"], "K_z_sd": table.loc["K_z", "sd"],
               "scipy_K_v": point.get("K_v"), "scipy_K_z": point.get("K_z"),
               "truth_inside_94": truth_inside(table, name == "confined")}
        if args.command:
            (row["command_cold_s"], row["command_warm_s"]), (
                row["command_posterior_cold_s"], row["command_posterior_warm_s"]) = (
                command_seconds(data))
            for which in ("cold", "warm"):
                row[f"command_{which}_ratio"] = row[f"command_{which}_s"] / point["seconds"]
                row[f"command_posterior_{which}_ratio"] = (
                    row[f"command_posterior_{which}_s"] / point["seconds"])
            print(f"{name:6s} command: posterior after {row['command_posterior_cold_s']:.1f} s, "
                  f"exit after {row['command_cold_s']:.1f} s (empty cache); "
                  f"{row['command_posterior_warm_s']:.1f} s, {row['command_warm_s']:.1f} s "
                  "(warm cache)", flush=True)
        rows.append(row)
        print(f"{name:6s} (data seed {data_seed}) posterior {seconds:6.1f} s "
              f"({diagnostics.path}, k-hat "
              f"{diagnostics.pareto_k:.2f}, {row['draws_per_chain']} draws/chain, "
              f"{steps:.1f} leapfrog/iteration, {divergences} divergences, R-hat {r_hat:.3f}, "
              f"ESS bulk {bulk:.0f} tail {tail:.0f}, {row['ess_per_s']:.1f} ESS/s, "
              f"{'converged' if converged else 'NOT converged'}, truth "
              f"{'inside' if row['truth_inside_94'] else 'OUTSIDE'} the 94 % intervals); "
              f"scipy {point['seconds']:.1f} s;"
              f" ratio {row['ratio_to_scipy']:.2f}; compiled (seed + 1) {compiled_seconds:.1f} s"
              f" ({again.diagnostics.path}, {'OK' if again.diagnostics.ok else 'CHECK'}), ratio"
              f" {row['compiled_ratio_to_scipy']:.2f}", flush=True)
    frame = pd.DataFrame(rows)
    print(frame.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        frame.to_csv(args.out, index=False)


if __name__ == "__main__":
    main()
