"""Is a DEM set-up converged in its contact stiffness? (issue 37.3)

A study is one set-up (bed preparation, impactor, drop) run at several contact
stiffnesses, each a campaign folder of one series. Per folder :func:`study_table`
reports what a reviewer asks of each stiffness:

- the depth against blow (``depths_m``, and ``gain_m``: the depth gained over the
  blows that every folder of the study has run, the *common* blows);
- the late-blow median rebound/set (:mod:`granular_hammer.dem.measures`), the late
  blows being the last third of the common blows, so that every folder is read over
  the same blows; and the same median over the folder's own last third
  (``own_median_rebound_over_set``, blows ``own_late_blows``), which for a folder run
  past the common blows says how its own late blows end (at glass's modulus the tube's
  blows 15-20 hardly bounced and its blows 21-30 did, at refusal);
- the resistance, read per late blow by the one reading that blow allows, normalised
  as the paper's friction ``K_z = F / (rho g d z^2)`` (``rho`` the bed's bulk density,
  ``d`` the impactor's diameter), and the late-blow median of each with its count:

  - *force* where the blow bounced (rebound above its set, :data:`ELASTIC_ABOVE`): at
    the deepest point the impactor turns round, still, so the inertial drag
    ``K_v rho d^2 v^2`` vanishes and ``F`` is the grains' force there
    (``force_at_deepest_n``), ``z`` the deepest tip depth;
  - *energy* where the tip moved by at most the set after its first stop (neither its
    rebound nor its rise after the first stop, ``rise_after_stop_m``, above the set;
    a blow run before the rise was recorded cannot show that, and is not read so):
    the deepest point is then where the impactor came to rest, with only its weight
    left on the grains, so the force there says nothing of the resistance; but the
    energy balance holds, all of the impactor's loss ``E = m v_i^2 / 2 + m g dz``
    spent along the set against the grains: ``K_z = 3 E / (rho g d (z_N^3 -
    z_(N-1)^3))`` (an upper bound where the drag and the bed's collisions take a
    share, :func:`granular_hammer.analysis.resistance_per_blow`);
  - *neither* where the tip rested at its deepest point but had been above it after
    its first stop by more than the set (it rose off the bed and fell back, or sank
    on after stopping): the force at rest is the weight and the energy was not all
    spent along one plastic advance; no reading (counted in ``unread_blows``);
- the energy check of the force trace, the rest rule's check (``rest_shift_m``), and
  the cost: wall-clock and simulated seconds per blow.

:func:`verdict` then applies the issue's rule: converged when the gains of the two
stiffest folders differ by at most :data:`TOLERANCE` of their mean; and, since the
rest depth of this engine is chaotic (a 1e-12 m displacement of every grain moves the
next rest depths by ~0.1 mm, ``tests/test_dem.py``), it sets that difference against
the spread of a *control*: a folder at the same stiffness as another, differing only
by the settling again that every stiffer bed got. Where the stiffest pair has not
converged, the gain is extrapolated to the rigid limit as ``g(k) = g_inf + a k^-1/2``
(least squares over all stiffnesses), its uncertainty the fit's standard error with
the control's spread added. A ladder is one contact law's (:data:`LADDERS`): Hooke
folders by their stiffness, Hertz folders by their Young's modulus, extrapolated in
``E^-2/5`` (a blow's elastic overlap at one contact scales as ``k^-1/2`` under Hooke,
as ``E^-2/5`` under Hertz).

Nothing here imports JAX or the DEM engine.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from granular_hammer.dem.measures import (
    ELASTIC_ABOVE,
    blow_table,
    late_blows,
    median_known,
    read_states,
    rebound_summary,
)
from granular_hammer.dem.spec import HERTZ_LAWS

TOLERANCE = 0.05
"""Converged: the two stiffest folders' gains over the common blows differ by at most
this fraction of their mean."""
SLOPE_SPREAD = 2.0
"""The extrapolation in k^-1/2 is trusted only where the slopes between neighbouring
stiffnesses (in k^-1/2) have one sign and differ by at most this factor: a gain that
still bends in k^-1/2 is not in its asymptotic regime."""
GRAVITY = 9.81


class Ladder(NamedTuple):
    """How one contact law's folders are ordered and extrapolated (:func:`verdict`)."""

    column: str  # the study table's setting
    exponent: float  # the rigid limit is read in setting^-exponent
    unit: str  # as the page writes the setting
    scale: float  # SI -> unit
    symbol: str


