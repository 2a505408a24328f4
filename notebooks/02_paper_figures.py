# %% [markdown]
# # Reproducing the paper's figures, with uncertainty
#
# The paper's measurements are not public: this notebook runs on the shipped
# **synthetic** replica of its campaign (`data/replica`, truths in `truth.json`),
# and on any data set of yours (set `DATA_DIR`). It fits each series with the
# paper's master curve, derives `A` and `B` from the crossover scaling, and
# regenerates Figs. 1b-4. Plain-text notebook (jupytext percent format): open it
# with Jupyter + jupytext, or run it as a script.

# %%
import json
import math
import os
from pathlib import Path

import granular_hammer as gh
from granular_hammer.analysis.phenomenology import fit_dataset, scaling_prefactors
from granular_hammer.data.schema import load_dataset
from granular_hammer.data.shipped import shipped_data_dir
from granular_hammer.precision import enable_float64
from granular_hammer.viz import paper_figures as figures

enable_float64()  # the package computes in float64 (granular_hammer.precision)

DATA_DIR = Path(os.environ.get("DATA_DIR", shipped_data_dir()))
OUT = Path(os.environ.get("NOTEBOOK_OUT", "notebook_output")) / "paper_figures"
OUT.mkdir(parents=True, exist_ok=True)
dataset = load_dataset(DATA_DIR)
print(gh.__name__, "float64:", __import__("jax").config.jax_enable_x64)
print(len(dataset.experiments), "experiments,", len(dataset.impacts), "depths")

# %% [markdown]
# ## Master-curve fits per experiment
# `z_c`, `N_c` from `(z_N - z_0)/z_c = (N/N_c)/(1 + N/N_c)^(2/3)`; `alpha` from the
# confined form. Least-squares sd (a lower bound when increments scatter).

# %%
table = fit_dataset(dataset)
print(table[["experiment_id", "d_over_D", "z_c_m", "z_c_m_sd", "N_c", "N_c_sd", "alpha",
             "alpha_sd"]].to_string(float_format=lambda x: f"{x:.4g}"))

# %% [markdown]
# ## A and B, and the prefactors they imply

# %%
scaling = scaling_prefactors(table)
print(f"A = {scaling.A.slope:.3f} ± {scaling.A.slope_sd:.3f}   (paper 1.1)")
print(f"B = {scaling.B.slope:.2f} ± {scaling.B.slope_sd:.2f}   (paper 15)")
print(f"K_v/K_z = {scaling.ratio:.3f} ± {scaling.ratio_sd:.3f}   (paper 0.4 ± 0.2)")
truth_file = DATA_DIR / "truth.json"
if truth_file.exists():
    truth = json.loads(truth_file.read_text())
    kv, kz = truth["K_v"], truth["K_z"]
    print(f"truth: A = {math.sqrt(3 * kv / kz):.3f}, B = {2 * math.sqrt(3 * kv**3 / kz):.2f}, "
          f"K_v/K_z = {kv / kz:.3f}")
    print("The master curve is an interpolation; with z_0 = 50 mm the scaling estimates are "
          "biased, which the ODE posterior (notebook 01) is not.")

# %% [markdown]
# ## The figures

# %%
paths = [
    figures.figure_single_series(dataset, OUT / "fig1b_series.png"),
    figures.figure_energy(dataset, OUT / "fig2a_energy.png"),
    figures.figure_diameter(dataset, OUT / "fig2b_diameter.png"),
    figures.figure_density(dataset, OUT / "fig2c_density.png"),
    figures.figure_master_curve(dataset, table, OUT / "fig3a_master_curve.png"),
    figures.figure_crossover_scaling(table, scaling, OUT / "fig3bc_scaling.png"),
    figures.figure_confinement(dataset, table, OUT / "fig4_confinement.png"),
]
for path in paths:
    assert path.stat().st_size > 0
print("\n".join(str(p) for p in paths))
