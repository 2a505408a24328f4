# %% [markdown]
# # Quick start: simulate, infer, check
#
# Simulate a small campaign with known prefactors, infer `K_v`, `K_z` and their ratio
# with numpyro (NUTS, float64), and look at the posterior predictive. Plain-text
# notebook (jupytext percent format). The test suite runs it with tiny sampling
# settings (`NOTEBOOK_FAST=1`); the default settings are for real use.

# %%
import os
from pathlib import Path

import numpy as np

import granular_hammer as gh
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.precision import enable_float64
from granular_hammer.viz.plots import pair_plot, posterior_predictive_plot

enable_float64()  # the package computes in float64 (granular_hammer.precision)

FAST = os.environ.get("NOTEBOOK_FAST", "0") == "1"
OUT = Path(os.environ.get("NOTEBOOK_OUT", "notebook_output")) / "quick_start"
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## One experiment, one model call
# `impact_series` integrates each blow with diffrax (a fixed-interval ODE in a
# log-energy coordinate) and chains the blows with `lax.scan`.

# %%
fig1b = gh.Experiment(impactor_diameter=0.05, impactor_mass=0.46, hammer_mass=0.209,
                      drop_height=0.255, bulk_density=1550.0, initial_depth=0.05)
truth = gh.Prefactors(inertial=6.0, friction=15.0)
series = gh.impact_series(fig1b, truth, 125)
exact = gh.closed_form_series(fig1b, truth, 125)
print(f"z_125 = {1e3 * float(series.depth[-1]):.2f} mm; diffrax - closed form = "
      f"{float(np.max(np.abs(series.depth - exact.depth))):.1e} m")
print(f"crossover: z_c = {1e3 * float(fig1b.crossover_depth(6.0, 15.0)):.1f} mm, "
      f"N_c = {float(fig1b.crossover_impacts(6.0, 15.0)):.2f}")

# %% [markdown]
# ## A simulated campaign with noise
# Four unbounded experiments of the replica table, 40 blows, 0.3 mm photo error and
# 10 % impact-to-impact scatter.

# %%
table = replica_experiments()
table = table[table["experiment_id"].isin(
    ["fig2a_h100", "fig2a_h400", "fig2b_d16", "fig2c_steel"])].reset_index(drop=True)
data = simulate_dataset(table, 6.0, 15.0, n_impacts=25 if FAST else 40, noise_m=3e-4,
                        increment_scatter=0.1, seed=3, solver="closed_form")
print(len(data.impacts), "depths")

# %% [markdown]
# ## Posterior
# Pooled prefactors here (a hierarchical model is the default for real campaigns);
# process noise (Kalman filter over the latent depths) is the default likelihood.

# %%
settings = InferenceSettings(chains=2 if FAST else 4, warmup=60 if FAST else 500,
                             draws=60 if FAST else 500, hierarchical=False,
                             progress_bar=not FAST)
idata, summary, diagnostics, problem = infer(data, settings)
print(summary.loc[["K_v", "K_z", "K_v/K_z", "A", "B", "sigma_m"],
                  ["mean", "sd", "hdi_3%", "hdi_97%", "r_hat", "ess_bulk"]])
print(diagnostics.verdict())

# %% [markdown]
# ## Posterior predictive and pair plot

# %%
posterior_predictive_plot(idata, OUT / "posterior_predictive.png")
pair_plot(idata, OUT / "pair.png")
idata.to_netcdf(str(OUT / "posterior.nc"))
print("wrote", sorted(p.name for p in OUT.iterdir()))
