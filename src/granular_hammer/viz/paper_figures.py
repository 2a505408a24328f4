"""The paper's figures, regenerated from any data set (matplotlib, lazily imported).

Every function takes a :class:`~granular_hammer.data.Dataset` (and, where needed,
the phenomenology table of :func:`granular_hammer.analysis.phenomenology.fit_dataset`),
writes one PNG and returns its path. Experiments are grouped by what varies
between them, so the figures work on any campaign, not only the shipped replica:
a figure whose comparison the data cannot make (one energy only, say) says so in
its panel instead of failing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from granular_hammer.analysis.phenomenology import ScalingPrefactors, master_curve
from granular_hammer.analysis.resistance import resistance_per_blow
from granular_hammer.data.schema import Dataset
from granular_hammer.paper import CONFINED_ABOVE, GRAVITY, RATIO
from granular_hammer.units import to_g, to_mm
from granular_hammer.viz.plots import pyplot


def _series(dataset: Dataset, exp_id: str):
    rows = dataset.impacts[dataset.impacts["experiment_id"] == exp_id]
    return rows["impact"].to_numpy(float), rows["depth_m"].to_numpy(float)


def _experiment(dataset: Dataset, exp_id: str) -> pd.Series:
    e = dataset.experiments
    return e[e["experiment_id"] == exp_id].iloc[0]


def _unbounded_ids(dataset: Dataset) -> list[str]:
    ratio = dataset.confinement()
    return [i for i, r in zip(dataset.experiment_ids, ratio, strict=True)
            if r < CONFINED_ABOVE]


def _save(fig, path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    pyplot().close(fig)
    return Path(path)


def _empty(ax, message: str):
    ax.text(0.5, 0.5, message, ha="center", va="center", transform=ax.transAxes, fontsize=9,
            wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])


def _energy(row) -> float:
    return float(row["hammer_mass_kg"] * GRAVITY * row["drop_height_m"])


def figure_single_series(dataset: Dataset, path, exp_id: str | None = None) -> Path:
    """Fig. 1b: z_N versus N for one series, log-log inset with the N^(1/3) line.

    Default series: the longest unbounded one.
    """
    plt = pyplot()
    ids = _unbounded_ids(dataset) or dataset.experiment_ids
    if exp_id is None:
        exp_id = max(ids, key=lambda i: len(_series(dataset, i)[0]))
    n, z = _series(dataset, exp_id)
    row = _experiment(dataset, exp_id)
    z0 = float(row["initial_depth_m"])
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    ax.plot(n, to_mm(z), "o", ms=3, color="C0", mfc="none")
    ax.set_xlabel("impact number $N$")
    ax.set_ylabel("depth $z_N$ [mm]")
    ax.set_title(f"{exp_id}: d = {to_mm(row['impactor_diameter_m']):.0f} mm, "
                 f"m0 = {to_g(row['impactor_mass_kg']):.0f} g, "
                 f"h = {100 * row['drop_height_m']:.1f} cm", fontsize=9)
    inset = ax.inset_axes([0.52, 0.12, 0.43, 0.43])
    rise = z - z0
    keep = rise > 0
    inset.loglog(n[keep], to_mm(rise[keep]), ".", ms=2, color="C0")
    tail = n >= max(n.max() / 4, 2)
    if np.any(tail & keep):
        scale = np.median(rise[tail & keep] / n[tail & keep] ** (1 / 3))
        inset.loglog(n, to_mm(scale * n ** (1 / 3)), "k--", lw=1, label="$N^{1/3}$")
        inset.legend(fontsize=7, loc="upper left")
    inset.set_xlabel("$N$", fontsize=7)
    inset.set_ylabel("$z_N - z_0$ [mm]", fontsize=7)
    inset.tick_params(labelsize=6)
    return _save(fig, path)


def figure_energy(dataset: Dataset, path) -> Path:
    """Fig. 2a: z_N versus cumulative energy N E m_i/m for experiments of different energy."""
    plt = pyplot()
    ids = _energy_group(dataset)
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    if len(ids) < 2:
        _empty(ax, "no two unbounded experiments differ only in impact energy")
        return _save(fig, path)
    for k, exp_id in enumerate(ids):
        row = _experiment(dataset, exp_id)
        n, z = _series(dataset, exp_id)
        m = row["impactor_mass_kg"] + row["hammer_mass_kg"]
        cumulative = n * _energy(row) * row["hammer_mass_kg"] / m
        ax.plot(cumulative, to_mm(z), "o", ms=2.5, mfc="none", color=f"C{k % 10}",
                label=f"E = {1e3 * _energy(row):.0f} mJ (h = {100 * row['drop_height_m']:.1f} cm, "
                      f"m_i = {to_g(row['hammer_mass_kg']):.0f} g)")
    ax.set_xlabel(r"cumulative energy $N\,\mathcal{E}\,m_i/m$ [J]")
    ax.set_ylabel("depth $z_N$ [mm]")
    ax.set_title("effect of the impact energy", fontsize=9)
    ax.legend(fontsize=6)
    return _save(fig, path)


def _energy_group(dataset: Dataset) -> list[str]:
    ids = _unbounded_ids(dataset)
    if not ids:
        return []
    e = dataset.experiments.set_index("experiment_id").loc[ids].reset_index()
    e["energy"] = e["hammer_mass_kg"] * GRAVITY * e["drop_height_m"]
    return _group(e, "energy", ["impactor_diameter_m", "impactor_mass_kg", "bulk_density_kg_m3"])


def _group(e: pd.DataFrame, varies: str, fixed: list[str]) -> list[str]:
    key = e[fixed].round(9).astype(str).agg("|".join, axis=1)
    best: list[str] = []
    best_count = 1
    for _, group in e.groupby(key):
        count = group[varies].round(9).nunique()
        if count > best_count:
            best_count = count
            best = list(group.sort_values(varies)["experiment_id"])
    return best


def _parameter_figure(dataset: Dataset, path, column: str, label, fmt, title: str) -> Path:
    plt = pyplot()
    ids = _unbounded_ids(dataset)
    e = dataset.experiments.set_index("experiment_id").loc[ids].reset_index() if ids else None
    fixed = [c for c in ("impactor_diameter_m", "bulk_density_kg_m3", "drop_height_m",
                         "hammer_mass_kg") if c != column]
    group = _group(e, column, fixed) if e is not None else []
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    if len(group) < 2:
        _empty(ax, f"no two unbounded experiments differ only in {label}")
        return _save(fig, path)
    for k, exp_id in enumerate(group):
        n, z = _series(dataset, exp_id)
        value = _experiment(dataset, exp_id)[column]
        ax.plot(n, to_mm(z), "o", ms=2.5, mfc="none", color=f"C{k % 10}",
                label=f"{label} = {fmt(value)}")
    ax.set_xlabel("impact number $N$")
    ax.set_ylabel("depth $z_N$ [mm]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, path)


def figure_diameter(dataset: Dataset, path) -> Path:
    """Fig. 2b: z_N versus N for impactors of different diameter, other settings equal."""
    return _parameter_figure(dataset, path, "impactor_diameter_m", "d",
                             lambda v: f"{to_mm(v):.0f} mm", "effect of the impactor diameter")


def figure_density(dataset: Dataset, path) -> Path:
    """Fig. 2c: z_N versus N in beds of different bulk density, other settings equal."""
    return _parameter_figure(dataset, path, "bulk_density_kg_m3", r"$\rho$",
                             lambda v: f"{v:.0f} kg/m³", "effect of the bed density")


def figure_master_curve(dataset: Dataset, table: pd.DataFrame, path) -> Path:
    """Fig. 3a: (z_N - z_0)/z_c versus N/N_c for the unbounded series, with the master curve."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    fits = table.set_index("experiment_id")
    ids = [i for i in _unbounded_ids(dataset) if np.isfinite(fits.loc[i, "z_c_m"])]
    for k, exp_id in enumerate(ids):
        n, z = _series(dataset, exp_id)
        z0 = float(_experiment(dataset, exp_id)["initial_depth_m"])
        ax.loglog(n / fits.loc[exp_id, "N_c"], (z - z0) / fits.loc[exp_id, "z_c_m"], ".",
                  ms=2, color=f"C{k % 10}")
    x = np.logspace(-2.5, 2.5, 200)
    ax.loglog(x, master_curve(x, 1.0, 1.0), "k-", lw=1.2, label="master curve")
    ax.set_xlabel("$N/N_c$")
    ax.set_ylabel("$(z_N - z_0)/z_c$")
    ax.set_title(f"collapse of {len(ids)} unbounded series", fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, path)


