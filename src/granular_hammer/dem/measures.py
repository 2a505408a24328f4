"""What a DEM blow measured, and whether it was plastic: rebound against set.

A blow's *set* is what it adds to the rest depth, ``z_N - z_(N-1)``; its *rebound*
is how far the tip came back up from the deepest point it reached during the blow
(``deepest_m`` in a series' state) to where it finally rests (``depths_m``). Where
the rebound is large against the set, most of the blow's energy was stored and
given back (or dissipated) elastically, not spent on moving grains out of the way:
the energy balance ``E = F Delta z`` that reads a resistance off the sets is then
wrong, and the rest depth depends on how the bounce is brought to rest (the
protocol's damping). :func:`blow_table` and :func:`rebound_summary` compute both from
a campaign's own records (``provenance.json`` beside the data set, or the states),
so that nothing quoted about it is copied by hand.

Where a blow also recorded the force of the grains on the impactor
(:mod:`granular_hammer.dem.blow`), the table carries it: peak force, the force at the
deepest point, the impulse and the work of the loading phase, the work given back
on unloading, and the free surface near the impactor after the blow (heave).

Nothing here imports JAX or the DEM engine.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

LATE_FRACTION = 1.0 / 3.0
"""The late blows of a series: its last third (blows ``N - N // 3 + 1`` to ``N``)."""
ELASTIC_ABOVE = 1.0
"""A series whose late blows have a median rebound/set above this is elastic-dominated."""
RESOLUTION_M = 1e-6
"""[m]: a set, rebound or rise smaller than this is no motion (the rest rule's own
span, :data:`granular_hammer.dem.blow.STILL_DISPLACEMENT`: the rest depth is not known
closer). A blow that set less than this has no ratio to its set: infinite where it
bounced or rose by more, NaN (no reading) where it moved by nothing measurable, so that
a blow that did nothing is counted neither elastic nor plastic."""

FORCE_FIELDS = ("peak_force_n", "force_at_deepest_n", "impulse_loading_n_s", "work_loading_j",
                "work_returned_j", "surface_near_m", "surface_far_m")
"""Per-blow records of the force measurement, where the campaign's blows have them."""


def blow_table(states: dict[str, dict], depths: dict[str, np.ndarray] | None = None
               ) -> pd.DataFrame:
    """One row per blow of every series: rest depth, set, deepest point, rebound,
    rebound/set, penetration time, the rise after the first stop (where recorded:
    :func:`_rise_after_stop`) and, where recorded, the force measurement.

    ``states`` maps a series id to its state (``state/<id>/state.json``) or to its
    entry in ``provenance.json`` (which leaves out ``depths_m``; give the depths
    then as ``depths``, e.g. from ``impacts.csv``). Depths in metres below the free
    surface before the impactor went in; the set of blow 1 is taken from the
    starting depth ``surface_m - tip0_z_m``."""
    rows = []
    for series, state in states.items():
        z = np.asarray(state["depths_m"] if depths is None or series not in depths
                       else depths[series], float)
        deepest = np.asarray(state.get("deepest_m", []), float)
        n = min(len(z), len(deepest)) if len(deepest) else len(z)
        if n == 0:
            continue
        z0 = float(state["surface_m"]) - float(state["tip0_z_m"])
        previous = np.r_[z0, z[: n - 1]]
        penetration = state.get("penetration_seconds", [])
        for k in range(n):
            row = {"experiment_id": series, "blow": k + 1, "depth_m": z[k],
                   "set_m": z[k] - previous[k],
                   "deepest_m": deepest[k] if len(deepest) else math.nan,
                   "penetration_s": penetration[k] if k < len(penetration) else math.nan}
            row["rebound_m"] = row["deepest_m"] - z[k]
            row["rise_after_stop_m"] = _rise_after_stop(state, k, z[k])
            row["rebound_over_set"] = _over_set(row["rebound_m"], row["set_m"])
            row["motion_over_set"] = _motion_over_set(row)
            for name in FORCE_FIELDS:
                values = state.get(name, [])
                row[name] = values[k] if k < len(values) and values[k] is not None else math.nan
            if math.isfinite(row["surface_near_m"]):
                row["heave_m"] = row["surface_near_m"] - float(state["surface_m"])
            else:
                row["heave_m"] = math.nan
            rows.append(row)
    return pd.DataFrame(rows)


def _rise_after_stop(state: dict, k: int, rest: float) -> float:
    """How far above its rest depth the tip was after blow ``k``'s first stop: from the
    least depth after the stop (``shallowest_after_stop_m``) where the blow recorded
    it, else the most over the lags that ``depth_after_stop_m`` recorded (a lower
    bound), else NaN. The motion after the first stop that ``rebound_m`` cannot see
    where the tip came back down to rest at its deepest point (it rose off the bed and
    fell back, or sank on after stopping)."""
    shallowest = state.get("shallowest_after_stop_m") or []
    if k < len(shallowest) and shallowest[k] is not None:
        return float(rest - shallowest[k])
    records = state.get("depth_after_stop_m") or []
    record = records[k] if k < len(records) else None
    depths = [v for v in (record or {}).values() if v is not None]
    return float(rest - min(depths)) if depths else math.nan


def _over_set(moved: float, set_m: float) -> float:
    """``moved / set_m``, where the set is at least :data:`RESOLUTION_M`; else inf where
    the blow moved by more than that, NaN where by nothing measurable either."""
    if set_m >= RESOLUTION_M:
        return moved / set_m
    return math.inf if moved >= RESOLUTION_M else math.nan


def _motion_over_set(row: dict) -> float:
    """The larger of a blow's rebound and its rise after the first stop, over its set
    (:func:`_over_set`; NaN where either is unknown): at most 1 for a blow whose tip
    moved by at most its set once it had first stopped."""
    moved = (row["rebound_m"], row["rise_after_stop_m"])
    if not all(math.isfinite(m) for m in moved):
        return math.nan
    return _over_set(max(moved), row["set_m"])


def late_blows(table: pd.DataFrame, fraction: float = LATE_FRACTION) -> pd.DataFrame:
    """The rows of each series' last ``fraction`` of blows (at least one)."""
    keep = []
    for _, group in table.groupby("experiment_id", sort=False):
        n = len(group)
        keep.append(group.iloc[n - max(1, int(n * fraction)):])
    return pd.concat(keep) if keep else table.iloc[:0]


def rebound_summary(table: pd.DataFrame, fraction: float = LATE_FRACTION) -> pd.DataFrame:
    """Per series, over its late blows (:func:`late_blows`): how many, the median
    set and rebound [m], the median rebound/set, the share of blows whose rebound
    exceeds the set, the median penetration time, the median rise after the first stop
    and the median of the larger of rebound and rise over the set (``motion_over_set``
    of :func:`blow_table`, where every late blow recorded its rise, else NaN), and
    whether the series is
    elastic-dominated: that median above :data:`ELASTIC_ABOVE` where it is known, else
    the median rebound/set (a tip that rose off the bed and came back down to rest at
    its deepest point has no rebound, but its blow was not plastic). Rows in the order
    of the series ids."""
    rows = []
    for series, group in late_blows(table, fraction).groupby("experiment_id", sort=False):
        ratio = group["rebound_over_set"].to_numpy(float)
        rise = group["rise_after_stop_m"].to_numpy(float)
        motion = group["motion_over_set"].to_numpy(float)
        # NaN motion: not recorded (then no median), or a blow that moved by nothing
        # (set, rebound and rise all below RESOLUTION_M: left out of the medians)
        recorded = np.isfinite(group["rise_after_stop_m"].to_numpy(float))
        motion_ratio = median_known(motion) if recorded.all() else math.nan
        judged = motion_ratio if not math.isnan(motion_ratio) else median_known(ratio)
        rows.append({"experiment_id": series, "blows": f"{int(group['blow'].min())}-"
                                                       f"{int(group['blow'].max())}",
                     "median_set_m": float(np.median(group["set_m"])),
                     "median_rebound_m": float(np.median(group["rebound_m"])),
                     "median_rebound_over_set": median_known(ratio),
                     "share_rebound_above_set": float(np.mean(ratio > 1.0)),
                     "median_penetration_s": float(np.nanmedian(group["penetration_s"]))
                     if np.isfinite(group["penetration_s"]).any() else math.nan,
                     "median_rise_after_stop_m": float(np.nanmedian(rise))
                     if np.isfinite(rise).any() else math.nan,
                     "median_motion_over_set": motion_ratio,
                     "elastic_dominated": bool(judged > ELASTIC_ABOVE)})
    frame = pd.DataFrame(rows)
    return frame.sort_values("experiment_id", ignore_index=True) if rows else frame


def median_known(values: np.ndarray) -> float:
    """The median of the values that are not NaN (inf counts), NaN where none is."""
    kept = values[~np.isnan(values)]
    return float(np.median(kept)) if kept.size else math.nan


def markdown_table(header: list[str], rows) -> str:
    """A markdown table: the ``header``'s cells, then each row's (strings)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def rebound_markdown(summary: pd.DataFrame) -> str:
    """:func:`rebound_summary` as the markdown table the README and the report show."""
    return markdown_table(
        ["series", "late blows", "median set (mm)", "median rebound (mm)", "median rebound/set",
         "blows with rebound > set", "penetration (ms)"],
        ([f"`{row.experiment_id}`", f"{row.blows}", f"{1e3 * row.median_set_m:.3f}",
          f"{1e3 * row.median_rebound_m:.2f}", f"{row.median_rebound_over_set:.1f}",
          f"{100 * row.share_rebound_above_set:.0f} %", f"{1e3 * row.median_penetration_s:.1f}"]
         for row in summary.itertuples(index=False)))


def read_states(folder) -> dict[str, dict]:
    """The series states of a campaign folder (``state/<series>/state.json``), or,
    where there are none, the series of its ``provenance.json`` with the depths
    from its ``impacts.csv``."""
    folder = Path(folder)
    found = {p.parent.name: json.loads(p.read_text())
             for p in sorted((folder / "state").glob("*/state.json"))}
    if found:
        return found
    provenance = json.loads((folder / "provenance.json").read_text())
    impacts = pd.read_csv(folder / "impacts.csv")
    series = {}
    for name, entry in provenance.get("series", {}).items():
        rows = impacts[impacts["experiment_id"] == name].sort_values("impact")
        series[name] = {**entry, "depths_m": rows["depth_m"].to_list()}
    return series


def folder_summary(folder, fraction: float = LATE_FRACTION) -> pd.DataFrame:
    """:func:`rebound_summary` of a campaign folder (:func:`read_states`)."""
    return rebound_summary(blow_table(read_states(folder)), fraction)


__all__ = ["ELASTIC_ABOVE", "FORCE_FIELDS", "LATE_FRACTION", "RESOLUTION_M", "blow_table",
           "folder_summary", "late_blows", "markdown_table", "median_known", "read_states",
           "rebound_markdown", "rebound_summary"]
