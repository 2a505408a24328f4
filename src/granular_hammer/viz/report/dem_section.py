"""The report's sections on virtual experiments: what the DEM data are, the bed's
checks, rebound against set, the geometry, the first blow and the resistance per blow."""

from __future__ import annotations

import numpy as np
import pandas as pd

from granular_hammer.analysis.resistance import (
    RESISTANCE_WINDOWS,
    resistance_scaling,
    resistance_scaling_without_each,
)
from granular_hammer.data import results
from granular_hammer.data.schema import Dataset
from granular_hammer.dem import measures
from granular_hammer.inference import sites
from granular_hammer.paper import CONFINED_ABOVE
from granular_hammer.units import to_mm
from granular_hammer.viz.report.inputs import side_file
from granular_hammer.viz.report.scaling_text import scaling_paragraph
from granular_hammer.viz.report.text import PAPER, fmt, markdown_table


def first_blows(dataset: Dataset, summary: pd.DataFrame | None) -> pd.DataFrame:
    """Each series' first increment z_1 - z_0: measured, the model's with the paper's
    estimates (K_v 6, K_z 15, lambda = D/4 where confined) and, given a posterior,
    with each experiment's posterior-mean K_v, K_z and the mean lambda/D (n/a for a
    confined series of a fit without one lambda/D)."""
    from granular_hammer.data.synthetic import simulate_dataset

    table = dataset.experiments.reset_index(drop=True)
    confined = dataset.confinement() >= CONFINED_ABOVE
    quarter = np.where(confined, table["container_diameter_m"] / 4.0, np.nan)
    first = dataset.impacts[dataset.impacts["impact"] == 1].set_index("experiment_id")
    rows = pd.DataFrame({"experiment_id": table["experiment_id"],
                         "d/D": np.round(dataset.confinement(), 3)})
    rows["measured z_1 - z_0 [mm]"] = [
        to_mm(first.loc[e, "depth_m"] - z0) if e in first.index else np.nan
        for e, z0 in zip(table["experiment_id"], table["initial_depth_m"], strict=True)]

    def increments(kv, kz, lam):
        sim = simulate_dataset(table, kv, kz, janssen_length=lam, n_impacts=1,
                               solver="closed_form")
        z1 = sim.impacts.set_index("experiment_id")["depth_m"]
        return [to_mm(z1[e] - z0) for e, z0 in zip(table["experiment_id"],
                                                   table["initial_depth_m"], strict=True)]

    rows["paper's K [mm]"] = increments(PAPER["K_v"], PAPER["K_z"], quarter)
    if summary is not None:
        def per(name):
            return np.array([summary.loc[f"{name}[{e}]", "mean"] for e in table["experiment_id"]])

        # one lambda/D for every container (the default --lambda janssen); with free
        # lambdas per container, or none, the confined rows are left out
        ratio = summary.loc["lambda/D", "mean"] if "lambda/D" in summary.index else np.nan
        lam = np.where(confined, table["container_diameter_m"] * ratio, np.nan)
        known = ~confined | np.isfinite(lam)
        values = increments(per(sites.K_V_EXPERIMENT), per(sites.K_Z_EXPERIMENT), lam)
        rows["posterior K [mm]"] = np.where(known, values, np.nan)
    return rows.map(lambda v: f"{v:.3g}" if isinstance(v, float) else v)


