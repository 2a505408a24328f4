"""A cheaper end of the blow (issue 37.5): would a blow ended a fixed lag after its first
stop rest where the rest rule left it? Read from the tip depths each blow records after
its first stop (``depth_after_stop_m``, :mod:`granular_hammer.dem.blow`) in the folders
of a stiffness study (:mod:`granular_hammer.dem.convergence`).

Nothing here imports JAX or the DEM engine.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from granular_hammer.dem.convergence import read_folder, stiffness_settings
from granular_hammer.dem.measures import markdown_table

EARLY_STOP_TOLERANCE_M = 2e-5
"""A cheaper end of the blow must leave the rest depth unchanged within this (issue
37.5: 0.02 mm)."""


def early_stop_table(folders) -> pd.DataFrame:
    """Would a blow ended a fixed lag after its first stop rest where the rest rule left
    it? One row per folder and lag (``depth_after_stop_m``, :mod:`granular_hammer.dem.blow`):
    the blows recorded, the largest and the median |depth at the lag - rest depth|, how
    many of them within :data:`EARLY_STOP_TOLERANCE_M`, and the simulated time the lag
    would take (first stop + lag) against the rule's (medians)."""
    rows = []
    for f in folders:
        r = read_folder(f)
        state = r["state"]
        records = state.get("depth_after_stop_m") or []
        blows = [(i, rec) for i, rec in enumerate(records) if rec]
        for lag in (blows[0][1] if blows else {}):
            lag_s = float(lag.split()[0]) * 1e-3
            diffs = [abs(rec[lag] - state["depths_m"][i]) for i, rec in blows
                     if rec.get(lag) is not None]
            if not diffs:
                continue
            stops = [state["penetration_seconds"][i] for i, _ in blows]
            rows.append({
                "folder": r["folder"].name,
                **stiffness_settings(state),
                "lag_s": lag_s,
                "blows": len(diffs),
                "first_blow": blows[0][0] + 1,
                "max_error_m": float(np.max(diffs)),
                "median_error_m": float(np.median(diffs)),
                "within_tolerance": int(np.sum(np.asarray(diffs) <= EARLY_STOP_TOLERANCE_M)),
                "simulated_s_lag": float(np.median(stops)) + lag_s,
                "simulated_s_rule": float(np.median([state["blow_seconds"][i]
                                                     for i, _ in blows])),
            })
    return pd.DataFrame(rows)


def early_stop_markdown(table: pd.DataFrame) -> str:
    """:func:`early_stop_table` as markdown."""
    return markdown_table(
        ["folder", "lag after the first stop (ms)", "blows (from)", "max error (um)",
         "median error (um)", "within 20 um", "simulated ms: lag / rule"],
        ([f"`{r.folder}`", f"{1e3 * r.lag_s:g}", f"{r.blows} ({r.first_blow})",
          f"{1e6 * r.max_error_m:.1f}", f"{1e6 * r.median_error_m:.1f}",
          f"{r.within_tolerance} of {r.blows}",
          f"{1e3 * r.simulated_s_lag:.1f} / {1e3 * r.simulated_s_rule:.1f}"]
         for r in table.itertuples(index=False)))


__all__ = ["EARLY_STOP_TOLERANCE_M", "early_stop_markdown", "early_stop_table"]
