"""The DEM stiffness study's figure (issue 37.3): depth against blow for every folder,
and the depth gained over each ladder's common blows against its setting (Hooke
contacts by k_n, Hertz contacts by Young's modulus), from
:func:`~granular_hammer.dem.convergence.depth_table` and
:func:`~granular_hammer.dem.convergence.study_table` (written by
``scripts/dem_study.py`` as ``study.png``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from granular_hammer.dem.convergence import LADDERS
from granular_hammer.viz.plots import fixed_margins, pyplot

LABELS = {"hooke": "Hooke", "hertz": "Hertz (pair granular)",
          "hertz_viscoelastic": "viscoelastic Hertz"}


def study_figure(depths: pd.DataFrame, table: pd.DataFrame, ladders: dict, path) -> Path:
    """Left: the tip's depth after each blow, one line per folder of ``depths`` (Hooke
    folders coloured by stiffness, Hertz folders dashed, coloured by modulus). Right,
    one panel per ladder of ``ladders`` (contact law -> :func:`~granular_hammer.dem.
    convergence.verdict`) of two settings or more: the gain over that ladder's common
    blows against its setting, the rule's 5 % band around the stiffest. ``table`` gives
    each folder's contact law."""
    plt = pyplot()
    laws = table.set_index("folder")["contact_law"].to_dict()
    ladders = {law: result for law, result in ladders.items()
               if len(result.get("stiffnesses", ())) >= 2}  # a ladder of one is no ladder
    widths = [1.7] + [1] * len(ladders)
    fig, axes = plt.subplots(1, len(widths), figsize=(6.2 + 3.6 * len(ladders), 4.2),
                             squeeze=False, gridspec_kw={"width_ratios": widths})
    ax = axes[0, 0]
    for law, cmap, style in (("hooke", plt.get_cmap("viridis"), "-"),
                             ("hertz", plt.get_cmap("autumn"), "--"),
                             ("hertz_viscoelastic", plt.get_cmap("autumn"), "--")):
        column = LADDERS[law].column
        settings = table.loc[table["contact_law"] == law].set_index("folder")[column]
        if settings.empty:
            continue
        logs = np.log(settings.to_numpy(float))
        span = max(float(np.ptp(logs)), 1e-12)
        for folder, value in settings.items():
            if folder not in depths or laws.get(folder) != law:
                continue
            series = depths[folder].dropna()
            shade = (math.log(value) - logs.min()) / span if len(logs) > 1 else 0.6
            ax.plot(series.index, 1e3 * series.to_numpy(), style, marker=".", ms=3,
                    lw=1.0 if law == "hooke" else 1.8,
                    color=cmap(0.15 + 0.7 * shade), label=f"{folder} ({_setting(law, value)})")
    ax.set_xlabel("blow N")
    ax.set_ylabel("tip depth $z_N$ [mm]")
    ax.set_title("depth after each blow")
    ax.legend(fontsize=6, loc="lower right")
    for ax, (law, result) in zip(axes[0, 1:], ladders.items(), strict=True):
        ladder = LADDERS[law]
        x = ladder.scale * np.asarray(result["stiffnesses"], float)
        gains = 1e3 * np.asarray(result["gains_m"], float)
        ax.plot(x, gains, "o-", color="C0" if law == "hooke" else "C3")
        if len(gains) >= 2:
            ax.axhspan(gains[-1] * (1 - result["tolerance"]), gains[-1] * (1 + result["tolerance"]),
                       color="0.85", label=f"stiffest +- {100 * result['tolerance']:g} %")
            ax.legend(fontsize=7, loc="lower right")
        ax.set_xscale("log")
        if 0 < np.ptp(np.log10(x)) < 2:  # too few decades for the log axis's own labels
            ax.set_xticks(x, [f"{v:g}" for v in x])
            ax.minorticks_off()
        ax.set_xlabel(f"{'$k_n$' if law == 'hooke' else '$E$'} [{ladder.unit}]")
        ax.set_ylabel(f"gain over blows 1-{result['common_blows']} [mm]")
        ax.set_title(LABELS.get(law, law), fontsize=10)
    fig.suptitle("DEM stiffness study (virtual experiments): the 40 mm tube, d/D = 0.40",
                 fontsize=10)
    fixed_margins(fig, top=0.55, wspace=0.4)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _setting(law: str, value: float) -> str:
    ladder = LADDERS[law]
    return f"{value:.0f} N/m" if ladder.unit == "N/m" else f"{ladder.scale * value:g} {ladder.unit}"


__all__ = ["LABELS", "study_figure"]