def virtual_experiments(dataset: Dataset, posterior) -> list[str]:
    """A section on DEM data (a ``provenance.json`` from :mod:`granular_hammer.dem`
    beside the data): what they are, the bed's checks, the first blow."""
    provenance = side_file(dataset, results.PROVENANCE)
    if provenance is None or not str(provenance.get("what", "")).startswith("virtual"):
        return []
    material = provenance.get("material", {})
    lines = ["## Virtual experiments", "",
             f"**These data are discrete-element simulations** ({provenance.get('engine')}), "
             "not measurements and not the model's own data: what the model gets wrong on "
             "them is a finding about the model or about DEM grains. Grains "
             f"{material.get('grain_diameter_min_m', np.nan) * 1e3:.2g}-"
             f"{material.get('grain_diameter_max_m', np.nan) * 1e3:.2g} mm, contacts k_n "
             f"{material.get('normal_stiffness_n_m')} N/m, restitution "
             f"{material.get('restitution')}, friction {material.get('friction')} "
             "(`provenance.json` has the rest).", ""]
    series = provenance.get("series", {})
    if series:
        status = pd.DataFrame([{"series": k, "bed": v.get("bed"), "blows": v.get("blows_done"),
                                "status": v.get("status"),
                                "core-hours": f"{sum(v.get('wall_clock_s', [])) / 3600:.2f}"}
                               for k, v in series.items()])
        lines += ["Campaign status (series not `finished` are still being computed; their "
                  "depths so far are fitted):", "", markdown_table(status), ""]
    lines += rebound_lines(dataset, provenance)
    geometry = dem_geometry(dataset, provenance)
    if geometry is not None:
        lines += ["Geometry: how far each series stayed from the bed's floor and how wide its "
                  "box is, against the paper's set-up (tip at least 10 grain diameters above "
                  "the bottom, after Stone et al. 2004; unbounded for D > 8 d). A periodic box "
                  "has no wall: the impactor meets its own image one period away.", "",
                  markdown_table(geometry), ""]
    checks = side_file(dataset, results.CHECKS)
    if checks and "repose" in checks:
        repose = checks["repose"]
        mu = repose.get("mu", np.nan)
        lines += [f"The bed against measured physics: angle of repose "
                  f"{repose.get('angle_deg', np.nan):.1f} degrees (mu = {mu:.3f}); a ball "
                  "dropped from three heights against Uehara et al.'s law "
                  "`(0.14/mu) (rho_b/rho_g)^(1/2) D_b^(2/3) H^(1/3)` with that mu:", ""]
        drops = pd.DataFrame([{"h [cm]": f"{100 * d.get('drop_height_m', np.nan):.0f}",
                               "D_b [mm]": f"{1e3 * d.get('ball_diameter_m', np.nan):.0f}",
                               "DEM depth [mm]": f"{1e3 * d.get('depth_m', np.nan):.1f}",
                               "Uehara [mm]": f"{1e3 * d.get('uehara_depth_m', np.nan):.1f}",
                               "ratio": f"{d.get('ratio_dem_to_uehara', np.nan):.2f}"}
                              for d in checks.get("ball_drops", {}).values()])
        if len(drops):
            lines += [markdown_table(drops), ""]
    lines += ["The first blow, measured and from the model (closed form, no weight):", "",
              markdown_table(first_blows(dataset, None if posterior is None
                                           else posterior.summary)), ""]
    return lines


def campaign_rebound_summary(dataset: Dataset, provenance: dict | None) -> pd.DataFrame | None:
    """:func:`measures.rebound_summary` of a DEM data set from its provenance, or None
    where the provenance lacks what it needs (deepest points, starting depths)."""
    if provenance is None or not str(provenance.get("what", "")).startswith("virtual"):
        return None
    depths = {e: g.sort_values("impact")["depth_m"].to_numpy()
              for e, g in dataset.impacts.groupby("experiment_id")}
    try:
        summary = measures.rebound_summary(measures.blow_table(provenance.get("series", {}),
                                                               depths))
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
    return None if summary.empty else summary


def elastic_series(dataset: Dataset) -> list[str]:
    summary = campaign_rebound_summary(dataset, side_file(dataset, results.PROVENANCE))
    if summary is None:
        return []
    return [f"`{e}`" for e in summary.loc[summary["elastic_dominated"], "experiment_id"]]


def rebound_lines(dataset: Dataset, provenance: dict) -> list[str]:
    """Whether the blows were plastic: each series' late-blow rebound against its set
    (:mod:`granular_hammer.dem.measures`), and what follows when they were not; then
    whether the campaign was shown converged (a ``convergence`` record in its
    provenance)."""
    summary = campaign_rebound_summary(dataset, provenance)
    if summary is None:
        lines = ["Rebound against set: not recorded (the provenance has no deepest "
                 "points or starting depths).", ""]
    else:
        lines = ["Rebound against set over the last third of each series (the rebound: "
                 "deepest point of a blow minus its rest depth; the set: what the blow added "
                 "to the rest depth):", "", measures.rebound_markdown(summary), ""]
        known = summary.dropna(subset=["median_motion_over_set"])
        if len(known):
            lines += ["Where every late blow recorded the tip after its first stop, the "
                      "larger of its rebound and its rise above the rest after that stop "
                      "judges it (a tip that rose off the bed and came back down to rest at "
                      "its deepest point has no rebound): median over the set " + ", ".join(
                          f"{r.median_motion_over_set:.2f} (`{r.experiment_id}`)"
                          for r in known.itertuples()) + ".", ""]
        elastic = int(summary["elastic_dominated"].sum())
        if elastic:
            lines += [f"**{elastic} of {len(summary)} series are dominated by elastic "
                      f"rebound** (median rebound/set, or where recorded the larger of "
                      f"rebound and rise over the set, above {measures.ELASTIC_ABOVE:g}): "
                      "their late blows mostly bounce. An energy balance on their depths "
                      "(section 4) books each blow's whole energy as plastic work, which "
                      "such a bounce denies, and their rest depths depend on how each "
                      "bounce is brought to rest.", ""]
    if not provenance.get("convergence"):
        lines += ["**This campaign is not shown converged** in its numerical parameters "
                  "(contact stiffness, the damping that ends a blow, the box): its "
                  "`provenance.json` names no convergence study. What the fits below say "
                  "about the resistance (a hardening with the blows) and about which law "
                  "wins is open, not a finding, until one exists.", ""]
    return lines