LADDERS = {"hooke": Ladder("normal_stiffness_n_m", 0.5, "N/m", 1.0, "k"),
           **{law: Ladder("young_modulus_pa", 0.4, "GPa", 1e-9, "E") for law in HERTZ_LAWS}}
"""The ladder of each contact law: Hooke by k_n (extrapolated in k^-1/2), Hertz by the
modulus (in E^-2/5)."""


def _one_series(folder: Path) -> tuple[str, dict]:
    states = read_states(folder)
    if len(states) != 1:
        raise ValueError(f"{folder}: a stiffness study's folder holds one series, found "
                         f"{sorted(states)}")
    return next(iter(states.items()))


def read_folder(folder) -> dict:
    """One folder of a study: its series' state (with the settings it ran under) and
    its row of ``experiments.csv``."""
    folder = Path(folder)
    series, state = _one_series(folder)
    experiments = pd.read_csv(folder / "experiments.csv").set_index("experiment_id")
    return {"folder": folder, "series": series, "state": state,
            "experiment": experiments.loc[series]}


def common_blows(folders) -> int:
    """The number of blows every folder has run."""
    return min(len(read_folder(f)["state"]["depths_m"]) for f in folders)


def study_table(folders, blows: int | None = None) -> pd.DataFrame:
    """One row per folder (see the module docstring); ``blows`` sets the common blows
    over which the gains are compared (default: all that every folder has)."""
    read = [read_folder(f) for f in folders]
    if not read:
        return pd.DataFrame()
    n = blows if blows is not None else min(len(r["state"]["depths_m"]) for r in read)
    rows = []
    for r in read:
        state, row = r["state"], r["experiment"]
        table = blow_table({r["series"]: state})
        late = late_blows(table[table["blow"] <= n])  # the same blows in every folder
        own = rebound_summary(table).iloc[0]  # its own last third, past the common blows
        z0 = float(state["surface_m"]) - float(state["tip0_z_m"])
        depths = np.asarray(state["depths_m"], float)
        k_z_force, k_z_energy = late_resistance(late, row, float(state["impact_velocity_m_s"]))
        shifts = [abs(s) for s in state.get("rest_shift_m", []) if s is not None]
        rows.append({
            "folder": r["folder"].name,
            "contact_law": contact_law(state),
            **stiffness_settings(state),
            "relaxation_time_s": float(state["settings"]["relaxation_time_s"]),
            "resettled": "resettled_from" in state.get("bed_info", {}),
            "blows": len(depths),
            "common_blows": n,
            "gain_m": float(depths[n - 1] - z0) if len(depths) >= n else math.nan,
            "late_blows": f"{int(late['blow'].min())}-{int(late['blow'].max())}",
            "median_set_m": float(np.median(late["set_m"])),
            "median_rebound_m": float(np.median(late["rebound_m"])),
            "median_rebound_over_set": median_known(late["rebound_over_set"].to_numpy(float)),
            "own_late_blows": own["blows"],
            "own_median_rebound_over_set": own["median_rebound_over_set"],
            "median_k_z_force": _median(k_z_force),
            "force_blows": int(np.isfinite(k_z_force).sum()),
            "median_k_z_energy": _median(k_z_energy),
            "energy_blows": int(np.isfinite(k_z_energy).sum()),
            "unread_blows": int(np.sum(~np.isfinite(k_z_force) & ~np.isfinite(k_z_energy))),
            "median_rise_after_stop_m": _median(late["rise_after_stop_m"].to_numpy(float)),
            "energy_check_min": float(np.nanmin(state["energy_check"]))
            if state.get("energy_check") else math.nan,
            "max_rest_shift_m": max(shifts) if shifts else math.nan,
            "wall_s_per_blow": float(np.median(state["wall_clock_s"])),
            "simulated_s_per_blow": float(np.median(state["blow_seconds"])),
        })
    return pd.DataFrame(rows).sort_values(["normal_stiffness_n_m", "resettled"],
                                          ignore_index=True)