def _scaling_axes(ax, x, y, y_err, fit, xlabel, ylabel, name):
    ax.errorbar(x, y, yerr=y_err, fmt="o", ms=3, mfc="none", capsize=2, lw=0.8)
    grid = np.linspace(0, 1.1 * np.nanmax(x), 50)
    ax.plot(grid, fit.slope * grid, "k-", lw=1,
            label=f"{name} = {fit.slope:.3g} ± {fit.slope_sd:.2g}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7)


def figure_crossover_scaling(table: pd.DataFrame, fits: ScalingPrefactors, path,
                             threshold: float = CONFINED_ABOVE) -> Path:
    """Fig. 3b and 3c: z_c/d versus v_i/sqrt(g d), and N_c versus rho v_i d^(5/2)/(m sqrt g)."""
    plt = pyplot()
    t = table[table["d_over_D"] < threshold]
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.8))
    _scaling_axes(axes[0], t["froude"], t["z_c_m"] / t["impactor_diameter_m"],
                  t["z_c_m_sd"] / t["impactor_diameter_m"], fits.A,
                  r"$v_i/\sqrt{g d}$", "$z_c/d$", "A")
    _scaling_axes(axes[1], t["crossover_scale"], t["N_c"], t["N_c_sd"], fits.B,
                  r"$\rho v_i d^{5/2}/(m\sqrt{g})$", "$N_c$", "B")
    return _save(fig, path)


