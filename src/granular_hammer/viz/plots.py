"""Figures (matplotlib, imported lazily; the Agg backend is used when no display)."""

from __future__ import annotations

import math
from pathlib import Path

from granular_hammer.inference import sites
from granular_hammer.paper import RATIO
from granular_hammer.units import to_mm


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no screen needed) unless one is set."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def fixed_margins(fig, left: float = 0.75, right: float = 0.2, bottom: float = 0.55,
                  top: float = 0.6, wspace: float = 0.35, hspace: float = 0.45) -> None:
    """Margins in inches, the same whatever the figure's size: no layout pass
    (``tight_layout`` measured every tick label of a 12-panel figure, 1 s of the 3.6 s
    the posterior-predictive figure took)."""
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height,
                        top=1 - top / height, wspace=wspace, hspace=hspace)


def figure_grid(n: int, width: float = 3.2, height: float = 2.6):
    """A figure with ``n`` panels, at most four a row: ``(figure, axes.flat)``."""
    plt = pyplot()
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes.flat


def posterior_predictive_plot(idata, path, hdi=None):
    """Per experiment, two panels: z_N versus N (data, posterior-predictive median and
    94% band) and, below it at a scale where a misfit shows, the residual: data minus
    the predictive median, with the 94% predictive band of the residual."""
    from granular_hammer.inference.posterior import PREDICTIVE_BAND, predictive_residuals

    plt = pyplot()
    table = predictive_residuals(idata, PREDICTIVE_BAND if hdi is None else hdi)
    obs, experiment = table["depth_m"].to_numpy(), table["experiment_id"].to_numpy()
    impact = table["impact"].to_numpy()
    ids = list(dict.fromkeys(experiment))
    cols = min(len(ids), 4)
    rows = math.ceil(len(ids) / cols)
    fig = plt.figure(figsize=(3.3 * cols, 3.6 * rows))
    outer = fig.add_gridspec(rows, cols)
    first = None
    for k, exp_id in enumerate(ids):
        inner = outer[k // cols, k % cols].subgridspec(2, 1, height_ratios=(2, 1), hspace=0.05)
        ax = fig.add_subplot(inner[0])
        res_ax = fig.add_subplot(inner[1], sharex=ax)
        sel = experiment == exp_id
        n = impact[sel]
        lo, mid, hi = (table[c].to_numpy()[sel] for c in ("lo_m", "median_m", "hi_m"))
        ax.fill_between(n, to_mm(lo), to_mm(hi), color="C0", alpha=0.3, lw=0,
                        label="94% predictive")
        ax.plot(n, to_mm(mid), color="C0", lw=1.2, label="posterior median")
        ax.plot(n, to_mm(obs[sel]), "k.", ms=2.5, label="data")
        ax.set_title(exp_id, fontsize=9)
        ax.tick_params(labelbottom=False)
        if k % cols == 0:
            ax.set_ylabel("depth $z_N$ [mm]")
            res_ax.set_ylabel("data - median [mm]", fontsize=8)
        res_ax.fill_between(n, to_mm(lo - mid), to_mm(hi - mid), color="C0", alpha=0.3, lw=0)
        res_ax.axhline(0.0, color="C0", lw=0.8)
        outside = ~table["inside"].to_numpy()[sel]
        res_ax.plot(n[~outside], to_mm(obs[sel] - mid)[~outside], "k.", ms=2.5)
        res_ax.plot(n[outside], to_mm(obs[sel] - mid)[outside], ".", color="C3", ms=3.5,
                    label="outside the 94% band")
        res_ax.set_xlabel("impact number N")
        res_ax.tick_params(labelsize=7)
        res_ax.text(0.02, 0.04, f"{outside.mean():.0%} outside", transform=res_ax.transAxes,
                    fontsize=7, color="C3" if outside.mean() > 0.15 else "0.3")
        first = first or ax
    first.legend(fontsize=7, loc="lower right")
    fig.suptitle("Posterior predictive check: depth after each blow, and residuals")
    fixed_margins(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def pair_plot(idata, path, reference=RATIO):
    """Joint posterior of K_v and K_z, and the marginal of K_v/K_z against the paper."""
    plt = pyplot()
    kv = idata.posterior[sites.K_V].values.ravel()
    kz = idata.posterior[sites.K_Z].values.ravel()
    ratio = idata.posterior[sites.RATIO].values.ravel()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    axes[0].plot(kz, kv, ".", ms=1.5, alpha=0.4)
    axes[0].set_xlabel("$K_z$")
    axes[0].set_ylabel("$K_v$")
    axes[0].set_title("joint posterior")
    axes[1].hist(kv, bins=40, color="C0", alpha=0.8)
    axes[1].set_xlabel("$K_v$")
    axes[1].set_title(f"$K_v$ = {kv.mean():.2f} ± {kv.std():.2f}")
    axes[2].hist(ratio, bins=40, color="C1", alpha=0.8, density=True, label="posterior")
    ref, err = reference
    axes[2].axvspan(ref - err, ref + err, color="0.8", alpha=0.6, label="paper 0.4 ± 0.2")
    axes[2].axvline(ref, color="0.4")
    axes[2].set_xlabel("$K_v/K_z$")
    axes[2].set_title(f"$K_v/K_z$ = {ratio.mean():.3f} ± {ratio.std():.3f}")
    axes[2].legend(fontsize=7)
    fixed_margins(fig, top=0.35)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


__all__ = ["figure_grid", "fixed_margins", "pair_plot", "posterior_predictive_plot", "pyplot"]
