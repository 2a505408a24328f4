"""Figures of the analyses: the plan's predictive distribution, the design's expected
information over the candidates, the hold-out predictions against the data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from granular_hammer.analysis.plan import interval
from granular_hammer.units import to_mm
from granular_hammer.viz.plots import figure_grid, pyplot

HOLDOUT_TITLES = {"setup": "Each set-up predicted from a fit of the others",
                  "series": "Each series predicted from a fit of the others",
                  "diameter": "Each series predicted from a fit without its impactor diameter"}


def plan_plot(values: np.ndarray, path, xlabel: str, title: str) -> Path:
    """The predictive distribution of a plan's answer (blows or drop height), with its
    median and 94 % interval; draws beyond the search range are counted in the title."""
    plt = pyplot()
    finite = values[np.isfinite(values)]
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    if finite.size:
        discrete = np.allclose(finite, np.round(finite))
        bins = (np.arange(finite.min() - 0.5, finite.max() + 1.5) if discrete
                and finite.max() - finite.min() < 80 else 40)
        ax.hist(finite, bins=bins, color="C0", alpha=0.8, density=True)
        mid, lo, hi = interval(values)
        for x, style in ((lo, ":"), (mid, "-"), (hi, ":")):
            if np.isfinite(x):
                ax.axvline(x, color="k", ls=style, lw=1)
    beyond = 1.0 - finite.size / max(values.size, 1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("predictive density")
    ax.set_title(title + (f" ({100 * beyond:.0f}% of draws beyond range)" if beyond else ""),
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def design_plot(table: pd.DataFrame, path) -> Path:
    """Expected gain over drop height and impactor diameter (unbounded candidates)."""
    plt = pyplot()
    open_beds = table[~np.isfinite(table["container_diameter_m"])]
    fig, ax = plt.subplots(figsize=(5.4, 4.0))
    if len(open_beds):
        grid = open_beds.pivot_table(index="impactor_diameter_m", columns="drop_height_m",
                                     values="eig_nats", aggfunc="max")
        mesh = ax.pcolormesh(grid.columns * 100, grid.index * 1e3, grid.to_numpy(),
                             shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="expected information gain [nats]")
        ax.set_xscale("log")
        from matplotlib.ticker import NullFormatter, ScalarFormatter

        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        lo, hi = grid.columns.min() * 100, grid.columns.max() * 100
        ax.set_xticks([x for x in (1, 2, 5, 10, 20, 50, 100, 200) if lo <= x <= hi])
        best = open_beds.iloc[0]
        ax.plot(best["drop_height_m"] * 100, best["impactor_diameter_m"] * 1e3, "r*", ms=12)
    ax.set_xlabel("drop height h [cm]")
    ax.set_ylabel("impactor diameter d [mm]")
    ax.set_title("one more series, unbounded bed", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def holdout_plot(per_blow: pd.DataFrame, path, leave: str = "setup"):
    """Each held-out series: the measured depths, the predictive median and 94 % band."""
    ids = list(dict.fromkeys(per_blow["experiment_id"]))
    fig, axes = figure_grid(len(ids), width=max(3.2, 6.4 / len(ids)))  # room for the title
    for ax, exp_id in zip(axes, ids, strict=False):
        t = per_blow[per_blow["experiment_id"] == exp_id]
        ax.fill_between(t["impact"], to_mm(t["lo_m"]), to_mm(t["hi_m"]), color="C1", alpha=0.3,
                        lw=0, label="94% predicted (held out)")
        ax.plot(t["impact"], to_mm(t["median_m"]), color="C1", lw=1.2, label="median")
        ok = t["inside"].to_numpy()
        ax.plot(t["impact"][ok], to_mm(t["depth_m"][ok]), "k.", ms=3, label="data")
        ax.plot(t["impact"][~ok], to_mm(t["depth_m"][~ok]), ".", color="C3", ms=4,
                label="outside")
        ax.set_title(f"{exp_id}: {ok.mean():.0%} inside", fontsize=9)
        ax.set_xlabel("impact number N")
        ax.set_ylabel("depth $z_N$ [mm]")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(HOLDOUT_TITLES[leave], fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


__all__ = ["design_plot", "holdout_plot", "plan_plot"]