def figure_confinement(dataset: Dataset, table: pd.DataFrame, path) -> Path:
    """Fig. 4: z_N/z_c versus N/N_c by d/D with the unbounded and ln N limits; alpha inset."""
    plt = pyplot()
    fits = table.set_index("experiment_id")
    ratio = dict(zip(dataset.experiment_ids, dataset.confinement(), strict=True))
    ids = sorted((i for i in dataset.experiment_ids if ratio[i] > 0
                  and np.isfinite(fits.loc[i, "z_c_m"])), key=ratio.get)
    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    if not ids:
        _empty(ax, "no experiment in a container of finite diameter")
        return _save(fig, path)
    cmap = plt.get_cmap("viridis")
    top = max(ratio[i] for i in ids)
    for exp_id in ids:
        n, z = _series(dataset, exp_id)
        z0 = float(_experiment(dataset, exp_id)["initial_depth_m"])
        ax.semilogx(n / fits.loc[exp_id, "N_c"], (z - z0) / fits.loc[exp_id, "z_c_m"], ".",
                    ms=2.5, color=cmap(ratio[exp_id] / top * 0.9),
                    label=f"d/D = {ratio[exp_id]:.2f}")
    x = np.logspace(-1.5, 2.2, 200)
    ax.semilogx(x, master_curve(x, 1.0, 1.0), "k-", lw=1, label="unbounded")
    ax.semilogx(x, np.log1p(x), "k--", lw=1, label=r"$\ln(1 + N/N_c)$")
    ax.set_xlabel("$N/N_c$")
    ax.set_ylabel("$(z_N - z_0)/z_c$")
    ax.legend(fontsize=6, loc="lower right")
    inset = ax.inset_axes([0.1, 0.56, 0.33, 0.38])
    ds = [ratio[i] for i in dataset.experiment_ids if np.isfinite(fits.loc[i, "alpha"])]
    alphas = [fits.loc[i, "alpha"] for i in dataset.experiment_ids
              if np.isfinite(fits.loc[i, "alpha"])]
    errs = [fits.loc[i, "alpha_sd"] for i in dataset.experiment_ids
            if np.isfinite(fits.loc[i, "alpha"])]
    inset.axvspan(CONFINED_ABOVE, max(max(ds) * 1.1, 0.45), color="0.85")
    inset.errorbar(ds, alphas, yerr=errs, fmt="o", ms=2.5, capsize=1.5, lw=0.6)
    inset.axhline(1 / 3, color="k", lw=0.6, ls=":")
    inset.set_xlabel("d/D", fontsize=7)
    inset.set_ylabel(r"$\alpha$", fontsize=7)
    inset.tick_params(labelsize=6)
    return _save(fig, path)