def contact_law(state: dict) -> str:
    """The contact law a series ran under (``hooke`` for states from before the choice)."""
    return str(state["settings"]["material"].get("contact_law", "hooke"))


def stiffness_settings(state: dict) -> dict:
    """``normal_stiffness_n_m`` of a Hooke series, ``young_modulus_pa`` of a Hertz one
    (whose stiffness grows with the overlap, set by the modulus); NaN the other."""
    material = state["settings"]["material"]
    hertz = contact_law(state) in HERTZ_LAWS
    return {"normal_stiffness_n_m": math.nan if hertz else float(material["normal_stiffness_n_m"]),
            "young_modulus_pa": float(material["young_modulus_pa"]) if hertz else math.nan}


def late_resistance(late: pd.DataFrame, experiment: pd.Series,
                    impact_velocity: float) -> tuple[np.ndarray, np.ndarray]:
    """K_z per late blow (rows of :func:`~granular_hammer.dem.measures.blow_table`) read
    from the force at the deepest point where the blow bounced, and from the energy
    balance where the tip moved by at most the set after its first stop (see the
    module's docstring); NaN where that reading does not apply (both NaN: no reading).
    ``experiment``: the series' row of ``experiments.csv``; ``impact_velocity``: the
    velocity each blow gave impactor and hammer (the state's ``impact_velocity_m_s``)."""
    scale = (experiment["bulk_density_kg_m3"] * GRAVITY * experiment["impactor_diameter_m"])
    set_m = late["set_m"].to_numpy(float)
    depth = late["depth_m"].to_numpy(float)
    deepest = late["deepest_m"].to_numpy(float)
    bounced = late["rebound_over_set"].to_numpy(float) > ELASTIC_ABOVE
    force = late["force_at_deepest_n"].to_numpy(float)
    k_z_force = np.where(bounced, force / (scale * deepest**2), math.nan)
    mass = experiment["impactor_mass_kg"] + experiment["hammer_mass_kg"]
    energy = 0.5 * mass * impact_velocity**2 + mass * GRAVITY * set_m
    # NaN (not plastic) for a blow run before the rise was recorded: it cannot show it
    # moved less than its set
    plastic = late["motion_over_set"].to_numpy(float) <= ELASTIC_ABOVE
    with np.errstate(divide="ignore", invalid="ignore"):
        k_z_energy = 3 * energy / (scale * (depth**3 - (depth - set_m) ** 3))
    return k_z_force, np.where(plastic, k_z_energy, math.nan)


def _median(values: np.ndarray) -> float:
    return float(np.nanmedian(values)) if np.isfinite(values).any() else math.nan


def depth_table(folders) -> pd.DataFrame:
    """Depth [m] against blow, one column per folder (for the figure and the README)."""
    columns = {}
    for f in folders:
        r = read_folder(f)
        columns[r["folder"].name] = pd.Series(r["state"]["depths_m"],
                                              index=range(1, len(r["state"]["depths_m"]) + 1))
    return pd.DataFrame(columns).rename_axis("blow")