def dem_geometry(dataset: Dataset, provenance: dict) -> pd.DataFrame | None:
    """Per DEM series: the box (periodic: its period in impactor diameters; a
    cylinder: d/D), the bed's depth, the deepest the tip went during any blow, and
    what was left between tip and floor in grain diameters d_g and in d. None when
    the provenance lacks what it needs (a file from elsewhere: the section goes
    without the table rather than failing)."""
    beds, series = provenance.get("beds"), provenance.get("series")
    material = provenance.get("material", {})
    if not isinstance(beds, dict) or not isinstance(series, dict):
        return None
    diameters = dataset.experiments.set_index("experiment_id")["impactor_diameter_m"]
    rows = []
    try:
        grain = 0.5 * (float(material["grain_diameter_min_m"])
                       + float(material["grain_diameter_max_m"]))
        for name, entry in series.items():
            bed = beds.get(entry.get("bed"), {})
            deepest = [float(v) for v in entry.get("deepest_m", [])]
            if name not in diameters.index or not deepest or "surface_m" not in entry:
                continue
            d, surface, width = (float(diameters[name]), float(entry["surface_m"]),
                                 float(bed.get("width_m", np.nan)))
            box = (f"period {width / d:.1f} d" if bed.get("shape") == "periodic"
                   else f"d/D {d / width:.2f}")
            clearance = surface - max(deepest)
            rows.append({"series": name, "box": box, "bed depth [mm]": f"{to_mm(surface):.1f}",
                         "deepest tip [mm]": f"{to_mm(max(deepest)):.1f}",
                         "tip to floor [d_g]": f"{clearance / grain:.0f}",
                         "tip to floor [d]": f"{clearance / d:.1f}"})
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
    return pd.DataFrame(rows) if rows else None


def resistance_section(spans: pd.DataFrame | None, dataset: Dataset, written) -> list[str]:
    """Section 4: the effective K_z of each span of blows and the local exponent
    (:func:`~granular_hammer.analysis.phenomenology.resistance_per_blow`)."""
    lines = ["## 4. The resistance each series met (energy balance)", "",
             "Every blow spends `E = m_i^2 g h / m` along its advance; over a span of blows "
             "that gives the mean resistance and the friction prefactor the paper's lateral "
             "law would need, `K_z,eff = 3 Delta N E / (rho g d (z_b^3 - z_a^3))`, from the "
             "depths alone (no model, no fit; an upper bound on K_z early on, where drag "
             "takes a share). Under the unbounded law K_z,eff levels off and the local "
             "exponent `n = d ln F / d ln z` tends to 2; under the confined law it grows as "
             f"z / lambda. Each series is cut into {RESISTANCE_WINDOWS} spans of blows "
             "(`resistance.csv` has every number):", ""]
    if spans is None or spans.empty:
        return lines + ["No series has enough measured depths.", ""]
    ratio = dict(zip(dataset.experiment_ids, dataset.confinement(), strict=True))
    rows, last = [], {}
    for exp_id, group in spans.groupby("experiment_id", sort=False):
        exponents = group["exponent"].to_numpy(float)
        last[exp_id] = exponents[-1]
        rows.append({"series": exp_id, "d/D": f"{ratio[exp_id]:.2f}",
                     "blows": " / ".join(f"{a}-{b}" for a, b in zip(group["first"], group["last"],
                                                                      strict=True)),
                     "depth [mm]": f"{to_mm(group['depth_from_m'].iloc[0]):.1f}-"
                                   f"{to_mm(group['depth_to_m'].iloc[-1]):.1f}",
                     "K_z,eff per span": " -> ".join(fmt(v) for v in group["K_z_eff"]),
                     "n per span": " -> ".join(fmt(v, digits=2) for v in exponents[1:])})
    lines += [markdown_table(pd.DataFrame(rows)), "",
              f"![resistance]({written['resistance_figure'].name})", ""]
    elastic = elastic_series(dataset)
    if elastic:
        lines += [f"**Not a resistance for {', '.join(elastic)}**: their late blows are "
                  "dominated by elastic rebound (the virtual-experiment section's table), so "
                  "the energy of a blow is not spent on its set, and this balance, with the "
                  "depth-or-blows fit below, does not measure what resists them.", ""]
    for label, keep, expected in (
            ("unbounded", lambda r: r < CONFINED_ABOVE, "the lateral law: 2"),
            ("confined", lambda r: r >= CONFINED_ABOVE,
             "the confined law: z / lambda at the span's depth, growing")):
        values = np.array([v for e, v in last.items() if keep(ratio[e]) and np.isfinite(v)])
        if values.size:
            lines.append(f"Median exponent over the last two spans, {label} series: "
                         f"{np.median(values):.2f} ({values.size} series; {expected}).")
    return lines + [""] + scaling_paragraph(
        resistance_scaling(dataset), resistance_scaling_without_each(dataset),
        resistance_scaling(dataset, history="series"),
        resistance_scaling(dataset, history="blows+energy"))


__all__ = ["campaign_rebound_summary", "dem_geometry", "elastic_series", "first_blows",
           "rebound_lines", "resistance_section", "virtual_experiments"]
