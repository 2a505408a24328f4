"""Forward and gradient cost of the campaign model: diffrax path vs closed form (and a
SciPy solve_ivp peer), measured side by side in one run.

    python benchmarks/forward.py                 # 30 experiments x 125 impacts (issue 2)
    python benchmarks/forward.py --sweep         # 1..1000 experiments x 10..1000 impacts
    python benchmarks/forward.py --out benchmarks/results/forward.csv
    python benchmarks/forward.py --accuracy      # error and cost against the step count

Prints cost per impact and the ratios diffrax / closed form; timings are medians of
repeated calls after compilation (compile time reported separately). "diffrax" is
the package default (``UnrolledERK``: diffrax's Tsit5 tableau, stages written out,
16 fixed steps per blow); "diffrax_stage_loop" is the same solve with
``diffrax.Tsit5()`` itself, whose stages run in a loop.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

import granular_hammer as gh
from granular_hammer.inference.likelihood import campaign_depths
from granular_hammer.precision import enable_float64

enable_float64()  # the package computes in float64 (granular_hammer.precision)


def campaign(n_experiments: int, seed: int = 0):
    """Experiments spread over the paper's ranges."""
    rng = np.random.default_rng(seed)
    return gh.Experiment(
        impactor_diameter=rng.uniform(0.016, 0.05, n_experiments),
        impactor_mass=rng.uniform(0.06, 0.46, n_experiments),
        hammer_mass=np.full(n_experiments, 0.209),
        drop_height=rng.uniform(0.05, 0.5, n_experiments),
        bulk_density=rng.choice([570.0, 1550.0, 4800.0], n_experiments),
        container_diameter=np.full(n_experiments, np.inf),
        initial_depth=np.full(n_experiments, 0.05),
    )


def _time(fn, *args, repeat=5):
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - start
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - start)
    return compile_s, float(np.median(runs))


def scipy_peer(experiments, kv, kz, n_impacts):
    """The same model with scipy solve_ivp (DOP853, terminal event at v = 0) per blow."""
    from types import SimpleNamespace

    from inference import scipy_series  # the peer shared with benchmarks/inference.py

    e = jax.tree.map(np.asarray, experiments)
    rows = [SimpleNamespace(impactor_diameter_m=e.impactor_diameter[k],
                            impactor_mass_kg=e.impactor_mass[k],
                            hammer_mass_kg=e.hammer_mass[k], drop_height_m=e.drop_height[k],
                            bulk_density_kg_m3=e.bulk_density[k],
                            initial_depth_m=e.initial_depth[k])
            for k in range(len(e.impactor_diameter))]
    return np.stack([scipy_series(r, kv, kz, n_impacts) for r in rows])


SOLVERS = {"diffrax": ("diffrax", gh.SolverOptions()),
           "diffrax_stage_loop": ("diffrax", gh.SolverOptions(solver=diffrax.Tsit5())),
           "closed_form": ("closed_form", gh.SolverOptions())}


def measure(n_experiments, n_impacts, with_scipy=False, solvers=SOLVERS, reverse_mode=True):
    experiments = campaign(n_experiments)
    law = jnp.zeros(n_experiments, int)  # the lateral law everywhere
    rows = {}
    for name, (method, options) in solvers.items():
        def forward(kv, kz, method=method, options=options):
            local = gh.Prefactors(jnp.full(n_experiments, kv), jnp.full(n_experiments, kz),
                                  jnp.ones(n_experiments))
            return jnp.sum(campaign_depths(local, experiments, n_impacts, law, method,
                                           options))

        def reverse(kv, kz, method=method, options=options):
            return jnp.sum(gh.campaign_series(experiments, gh.Prefactors(kv, kz), n_impacts,
                                              options=options, method=method).depth)

        c_f, t_f = _time(jax.jit(forward), 6.0, 15.0)
        c_g, t_g = _time(jax.jit(jax.grad(forward, argnums=(0, 1))), 6.0, 15.0)
        c_r, t_r = (_time(jax.jit(jax.grad(reverse, argnums=(0, 1))), 6.0, 15.0)
                    if reverse_mode else (float("nan"), float("nan")))
        rows[name] = dict(forward_s=t_f, gradient_s=t_g, reverse_gradient_s=t_r,
                            compile_forward_s=c_f, compile_gradient_s=c_g)
    if with_scipy:
        start = time.perf_counter()
        scipy_peer(experiments, 6.0, 15.0, n_impacts)
        rows["scipy"] = dict(forward_s=time.perf_counter() - start)
    return rows