def verdict(table: pd.DataFrame, control: tuple[str, str] | None = None,
            law: str = "hooke") -> dict:
    """The issue's rule on a :func:`study_table`, over the ladder of the contact
    ``law`` (:data:`LADDERS`; the other laws' folders are left out): the relative
    difference of the gains at the two largest settings (``stiffest_pair_difference``)
    against :data:`TOLERANCE`; the ``control`` pair of folder names (same stiffness)
    gives the spread that chaos and settling again alone produce; and the
    extrapolation of the gain to the rigid limit in setting^-exponent (``gain_rigid_m``
    and its ``gain_rigid_sd_m``) where there are three or more settings. A folder short
    of the common blows (``blows`` asked beyond what it has run) is left out of all of
    it and named in ``short_of_common_blows``, rather than turning every figure into
    NaN. ``stiffnesses`` and ``stiffest_pair`` are in the ladder's SI setting (N/m, Pa)."""
    ladder = LADDERS[law]
    main = table[~table["folder"].isin(control[1:] if control else ())]
    if "contact_law" in main:
        main = main[main["contact_law"] == law]
    short = main[~np.isfinite(main["gain_m"])]  # not yet at the common blows: left out
    main = main[np.isfinite(main["gain_m"])]
    by_k = main.groupby(ladder.column)["gain_m"].mean().sort_index()
    out = {"law": law, "setting": ladder.column, "tolerance": TOLERANCE,
           "stiffnesses": [float(k) for k in by_k.index],
           "gains_m": [float(g) for g in by_k.to_numpy()],
           "common_blows": int(table["common_blows"].iloc[0]),
           "short_of_common_blows": [f"{r.folder} ({r.blows} blows)"
                                     for r in short.itertuples(index=False)]}
    spread = 0.0
    if control is not None:
        gains = table.set_index("folder").loc[list(control), "gain_m"].to_numpy(float)
        spread = float(abs(gains[0] - gains[1]))
        out["control_difference_m"] = spread
        out["control_relative_difference"] = float(spread / np.mean(gains))
    if len(by_k) >= 2:
        a, b = by_k.iloc[-2], by_k.iloc[-1]
        out["stiffest_pair"] = [float(by_k.index[-2]), float(by_k.index[-1])]
        out["stiffest_pair_difference"] = float(abs(b - a) / (0.5 * (a + b)))
        # a stiffer folder still short of the common blows: the pair is not the stiffest
        stiffer = short[short[ladder.column] > by_k.index[-1]]
        out["stiffer_short"] = [str(f) for f in stiffer["folder"]]
        # a control that alone differs by more than the rule: too few blows to judge
        out["resolvable"] = bool(out.get("control_relative_difference", 0.0) <= TOLERANCE)
        out["converged"] = bool(out["stiffest_pair_difference"] <= TOLERANCE
                                and not out["stiffer_short"] and out["resolvable"])
        out["above_control"] = bool(abs(b - a) > spread) if control is not None else None
    if len(by_k) >= 3:
        x, gains = by_k.index.to_numpy(float) ** -ladder.exponent, by_k.to_numpy(float)
        design = np.column_stack([np.ones_like(x), x])
        coef, residual, *_ = np.linalg.lstsq(design, gains, rcond=None)
        dof = len(x) - 2
        sigma2 = float(residual[0]) / dof if dof > 0 and len(residual) else 0.0
        sigma2 = max(sigma2, spread**2)  # no better than the control's spread
        cov = sigma2 * np.linalg.inv(design.T @ design)
        out["gain_rigid_m"] = float(coef[0])
        out["gain_rigid_sd_m"] = float(math.sqrt(cov[0, 0]))
        out["slope"] = float(coef[1])  # m per unit of setting^-exponent (SI)
        slopes = np.diff(gains) / np.diff(x)  # x falls as k grows
        out["neighbour_slopes"] = [float(s) for s in slopes]
        same_sign = bool(np.all(slopes > 0) or np.all(slopes < 0))
        spread_of_slopes = (float(np.max(np.abs(slopes)) / np.min(np.abs(slopes)))
                            if same_sign else math.inf)
        out["extrapolation_valid"] = bool(same_sign and spread_of_slopes <= SLOPE_SPREAD)
    return out


CHECK_MIN_BLOWS = 10
"""A protocol check is read over at least this many blows: over the first few the
control cannot show the spread of chaos, since two settled copies of one pour have not
yet drifted apart (the tube's control: 0.0 % after 1 blow, 5-6 % after 4-9, 4.7 % after
10, within the rule from there on)."""