RESISTANCE_FIGURE_SPANS = 10
"""Spans per series in :func:`figure_resistance` (finer than the report's table)."""


def figure_resistance(dataset: Dataset, path, spans: int = RESISTANCE_FIGURE_SPANS) -> Path:
    """Not in the paper: each series' effective friction prefactor ``K_z,eff`` (from
    the depths by energy balance, :func:`resistance_per_blow`, ``spans`` spans per
    series, fewer where a series has fewer depths) against depth, log-log. The
    paper's lateral law is a horizontal line (a constant K_z), its Janssen-like law
    rises as ``exp(z/lambda)/z^2``."""
    plt = pyplot()
    table = resistance_per_blow(dataset, windows=spans, short="fewer")
    fig, ax = plt.subplots(figsize=(7.6, 3.9))
    table = table[np.isfinite(table["K_z_eff"]) & (table["K_z_eff"] > 0)]
    if table.empty:
        _empty(ax, "no series with two or more measured depths that advanced")
        return _save(fig, path)
    ratio = dict(zip(dataset.experiment_ids, dataset.confinement(), strict=True))
    cmap = plt.get_cmap("viridis")
    top = max(max(ratio.values()), CONFINED_ABOVE)
    for exp_id, group in table.groupby("experiment_id", sort=False):
        ax.loglog(to_mm(group["depth_m"]), group["K_z_eff"], "o-", ms=2.5, lw=0.7,
                  color=cmap(ratio[exp_id] / top * 0.9),
                  label=f"{exp_id} (d/D {ratio[exp_id]:.2f})")
    ax.set_xlabel("depth (rms over the span) [mm]")
    ax.set_ylabel(r"$K_{z,\mathrm{eff}} = 3 \Delta N E / (\rho g d (z_b^3 - z_a^3))$")
    ax.set_title("resistance by energy balance (lateral law: flat)", fontsize=8)
    ax.legend(fontsize=5, loc="center left", bbox_to_anchor=(1.01, 0.5),
              ncol=2 if table["experiment_id"].nunique() > 12 else 1)
    return _save(fig, path)


def figure_ratio(posterior_ratio, scaling: ScalingPrefactors | None, path,
                 reference=RATIO) -> Path:
    """K_v/K_z: the ODE posterior against the paper's 0.4 ± 0.2 (and this scaling fit)."""
    plt = pyplot()
    ratio = np.asarray(posterior_ratio, float).ravel()
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    ax.hist(ratio, bins=50, density=True, color="C1", alpha=0.75,
            label=f"ODE posterior {ratio.mean():.3f} ± {ratio.std():.3f}")
    ref, err = reference
    ax.axvspan(ref - err, ref + err, color="0.8", alpha=0.6, label=f"paper {ref} ± {err}")
    ax.axvline(ref, color="0.4")
    if scaling is not None:
        ax.errorbar([scaling.ratio], [0.0], xerr=[[scaling.ratio_sd], [scaling.ratio_sd]],
                    fmt="s", color="C0", capsize=3, clip_on=False,
                    label=f"scaling fit $A^2/3$ = {scaling.ratio:.2f} ± {scaling.ratio_sd:.2f}")
    ax.set_xlabel("$K_v/K_z$")
    ax.set_ylabel("density")
    ax.legend(fontsize=7)
    return _save(fig, path)


__all__ = ["figure_confinement", "figure_crossover_scaling", "figure_density",
           "figure_diameter", "figure_energy", "figure_master_curve", "figure_ratio",
           "figure_single_series"]