def accuracy_table(n_impacts: int = 125, steps=(4, 6, 8, 12, 16, 24), n_timed: int = 30):
    """Max |z_N(diffrax) - z_N(closed form)| over the paper's 16 corners and 125 blows
    (K_z = 15 and a weak K_z = 1), and the cost per impact at 30 experiments, per step
    count: the data for choosing the fixed step count."""
    import itertools

    from granular_hammer.physics.closed_form import closed_form_campaign

    corners = np.array(list(itertools.product([0.016, 0.05], [0.06, 0.46], [570.0, 4800.0],
                                              [0.05, 0.5])))
    experiments = gh.Experiment(corners[:, 0], corners[:, 1], np.full(16, 0.209), corners[:, 3],
                                corners[:, 2], initial_depth=np.full(16, 0.05))
    table = []
    for n in steps:
        options = gh.SolverOptions(steps=n)
        errors = {}
        for kz in (15.0, 1.0):
            prefactors = gh.Prefactors(6.0, kz)
            ode = gh.campaign_series(experiments, prefactors, n_impacts, options=options).depth
            exact = closed_form_campaign(experiments, prefactors, n_impacts).depth
            errors[kz] = float(jnp.max(jnp.abs(ode - exact)))
        cost = measure(n_timed, n_impacts, solvers={"diffrax": ("diffrax", options)})["diffrax"]
        work = n_timed * n_impacts
        row = {"steps": n, "max_error_m_Kz15": errors[15.0], "max_error_m_Kz1": errors[1.0],
               "forward_us_per_impact": cost["forward_s"] / work * 1e6,
               "gradient_us_per_impact": cost["gradient_s"] / work * 1e6}
        print(f"{n:3d} steps: max error {row['max_error_m_Kz15']:.1e} m (K_z 15), "
              f"{row['max_error_m_Kz1']:.1e} m (K_z 1); forward "
              f"{row['forward_us_per_impact']:.2f} us, gradient "
              f"{row['gradient_us_per_impact']:.2f} us per impact", flush=True)
        table.append(row)
    return table


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--experiments", type=int, default=30)
    parser.add_argument("--impacts", type=int, default=125)
    parser.add_argument("--sweep", action="store_true")
    parser.add_argument("--scipy", action="store_true", help="also time the SciPy peer")
    parser.add_argument("--accuracy", action="store_true",
                        help="error against the closed form and cost per step count")
    parser.add_argument("--out", default=None, help="CSV file for the table")
    args = parser.parse_args()
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), "
          f"{platform.processor() or platform.machine()}, jax {jax.__version__}")
    if args.accuracy:
        table = accuracy_table()
        if args.out:
            import pandas as pd

            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            pd.DataFrame(table).to_csv(args.out, index=False)
            print(f"wrote {args.out}")
        return
    grid = ([(e, n) for e in (1, 10, 100, 1000) for n in (10, 100, 1000)]
            if args.sweep else [(args.experiments, args.impacts)])
    table = []
    for n_exp, n_imp in grid:
        work = n_exp * n_imp
        big = work > 100_000  # 1000 x 1000: the default solver and the closed form only
        rows = measure(n_exp, n_imp, with_scipy=args.scipy and work <= 10_000,
                       solvers={k: v for k, v in SOLVERS.items()
                                if not (big and k == "diffrax_stage_loop")},
                       reverse_mode=not big)
        d, c = rows["diffrax"], rows["closed_form"]
        line = (f"{n_exp:5d} exp x {n_imp:5d} impacts | per impact: diffrax fwd "
                f"{d['forward_s'] / work * 1e6:8.3f} us, "
                f"grad {d['gradient_s'] / work * 1e6:8.3f} us"
                f" | closed form fwd {c['forward_s'] / work * 1e6:8.3f} us, grad "
                f"{c['gradient_s'] / work * 1e6:8.3f} us | ratio diffrax/closed: fwd "
                f"{d['forward_s'] / c['forward_s']:5.2f}, "
                f"grad {d['gradient_s'] / c['gradient_s']:5.2f}"
                f" | plain reverse-mode grad: "
                f"diffrax {d['reverse_gradient_s'] / work * 1e6:.3f} us,"
                f" closed {c['reverse_gradient_s'] / work * 1e6:.3f} us")
        if "diffrax_stage_loop" in rows:
            loop = rows["diffrax_stage_loop"]
            line += (f" | diffrax.Tsit5 stage loop fwd {loop['forward_s'] / work * 1e6:.3f} us, "
                     f"grad {loop['gradient_s'] / work * 1e6:.3f} us (unrolled is "
                     f"{loop['forward_s'] / d['forward_s']:.1f}x / "
                     f"{loop['gradient_s'] / d['gradient_s']:.1f}x faster)")
        if "scipy" in rows:
            s = rows["scipy"]["forward_s"]
            line += (f" | scipy {s / work * 1e6:.1f} us/impact, speed-up vs scipy: diffrax "
                     f"{s / d['forward_s']:.0f}x, closed {s / c['forward_s']:.0f}x")
        print(line, flush=True)
        for method, r in rows.items():
            table.append({"experiments": n_exp, "impacts": n_imp, "method": method, **r})
    if args.out:
        import pandas as pd

        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(table).to_csv(args.out, index=False)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
