# %% [markdown]
# # Virtual experiments: the paper's model on DEM depths
#
# `data/dem` holds depth series from discrete-element simulations (LAMMPS) of the
# paper's experiment: the first data the package's model did not generate (see
# `data/dem/README.md`; they are simulations, not measurements). This notebook plots
# them, asks without any model whether the resistance depends on depth alone (both
# of the paper's laws say so), and fits the paper's law and the law with a friction
# that hardens with the blows (`lateral+hardening`) to compare them. Plain-text
# notebook (jupytext percent format); the test suite runs it with `NOTEBOOK_FAST=1`
# (three series, twelve blows, tiny sampling), which shows the mechanics but not the
# numbers: those come from the full run (`NOTEBOOK_FAST=0`, every series: 71 s on one
# core on 2026-12-21) or from the kept record, `data/dem/analysis/`.

# %%
import json
import os
import warnings
from pathlib import Path

import numpy as np

from granular_hammer.analysis.resistance import resistance_scaling
from granular_hammer.data.schema import Dataset, load_dataset
from granular_hammer.inference.compare import pointwise_loo, truncate
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.inference.posterior import predictive_residuals, residual_summary
from granular_hammer.paper import CONFINED_ABOVE
from granular_hammer.precision import enable_float64
from granular_hammer.viz.plots import posterior_predictive_plot, pyplot

enable_float64()  # the package computes in float64 (granular_hammer.precision)

FAST = os.environ.get("NOTEBOOK_FAST", "0") == "1"
OUT = Path(os.environ.get("NOTEBOOK_OUT", "notebook_output")) / "virtual_experiments"
OUT.mkdir(parents=True, exist_ok=True)
HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
DEM = Path(os.environ.get("DEM_DIR", HERE.parent / "data" / "dem"))

# %% [markdown]
# ## The data set and where it came from

# %%
dem = load_dataset(DEM)
provenance = json.loads((DEM / "provenance.json").read_text())
print(f"engine: {provenance['engine']}")
cost = provenance["cost"]
print(f"{len(dem.experiment_ids)} series, {len(dem.impacts)} depths; "
      f"{cost['blows']} blows cost {cost['wall_clock_s'] / 3600:.1f} hours of one core")
for exp_id, series in provenance["series"].items():
    print(f"  {exp_id:20s} {series['blows_done']:3d} blows  {series['status']}")

# %% [markdown]
# ## The series: no `N^(1/3)` regime
# The advance `z_N - z_0` on logarithmic axes, with the slopes 1 and 1/3 of the
# paper's two unbounded regimes; the tubes (d/D >= 0.3) in the second panel against
# ln N.

# %%
plt = pyplot()
fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8))
confined = dict(zip(dem.experiment_ids, dem.confinement() >= CONFINED_ABOVE, strict=True))
z0 = dem.experiments.set_index("experiment_id")["initial_depth_m"]
for exp_id, g in dem.impacts.groupby("experiment_id", sort=False):
    n, advance = g["impact"].to_numpy(), 1e3 * (g["depth_m"].to_numpy() - z0[exp_id])
    if confined[exp_id]:
        bx.semilogx(n, advance, "o-", ms=3, label=exp_id)
    else:
        ax.loglog(n, advance, "o-", ms=3, label=exp_id)
n = np.arange(1, 31)
ax.loglog(n[:8], 5 * n[:8], "k--", lw=0.8, label="slope 1")
ax.loglog(n, 15 * (n / 5) ** (1 / 3), "k:", lw=0.8, label="slope 1/3")
ax.set_title("periodic (\"unbounded\") beds")
bx.set_title("tubes")
for a in (ax, bx):
    a.set_xlabel("blow N")
    a.set_ylabel("advance $z_N - z_0$ [mm]")
    a.legend(fontsize=6)
fig.tight_layout()
fig.savefig(OUT / "series.png", dpi=110)
plt.close(fig)

# %% [markdown]
# ## Depth or blows? Without the Bayesian model
# Each blow's exact energy balance under the paper's drag with a friction
# `K rho g d^(3-alpha) z^alpha N^beta`, fitted over the periodic series. The paper's
# laws have alpha = 2 and beta = 0; `history="series"` replaces `N^beta` by a
# prefactor of each series' own (the lower AIC wins).

# %%
blows = resistance_scaling(dem)
per_series = resistance_scaling(dem, history="series")
print(f"beta = {blows.beta:.2f} ± {blows.beta_sd:.2f}, alpha = {blows.alpha:.1f} ± "
      f"{blows.alpha_sd:.1f} over {blows.n_blows} blows of {blows.n_series} series "
      f"(corr(ln z, ln N) = {blows.correlation:.2f})")
print(f"AIC: N^beta {blows.aic:.1f}, a prefactor per series {per_series.aic:.1f}")

# %% [markdown]
# ## The paper's law against a friction that hardens with the blows
# The same hierarchical fit twice, with the open beds' friction `K_z rho g d z^2`
# (the paper's) and `N^beta K_z rho g d z^2`; the tubes keep the Janssen-like law.
# The fast run takes three series and their first twelve blows.

# %%
if FAST:
    keep = ["dem_d16_dD40_h06", "dem_d16_h03", "dem_d16_h12"]
    three = Dataset(dem.experiments[dem.experiments["experiment_id"].isin(keep)]
                    .reset_index(drop=True),
                    dem.impacts[dem.impacts["experiment_id"].isin(keep)].reset_index(drop=True),
                    str(DEM))
    data, _ = truncate(three, 0.4)  # the first 12 of 30 blows
    options = dict(chains=2, warmup=60, draws=60, hierarchical=False, progress_bar=False)
else:
    data, options = dem, dict(progress_bar=True)
fits = {}
for law in ("lateral", "lateral+hardening"):
    idata, summary, diagnostics, problem = infer(data, InferenceSettings(law=law, **options))
    fits[law] = idata
    rows = [r for r in ("K_v", "K_z", "lambda/D", "beta", "increment_scatter")
            if r in summary.index]
    print(f"--- {law}\n{summary.loc[rows, ['mean', 'sd', 'hdi_3%', 'hdi_97%']]}")
    print(diagnostics.verdict())
    residuals = residual_summary(predictive_residuals(idata))
    print(residuals.to_string(float_format=lambda x: f"{x:.4g}"))
    posterior_predictive_plot(idata, OUT / f"posterior_predictive_{law.replace('+', '_')}.png")

# %% [markdown]
# PSIS-LOO on the same depths, per series and in all (a positive difference favours
# the hardening law; ArviZ's warning on a high Pareto k is silenced and the depths
# with k > 0.7, where the estimate is not to be trusted, are counted instead).
# `granular-hammer compare` does this with leave-future-out as well.

# %%
loo = {}
for law, idata in fits.items():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        per_series, result = pointwise_loo(idata)
    loo[law] = per_series
    print(f"{law:20s} elpd_loo {result.elpd_loo:9.1f} ± {result.se:.1f}, "
          f"{int(np.sum(np.asarray(result.pareto_k) > 0.7))} depths with Pareto k > 0.7")
difference = loo["lateral+hardening"] - loo["lateral"]
print(f"lateral+hardening - lateral: {difference.sum():+.1f} nats\n"
      + difference.to_string(float_format=lambda x: f"{x:+.1f}"))
