"""Full posterior vs a SciPy least-squares point fit of the same campaign, side by side.

    python benchmarks/inference.py                       # 12 experiments x 100 impacts
    python benchmarks/inference.py --hierarchical        # the campaign default model
    python benchmarks/inference.py --out benchmarks/results/inference.csv

The campaign is simulated (unbounded replica set-ups, K_v = 6, K_z = 15, 0.3 mm photo
error, 10% increment scatter). The posterior is ``granular_hammer.inference.infer``
(NUTS, dense mass matrix from the Laplace start, one CPU device per chain, process-noise
likelihood); it is run three times and the wall times are reported, with the seconds
spent compiling in each (XLA tracing, lowering and compilation, summed from
``jax.monitoring``): first (nothing compiled), second in the same process (the
compiled potential, sampler and predictive draws are reused; numpyro re-traces its
sample collection loop), third after every in-memory cache is cleared, i.e. what a
new ``granular-hammer infer`` process on data of the same shape costs. JAX's
persistent compilation cache, which the command line switches on, starts empty in a
temporary folder (``--no-compile-cache`` leaves it off). The peer
is the model written with SciPy: ``solve_ivp`` (DOP853, terminal event at v = 0) per
blow, blows chained in Python,
and ``scipy.optimize.least_squares`` on (log K_v, log K_z) with finite-difference
Jacobians. Prints the ratio posterior time / point-fit time and ESS per second.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.precision import enable_float64

enable_float64()  # the package computes in float64 (granular_hammer.precision)

GRAVITY = 9.81
_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
                   "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile_seconds = [0.0]


def _on_event(event: str, duration: float, **_) -> None:
    if event in _COMPILE_EVENTS:
        _compile_seconds[0] += duration


jax.monitoring.register_event_duration_secs_listener(_on_event)


def campaign(n_experiments: int, n_impacts: int, seed: int = 0):
    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].reset_index(drop=True)
    table = table.iloc[np.arange(n_experiments) % len(table)].reset_index(drop=True)
    table["experiment_id"] = [f"e{k:02d}_{i}" for k, i in enumerate(table["experiment_id"])]
    return simulate_dataset(table, 6.0, 15.0, n_impacts=n_impacts, noise_m=3e-4,
                            increment_scatter=0.1, seed=seed, solver="closed_form")


def scipy_series(row, kv: float, kz: float, n_impacts: int, lam: float | None = None
                 ) -> np.ndarray:
    """One experiment's z_1..z_n with solve_ivp and a terminal event per blow (the
    Janssen-like law ``K_z rho g d lam^2 exp(z / lam)`` where ``lam`` is given)."""
    from scipy.integrate import solve_ivp

    d, rho = row.impactor_diameter_m, row.bulk_density_kg_m3
    m = row.impactor_mass_kg + row.hammer_mass_kg
    vi = np.sqrt(2 * GRAVITY * row.drop_height_m) * row.hammer_mass_kg / m

    def rhs(t, y):
        shape = y[0] ** 2 if lam is None else lam**2 * np.exp(y[0] / lam)
        return [y[1], -(kv * rho * d**2 * y[1] ** 2 + kz * rho * GRAVITY * d * shape) / m]

    def stop(t, y):
        return y[1]

    stop.terminal, stop.direction = True, -1
    z, out = row.initial_depth_m, np.empty(n_impacts)
    for n in range(n_impacts):
        sol = solve_ivp(rhs, (0.0, 10.0), [z, vi], method="DOP853", events=stop,
                        rtol=1e-10, atol=1e-13)
        z = sol.y_events[0][0][0]
        out[n] = z
    return out


def scipy_point_fit(dataset) -> dict:
    from scipy.optimize import least_squares

    from granular_hammer.paper import CONFINED_ABOVE

    depth, mask = dataset.padded()
    rows = list(dataset.experiments.itertuples())
    confined = [r.impactor_diameter_m / r.container_diameter_m >= CONFINED_ABOVE
                if np.isfinite(r.container_diameter_m) else False for r in rows]

    def residuals(log_k):
        kv, kz = np.exp(log_k[:2])
        ratio = np.exp(log_k[2]) if any(confined) else None
        model = np.stack([scipy_series(r, kv, kz, depth.shape[1],
                                       ratio * r.container_diameter_m if c else None)
                          for r, c in zip(rows, confined, strict=True)])
        return (model - depth)[mask]

    start = time.perf_counter()
    x0 = np.log([4.0, 10.0] + ([0.4] if any(confined) else []))  # lambda/D: the prior's median
    fit = least_squares(residuals, x0=x0, x_scale=1.0, xtol=1e-8)
    seconds = time.perf_counter() - start
    jac = fit.jac
    cov = np.linalg.inv(jac.T @ jac) * np.sum(fit.fun**2) / (fit.fun.size - fit.x.size)
    kv, kz = np.exp(fit.x[:2])
    return {"seconds": seconds, "K_v": kv, "K_z": kz, "K_v/K_z": kv / kz,
            "K_v/K_z_sd": kv / kz * np.sqrt(cov[0, 0] + cov[1, 1] - 2 * cov[0, 1]),
            "evaluations": int(fit.nfev + 2 * fit.njev if fit.njev else fit.nfev)}


def _fresh_process_state() -> None:
    """Forget every compiled program held in memory (JAX's and the package's own
    caches), as a new process would; the compilation cache on disk stays."""
    from granular_hammer import inference

    jax.clear_caches()
    inference.clear_caches()
    inference.bound_model.cache_clear()


def posterior(dataset, settings: InferenceSettings) -> dict:
    """Three timed fits: the first (nothing compiled yet), the second in the same
    process, the third after :func:`_fresh_process_state` (a new process finding
    the disk cache warm; without the cache it compiles everything again)."""
    runs = []
    for k in range(3):
        if k == 2:
            _fresh_process_state()
        _compile_seconds[0] = 0.0
        start = time.perf_counter()
        idata, table, diagnostics, _ = infer(dataset, settings)
        runs.append((time.perf_counter() - start, _compile_seconds[0]))
    steps = np.asarray(idata.sample_stats["n_steps"])
    (first, compile_first), (second, compile_second), (third, compile_third) = runs
    return {"seconds_first_run": first, "seconds_second_run": second,
            "seconds_new_process_run": third,
            "compile_seconds_first_run": compile_first,
            "compile_seconds_second_run": compile_second,
            "compile_seconds_new_process_run": compile_third,
            "K_v/K_z": table.loc["K_v/K_z", "mean"], "K_v/K_z_sd": table.loc["K_v/K_z", "sd"],
            "ess_bulk": table.loc["K_v/K_z", "ess_bulk"],
            "ess_per_s": table.loc["K_v/K_z", "ess_bulk"] / second,
            "ess_per_s_first_run": table.loc["K_v/K_z", "ess_bulk"] / first,
            "max_r_hat": diagnostics.max_r_hat, "divergences": diagnostics.divergences,
            "mean_leapfrog_steps": float(steps.mean())}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--experiments", type=int, default=12)
    parser.add_argument("--impacts", type=int, default=100)
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--hierarchical", action="store_true")
    parser.add_argument("--chain-method", default="parallel",
                        choices=["parallel", "vectorized", "sequential"],
                        help="parallel (default, as the command line): one CPU device per "
                             "chain")
    parser.add_argument("--skip-scipy", action="store_true")
    parser.add_argument("--no-compile-cache", action="store_true",
                        help="leave JAX's persistent compilation cache off (the command "
                             "line switches it on; here it starts empty in a temporary "
                             "folder)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if args.chain_method == "parallel" and args.chains > 1:
        import numpyro

        numpyro.set_host_device_count(args.chains)  # before JAX starts its CPU backend
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}) x "
          f"{jax.local_device_count()}, chains {args.chain_method}, "
          f"{platform.processor() or platform.machine()}, jax {jax.__version__}", flush=True)
    if not args.no_compile_cache:
        import tempfile

        from granular_hammer.compile_cache import enable_compilation_cache

        enable_compilation_cache(tempfile.mkdtemp(prefix="gh-bench-cache-"))
    dataset = campaign(args.experiments, args.impacts)
    settings = InferenceSettings(chains=args.chains, warmup=args.warmup, draws=args.draws,
                                 hierarchical=args.hierarchical, progress_bar=False,
                                 chain_method=args.chain_method)
    bayes = posterior(dataset, settings)
    print(f"posterior ({'hierarchical' if args.hierarchical else 'pooled'}, {args.chains} x "
          f"({args.warmup} + {args.draws})): {bayes['seconds_first_run']:.1f} s "
          f"({bayes['compile_seconds_first_run']:.1f} s compiling), again "
          f"{bayes['seconds_second_run']:.1f} s ({bayes['compile_seconds_second_run']:.1f} s "
          f"compiling), as a new process {bayes['seconds_new_process_run']:.1f} s "
          f"({bayes['compile_seconds_new_process_run']:.1f} s compiling; compilation cache "
          f"{'off' if args.no_compile_cache else 'on'}); K_v/K_z "
          f"{bayes['K_v/K_z']:.4f} ± {bayes['K_v/K_z_sd']:.4f}, ESS {bayes['ess_bulk']:.0f} "
          f"({bayes['ess_per_s']:.1f}/s), R-hat {bayes['max_r_hat']:.3f}, divergences "
          f"{bayes['divergences']}, {bayes['mean_leapfrog_steps']:.1f} leapfrog steps/iter",
          flush=True)
    rows = [{"method": "numpyro NUTS posterior", **bayes}]
    if not args.skip_scipy:
        point = scipy_point_fit(dataset)
        print(f"scipy least_squares point fit: {point['seconds']:.1f} s "
              f"({point['evaluations']} model evaluations); K_v/K_z {point['K_v/K_z']:.4f} "
              f"± {point['K_v/K_z_sd']:.4f} (least-squares sd)", flush=True)
        running = bayes['seconds_first_run'] - bayes['compile_seconds_first_run']
        print(f"ratio posterior / point fit: {bayes['seconds_first_run'] / point['seconds']:.2f}"
              f" with compilation (target <= 1); second run "
              f"{bayes['seconds_second_run'] / point['seconds']:.2f}; new process "
              f"{bayes['seconds_new_process_run'] / point['seconds']:.2f}; without any compiling "
              f"{running / point['seconds']:.2f}")
        rows.append({"method": "scipy least_squares", **point})
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        frame = pd.DataFrame(rows)
        frame.insert(0, "campaign", f"{args.experiments}x{args.impacts}")
        frame.to_csv(args.out, index=False)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
