# %% [markdown]
# # Confinement: from N^(1/3) to ln N
#
# Near the walls of a narrow container the quasi-static friction grows like
# `exp(z/lambda)` (Janssen-like screening) instead of `z^2`. This notebook shows
# the change of law with the model, checks the friction-only limit against its
# closed form, measures the exponent alpha of the paper's fit as d/D grows, and
# infers `lambda/D` from a small simulated campaign. Plain-text notebook (jupytext
# percent format); the test suite runs it with `NOTEBOOK_FAST=1`.

# %%
import os
from pathlib import Path

import numpy as np
import pandas as pd

import granular_hammer as gh
from granular_hammer.analysis.phenomenology import fit_dataset
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.physics.closed_form import friction_only_depths
from granular_hammer.precision import enable_float64
from granular_hammer.viz.plots import pyplot

enable_float64()  # the package computes in float64 (granular_hammer.precision)

FAST = os.environ.get("NOTEBOOK_FAST", "0") == "1"
OUT = Path(os.environ.get("NOTEBOOK_OUT", "notebook_output")) / "confinement"
OUT.mkdir(parents=True, exist_ok=True)
JANSSEN_RATIO = 0.25  # lambda = 0.25 D, as in the shipped replica

# %% [markdown]
# ## The law changes with d/D

# %%
d = 0.033
ratios = [0.1, 0.2, 0.3, 0.35, 0.4]
n = 200
plt = pyplot()
fig, ax = plt.subplots(figsize=(5.5, 3.8))
for r in ratios:
    e = gh.Experiment(d, 0.21, 0.209, 0.255, 1550.0, container_diameter=d / r,
                      initial_depth=0.002)
    p = gh.Prefactors(6.0, 15.0, janssen_length=JANSSEN_RATIO * d / r)
    confined = r >= 0.3
    z = gh.impact_series(e, p, n, law=confined).depth
    ax.semilogx(np.arange(1, n + 1), 1e3 * np.asarray(z), label=f"d/D = {r}"
                + (" (confined law)" if confined else ""))
ax.set_xlabel("impact number N")
ax.set_ylabel("depth $z_N$ [mm]")
ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(OUT / "law_vs_confinement.png", dpi=110)
plt.close(fig)

# %% [markdown]
# ## Friction-only limit: the ln N closed form
# With `K_v -> 0`, `z_N = lambda ln[exp(z_0/lambda) + N v_i^2 L0 T0^2 / lambda^3]`.

# %%
e = gh.Experiment(d, 0.21, 0.209, 0.255, 1550.0, container_diameter=d / 0.4)
p = gh.Prefactors(1e-9, 15.0, janssen_length=JANSSEN_RATIO * d / 0.4)
model = gh.impact_series(e, p, 100, law=True).depth
limit = friction_only_depths(e, p, 100, law=True)
print(f"max |diffrax - closed form| = {float(np.max(np.abs(model - limit))):.2e} m")
assert float(np.max(np.abs(model - limit))) < 1e-8

# %% [markdown]
# ## alpha versus d/D (the paper's Fig. 4 inset)

# %%
rows = [dict(experiment_id=f"dD{int(100 * r)}", impactor_diameter_m=d, impactor_mass_kg=0.21,
             hammer_mass_kg=0.209, drop_height_m=0.255, bulk_density_kg_m3=1550.0,
             container_diameter_m=d / r, initial_depth_m=0.002) for r in ratios]
experiments = pd.DataFrame(rows)
lam = np.where(np.array(ratios) >= 0.3, JANSSEN_RATIO * d / np.array(ratios), np.nan)
campaign = simulate_dataset(experiments, 6.0, 15.0, janssen_length=lam, n_impacts=200,
                            solver="closed_form")
alphas = fit_dataset(campaign)[["experiment_id", "d_over_D", "alpha", "alpha_sd"]]
print(alphas.to_string(float_format=lambda x: f"{x:.3f}"))

# %% [markdown]
# ## Inferring lambda/D
# Two unbounded and two confined experiments, process noise and photo error; the
# model `auto` uses the confined law where d/D >= 0.3.

# %%
small = experiments.iloc[[0, 1, 3, 4]].reset_index(drop=True)
lam_small = np.where(small["impactor_diameter_m"] / small["container_diameter_m"] >= 0.3,
                     JANSSEN_RATIO * small["container_diameter_m"], np.nan)
data = simulate_dataset(small.assign(initial_depth_m=0.05), 6.0, 15.0, janssen_length=lam_small,
                        n_impacts=25 if FAST else 60, noise_m=3e-4, increment_scatter=0.1,
                        seed=5, solver="closed_form")
settings = InferenceSettings(chains=2 if FAST else 4, warmup=60 if FAST else 500,
                             draws=60 if FAST else 500, hierarchical=False,
                             progress_bar=not FAST)
idata, summary, diagnostics, problem = infer(data, settings)
print("\n".join(problem.notes))
print(summary.loc[["K_v", "K_z", "K_v/K_z", "lambda/D"], ["mean", "sd", "hdi_3%", "hdi_97%"]])
print(diagnostics.verdict())