def pair_check(table: pd.DataFrame, pair: tuple[str, str],
               control: tuple[str, str] | None = None) -> dict:
    """A protocol check on a :func:`study_table` (issue 37.3: the damping that ends a
    blow, the time step): two folders at the same stiffness that differ in one
    setting, their gains over the common blows, and their relative difference against
    :data:`TOLERANCE` and the ``control``'s over the same blows (chaos and settling
    again alone). ``passes`` needs both within the rule and a control that resolves it,
    over at least :data:`CHECK_MIN_BLOWS` blows; None while either folder is short of
    the common blows, or the blows are fewer."""
    rows = table.set_index("folder")
    gains = rows.loc[list(pair), "gain_m"].to_numpy(float)
    out = {"pair": list(pair), "common_blows": int(table["common_blows"].iloc[0]),
           "gains_m": [float(g) for g in gains]}
    if not np.all(np.isfinite(gains)):
        out["passes"] = None
        return out
    out["relative_difference"] = float(abs(gains[0] - gains[1]) / np.mean(gains))
    resolvable = True
    if control is not None:
        c = rows.loc[list(control), "gain_m"].to_numpy(float)
        out["control_relative_difference"] = float(abs(c[0] - c[1]) / np.mean(c))
        resolvable = out["control_relative_difference"] <= TOLERANCE
    resolvable &= out["common_blows"] >= CHECK_MIN_BLOWS
    out["resolvable"] = bool(resolvable)
    out["passes"] = (bool(out["relative_difference"] <= TOLERANCE) if resolvable else None)
    return out


def pair_check_markdown(name: str, result: dict, judged: bool = True) -> str:
    """A :func:`pair_check` in a sentence; ``judged=False`` for a comparison that no
    rule judges (the gains side by side, with the control's spread)."""
    a, b = result["pair"]
    n = result["common_blows"]
    if result.get("relative_difference") is None:
        return f"**{name}** (`{a}` against `{b}`): not yet at {n} common blows."
    text = (f"**{name}** (`{a}` against `{b}`, blows 1-{n}): gains "
            f"{1e3 * result['gains_m'][0]:.2f} and {1e3 * result['gains_m'][1]:.2f} mm, "
            f"{100 * result['relative_difference']:.1f} % apart"
            + (f" (rule {100 * TOLERANCE:g} %)" if judged else ""))
    if "control_relative_difference" in result:
        control = 100 * result["control_relative_difference"]
        text += f"; the control over the same blows {control:.1f} %"
    if not judged:
        return text + "."
    verdict = {True: "passes over these blows", False: "fails over these blows",
               None: "too few blows to judge"}[result["passes"]]
    return text + f": **{verdict}**."


def verdict_markdown(result: dict) -> str:
    """The verdict of :func:`verdict` in sentences, for the study's page."""
    mm = 1e3
    ladder = LADDERS[result.get("law", "hooke")]

    def at(value: float) -> str:
        number = f"{value:.0f}" if ladder.unit == "N/m" else f"{ladder.scale * value:g}"
        return f"{number} {ladder.unit}"

    power = {0.5: "1/2", 0.4: "2/5"}.get(ladder.exponent, f"{ladder.exponent:g}")
    gains = ", ".join(f"{mm * g:.2f} mm at {at(kk)}"
                      for kk, g in zip(result["stiffnesses"], result["gains_m"], strict=True))
    lines = [f"Depth gained over blows 1-{result['common_blows']}: {gains}."]
    if result.get("short_of_common_blows"):
        lines.append("Left out, short of those blows: "
                     f"{', '.join(result['short_of_common_blows'])}.")
    if "control_difference_m" in result:
        lines.append(f"The control (the same pour settled again at the same stiffness) "
                     f"differs by {mm * result['control_difference_m']:.2f} mm "
                     f"({100 * result['control_relative_difference']:.1f} %): the spread of "
                     "chaos and settling alone.")
    if "stiffest_pair_difference" in result:
        pair = " and ".join(at(v) for v in result["stiffest_pair"])
        difference = (f"differ by {100 * result['stiffest_pair_difference']:.1f} % against "
                      f"the {100 * result['tolerance']:.0f} % rule")
        if result.get("stiffer_short"):
            lines.append(f"The two stiffest that have run these blows ({pair}) "
                         f"{difference}, but stiffer folders have not "
                         f"({', '.join(result['stiffer_short'])}): **no verdict yet** "
                         "(read them over fewer common blows).")
        elif not result.get("resolvable", True):
            lines.append(f"The two stiffest ({pair}) {difference}, but the "
                         "control alone differs by more than the rule over these blows: "
                         "**too few blows to judge**.")
        else:
            lines.append(f"The two stiffest ({pair}) {difference}: "
                         + ("**converged**." if result["converged"] else "**not converged**."))
    if "gain_rigid_m" in result:
        unit = "(N/m)^1/2" if ladder.unit == "N/m" else f"Pa^{power}"
        slopes = ", ".join(f"{s:.3g}" for s in result["neighbour_slopes"])
        fit = (f"a straight line in {ladder.symbol}^-{power} gives "
               f"{mm * result['gain_rigid_m']:.2f} +- "
               f"{mm * result['gain_rigid_sd_m']:.2f} mm in the rigid limit")
        if result["extrapolation_valid"]:
            lines.append(f"Extrapolated: {fit} (the slopes between neighbouring "
                         f"stiffnesses, {slopes} m {unit}, agree within a factor "
                         f"{SLOPE_SPREAD:g}).")
        else:
            lines.append(f"No rigid limit can be read yet: {fit}, but the slopes between "
                         f"neighbouring stiffnesses in {ladder.symbol}^-{power} ({slopes} m "
                         f"{unit}) differ by more than a factor {SLOPE_SPREAD:g} or change "
                         "sign, so the gain is not yet in its asymptotic regime.")
    return " ".join(lines)


def study_markdown(table: pd.DataFrame) -> str:
    """:func:`study_table` as the markdown table of the docs and the issue."""
    lines = ["| folder | k_n (N/m) | blows | gain over blows 1-{n} (mm) | late blows | "
             "median set (mm) | median rebound (mm) | median rebound/set | "
             "median rise after the first stop (mm) | "
             "K_z from the force (blows) | K_z from the energy (blows) | no reading | "
             "energy check | "
             "max rest shift (um) | wall s / blow | "
             "simulated ms / blow | own last third: median rebound/set (blows) |".format(
                 n=int(table["common_blows"].iloc[0])),
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table.itertuples(index=False):
        lines.append(
            f"| `{r.folder}` | {_stiffness(r)} | {r.blows} | {1e3 * r.gain_m:.2f} | "
            f"{r.late_blows} | {1e3 * r.median_set_m:.3f} | {1e3 * r.median_rebound_m:.3f} | "
            f"{r.median_rebound_over_set:.2f} | {_mm(r.median_rise_after_stop_m)} | "
            f"{_reading(r.median_k_z_force, r.force_blows)} | "
            f"{_reading(r.median_k_z_energy, r.energy_blows)} | {r.unread_blows} | "
            f"{r.energy_check_min:.4f} | {1e6 * r.max_rest_shift_m:.1f} | "
            f"{r.wall_s_per_blow:.0f} | {1e3 * r.simulated_s_per_blow:.1f} | "
            f"{r.own_median_rebound_over_set:.2f} ({r.own_late_blows}) |")
    return "\n".join(lines)


def _stiffness(row) -> str:
    law = getattr(row, "contact_law", "hooke")
    if law in HERTZ_LAWS:
        kind = "Hertz" if law == "hertz" else "viscoelastic Hertz"
        return f"{kind}, E = {1e-9 * row.young_modulus_pa:g} GPa"
    return f"{row.normal_stiffness_n_m:.0f}"


def _reading(value: float, blows: int) -> str:
    return f"{value:.1f} ({blows})" if blows else "-"


def _mm(value: float) -> str:
    return f"{1e3 * value:.3f}" if math.isfinite(value) else "-"


__all__ = ["CHECK_MIN_BLOWS", "LADDERS", "SLOPE_SPREAD", "TOLERANCE", "Ladder", "common_blows",
           "contact_law", "depth_table", "late_resistance", "pair_check", "pair_check_markdown",
           "read_folder", "stiffness_settings", "study_markdown", "study_table", "verdict",
           "verdict_markdown"]
