"""``granular-hammer report``: the paper's analysis of a data set, as a short paper.

Writes ``phenomenology.csv`` (one row per experiment), the figures of the paper
regenerated from the data (:mod:`granular_hammer.viz.paper_figures`) and
``report.md``, a page that shows them with the key numbers. Given the output
folder of ``infer`` (it holds ``posterior.nc`` and a copy of the data in
``data/``), the report adds the ODE posterior and compares it with the scaling
fits and with the paper's estimates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from granular_hammer.analysis.phenomenology import (
    RESISTANCE_WINDOWS,
    ScalingPrefactors,
    fit_dataset,
    resistance_per_blow,
    resistance_scaling,
    resistance_scaling_without_each,
    scaling_prefactors,
)
from granular_hammer.data import results
from granular_hammer.data.schema import DataError, Dataset, load_dataset
from granular_hammer.dem import measures
from granular_hammer.inference import sites
from granular_hammer.paper import CONFINED_ABOVE, ESTIMATES, scaling_amplitudes
from granular_hammer.units import to_mm
from granular_hammer.viz import paper_figures as figures

PAPER = ESTIMATES


@dataclass
class ReportInputs:
    """What a report is made from: the data, and optionally an ``infer`` output folder."""

    dataset: Dataset
    posterior_dir: Path | None = None
    notes: list[str] = field(default_factory=list)
    posterior: PosteriorRows | None = None  # read on resolving


def resolve_inputs(folder: Path) -> ReportInputs:
    """A data-set folder, or an ``infer`` output folder (``posterior.nc`` + ``data/``)."""
    folder = Path(folder)
    if results.is_fit_folder(folder):
        inputs = ReportInputs(load_dataset(results.data_dir(folder)), folder)
    else:
        inputs = ReportInputs(load_dataset(folder))
    check_side_files(Path(str(inputs.dataset.source)))
    if inputs.posterior_dir is not None:
        inputs.posterior = _posterior_rows(inputs.posterior_dir)
    return inputs


_NUMBER, _NUMBERS, _STRING = "a number", "a list of numbers", "a string"
_SIDE_FIELDS = {
    # file: {field: what it must be}; a dict is a JSON object with those fields, and
    # its "*" stands for every field it has
    results.TRUTH: {"K_v": _NUMBER, "K_z": _NUMBER, "janssen_ratio": _NUMBER,
                    "increment_scatter": _NUMBER, "measurement_noise_m": _NUMBER},
    results.PROVENANCE: {
        "material": {"grain_diameter_min_m": _NUMBER, "grain_diameter_max_m": _NUMBER},
        "series": {"*": {"blows_done": _NUMBER, "wall_clock_s": _NUMBERS,
                         "deepest_m": _NUMBERS, "surface_m": _NUMBER, "bed": _STRING}},
        "beds": {"*": {"width_m": _NUMBER, "shape": _STRING}}},
    results.CHECKS: {
        "repose": {"angle_deg": _NUMBER, "mu": _NUMBER},
        "ball_drops": {"*": {k: _NUMBER for k in ("drop_height_m", "ball_diameter_m", "depth_m",
                                                  "uehara_depth_m", "ratio_dem_to_uehara")}}},
}


def check_side_files(folder: Path) -> None:
    """The JSON files a report reads beside the data (``truth.json``,
    ``provenance.json``, ``checks.json``), checked before anything is written: each
    must parse, hold an object, and give every field the report reads the type it
    needs (absent fields are fine: the report leaves out what it cannot say).
    Raises :class:`DataError` naming the file and the field (or the JSON line and
    column)."""
    import json

    for name, fields in _SIDE_FIELDS.items():
        path = folder / name
        if not path.exists():
            continue
        try:
            value = json.loads(path.read_text())
        except UnicodeDecodeError as err:
            raise DataError(path, None, None, f"not UTF-8 text ({err.reason})") from None
        except json.JSONDecodeError as err:
            raise DataError(path, None, None, f"not valid JSON: {err.msg} at line {err.lineno}, "
                            f"column {err.colno}") from None
        _check_fields(value, fields, path)


def _check_fields(value, fields: dict, path, where: str = "") -> None:
    """``where``: the dotted path of ``value`` in the file ("" at the top)."""
    def number(v):
        return isinstance(v, int | float) and not isinstance(v, bool)

    if not isinstance(value, dict):
        raise DataError(path, None, None, f"field {where} must be a JSON object" if where
                        else "must hold a JSON object")
    for key, kind in fields.items():
        for k in (list(value) if key == "*" else [key] if key in value else []):
            item, label = value[k], f"{where}.{k}" if where else str(k)
            if isinstance(kind, dict):
                _check_fields(item, kind, path, label)
                continue
            ok = (number(item) if kind == _NUMBER else isinstance(item, str)
                  if kind == _STRING else isinstance(item, list) and all(map(number, item)))
            if not ok:
                raise DataError(path, None, None, f"field {label} must be {kind}")


def _fmt(value, sd=None, digits=3) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    if sd is None:
        return f"{value:.{digits}g}"
    return f"{value:.{digits}g} ± {sd:.2g}"


class PosteriorRows(NamedTuple):
    """What the report takes from an ``infer`` folder."""

    summary: pd.DataFrame
    ratio: np.ndarray  # K_v/K_z draws
    verdict: str
    residuals: pd.DataFrame | None = None  # posterior.predictive_residuals, if it has them


def _posterior_rows(posterior_dir: Path) -> PosteriorRows:
    summary = results.read_summary(posterior_dir)
    idata = results.read_posterior(posterior_dir)
    if sites.RATIO not in idata.posterior:
        raise results.ResultsError(f"{results.posterior_file(posterior_dir)}: no "
                                   f"{sites.RATIO} draws (not written by `granular-hammer infer`)")
    ratio = np.asarray(idata.posterior[sites.RATIO]).ravel()
    residuals = None
    if {"posterior_predictive", "observed_data"} <= set(idata.groups()):
        from granular_hammer.inference.posterior import predictive_residuals

        try:
            residuals = predictive_residuals(idata)
        except (KeyError, ValueError) as err:
            raise results.ResultsError(f"{results.posterior_file(posterior_dir)}: its posterior "
                                       f"predictive cannot be read ({err})") from None
    return PosteriorRows(summary, ratio, results.read_verdict(posterior_dir) or "", residuals)


def _truth(dataset: Dataset) -> dict | None:
    """The generator's truths when the data folder carries a ``truth.json`` (simulated)."""
    import json

    path = Path(str(dataset.source)) / results.TRUTH
    if not path.exists():
        return None
    return json.loads(path.read_text())


def _side_file(dataset: Dataset, name: str) -> dict | None:
    import json

    path = Path(str(dataset.source)) / name
    return json.loads(path.read_text()) if path.exists() else None


def _first_blows(dataset: Dataset, summary: pd.DataFrame | None) -> pd.DataFrame:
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


def _virtual_experiments(dataset: Dataset, posterior) -> list[str]:
    """A section on DEM data (a ``provenance.json`` from :mod:`granular_hammer.dem`
    beside the data): what they are, the bed's checks, the first blow."""
    provenance = _side_file(dataset, results.PROVENANCE)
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
                  "depths so far are fitted):", "", _markdown_table(status), ""]
    lines += _rebound_lines(dataset, provenance)
    geometry = _dem_geometry(dataset, provenance)
    if geometry is not None:
        lines += ["Geometry: how far each series stayed from the bed's floor and how wide its "
                  "box is, against the paper's set-up (tip at least 10 grain diameters above "
                  "the bottom, after Stone et al. 2004; unbounded for D > 8 d). A periodic box "
                  "has no wall: the impactor meets its own image one period away.", "",
                  _markdown_table(geometry), ""]
    checks = _side_file(dataset, results.CHECKS)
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
            lines += [_markdown_table(drops), ""]
    lines += ["The first blow, measured and from the model (closed form, no weight):", "",
              _markdown_table(_first_blows(dataset, None if posterior is None
                                           else posterior.summary)), ""]
    return lines


def _rebound_summary(dataset: Dataset, provenance: dict | None) -> pd.DataFrame | None:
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


def _elastic_series(dataset: Dataset) -> list[str]:
    summary = _rebound_summary(dataset, _side_file(dataset, results.PROVENANCE))
    if summary is None:
        return []
    return [f"`{e}`" for e in summary.loc[summary["elastic_dominated"], "experiment_id"]]


def _rebound_lines(dataset: Dataset, provenance: dict) -> list[str]:
    """Whether the blows were plastic: each series' late-blow rebound against its set
    (:mod:`granular_hammer.dem.measures`), and what follows when they were not; then
    whether the campaign was shown converged (a ``convergence`` record in its
    provenance)."""
    summary = _rebound_summary(dataset, provenance)
    if summary is None:
        lines = ["Rebound against set: not recorded (the provenance has no deepest "
                 "points or starting depths).", ""]
    else:
        lines = ["Rebound against set over the last third of each series (the rebound: "
                 "deepest point of a blow minus its rest depth; the set: what the blow added "
                 "to the rest depth):", "", measures.rebound_markdown(summary), ""]
        elastic = int(summary["elastic_dominated"].sum())
        if elastic:
            lines += [f"**{elastic} of {len(summary)} series are dominated by elastic "
                      f"rebound** (median rebound/set above {measures.ELASTIC_ABOVE:g}): "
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


def _dem_geometry(dataset: Dataset, provenance: dict) -> pd.DataFrame | None:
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


def _resistance_section(spans: pd.DataFrame | None, dataset: Dataset, written) -> list[str]:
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
                     "K_z,eff per span": " -> ".join(_fmt(v) for v in group["K_z_eff"]),
                     "n per span": " -> ".join(_fmt(v, digits=2) for v in exponents[1:])})
    lines += [_markdown_table(pd.DataFrame(rows)), "",
              f"![resistance]({written['resistance_figure'].name})", ""]
    elastic = _elastic_series(dataset)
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
    return lines + [""] + _scaling_paragraph(
        resistance_scaling(dataset), resistance_scaling_without_each(dataset),
        resistance_scaling(dataset, history="series"),
        resistance_scaling(dataset, history="blows+energy"))


SCALING_BETA_RESOLVED = 0.05
"""Smallest |beta| the report calls a dependence on the blows (with 3 sd as well):
the resistance changes by 3.5 % per doubling of N."""


def _scaling_paragraph(fit, without_each: dict | None = None, per_series=None,
                       with_energy=None) -> list[str]:
    """Depth or blows: :func:`~granular_hammer.analysis.phenomenology.resistance_scaling`
    over the unbounded series."""
    head = ("**Depth or blows?** Each blow's energy balance, with the paper's drag "
            "`K_v rho d^2 v^2` and a friction `K rho g d^(3-alpha) z^alpha N^beta` (N the "
            "blow), fitted over the unbounded series")
    if fit is None:
        return [head + ": not done (it needs at least two unbounded series, of "
                "different blow energies to tell depth from blows).", ""]
    bound = f"; on a search bound: {fit.at_bound}" if fit.at_bound else ""
    if not fit.converged:
        bound += "; **the search did not converge: do not use these numbers**"
    resolved = abs(fit.beta) > max(3 * fit.beta_sd, SCALING_BETA_RESOLVED)
    verdict = ("the resistance depends on the blows taken, not on depth alone: the bed "
               f"{'hardens' if fit.beta > 0 else 'softens'} with the blows, which neither "
               "of the paper's laws contains" if resolved else
               "no dependence on the blows taken is resolved")
    return [head + f" ({fit.n_series} series, {fit.n_blows} blows"
            + (f", {fit.excluded} that did not advance left out" if fit.excluded else "")
            + f"): alpha = {fit.alpha:.2f} ± {fit.alpha_sd:.2f}, **beta = {fit.beta:.2f} ± "
            f"{fit.beta_sd:.2f}**, K = {_fmt(fit.friction)} ± {_fmt(fit.friction_sd)}, K_v = "
            f"{_fmt(fit.inertial)} ± {_fmt(fit.inertial_sd)}; the misfit of a blow's log energy "
            f"{fit.residual_sd:.2f}; corr(ln z, ln N) = {fit.correlation:.2f}{bound}. Both of "
            f"the paper's laws have alpha = 2, beta = 0: {verdict}."
            + _without_each_text(without_each or {})
            + _per_series_text(fit, per_series)
            + _with_energy_text(fit, with_energy)
            + " (Newey-West sd; on exact depths only: a photo error of the order of an "
            "advance biases it.)", ""]


def _per_series_text(fit, per_series) -> str:
    if per_series is None or not per_series.converged:
        return ""
    better = "worse" if per_series.aic > fit.aic else "better"
    return (f" The alternative, a prefactor of each series' own instead of `N^beta` (the "
            f"set-up, its blow energy, not the blows taken), fits {better}: AIC "
            f"{per_series.aic - fit.aic:+.1f} (alpha = {per_series.alpha:.2f} ± "
            f"{per_series.alpha_sd:.2f}).")


def _with_energy_text(fit, with_energy) -> str:
    if with_energy is None or not with_energy.converged:
        return ""
    return (f" With the blow energy E as well, a friction `K N^beta (E/E_mean)^gamma`: "
            f"beta = {with_energy.beta:.2f} ± {with_energy.beta_sd:.2f}, gamma = "
            f"{with_energy.gamma:.2f} ± {with_energy.gamma_sd:.2f}, alpha = "
            f"{with_energy.alpha:.2f} ± {with_energy.alpha_sd:.2f}, AIC "
            f"{with_energy.aic - fit.aic:+.1f} against N^beta alone (a friction set by the "
            "work done, (N E)^beta, would have gamma = beta)"
            + (f"; on a search bound: {with_energy.at_bound} (depth, blows and energy are "
               "not separated by these series)" if with_energy.at_bound else "") + ".")


def _without_each_text(without_each: dict) -> str:
    fits = {k: f for k, f in without_each.items() if f is not None}
    if not fits:
        return ""
    if len(fits) > 4:
        betas = [f.beta for f in fits.values()]
        return (f" Each unbounded series left out in turn: beta from {min(betas):.2f} to "
                f"{max(betas):.2f} ({len(fits)} fits).")
    parts = ", ".join(f"{f.beta:.2f} ± {f.beta_sd:.2f} without {k}" for k, f in fits.items())
    return f" Each unbounded series left out in turn: beta = {parts}."


def _residual_lines(residuals: pd.DataFrame | None) -> list[str]:
    """Section 5's residual structure (:func:`~granular_hammer.inference.posterior.
    residual_summary`): where the data leave the posterior predictive."""
    if residuals is None or residuals.empty:
        return []
    from granular_hammer.inference.posterior import residual_summary

    table = residual_summary(residuals)

    def mm(column):
        return [_fmt(to_mm(v), digits=2) for v in table[column]]

    rows = pd.DataFrame({
        "series": table["experiment_id"], "blows": table["blows"],
        "data - median, first half [mm]": mm("first_half_mean_m"),
        "second half [mm]": mm("second_half_mean_m"),
        "largest residual, absolute [mm]": mm("largest_abs_m"),
        "inside the 94 % band": [f"{v:.0%}" for v in table["inside_fraction"]]})
    inside = residuals["inside"].mean()
    return ["Residuals against the posterior predictive (data minus its median, mean over "
            "each half of a series' blows; `residuals.csv` has every depth): a model that "
            "describes the data has both halves near 0 and about 94 % of the depths inside "
            f"the band; here {inside:.0%} of all depths are inside.", "",
            _markdown_table(rows), ""]


def _truth_value(truth: dict, name: str) -> float:
    kv, kz = truth.get("K_v", np.nan), truth.get("K_z", np.nan)
    a, b = scaling_amplitudes(kv, kz)
    values = {"K_v": kv, "K_z": kz, "K_v/K_z": kv / kz, "A": a, "B": b,
              "lambda/D": truth.get("janssen_ratio", np.nan),
              "increment_scatter": truth.get("increment_scatter", np.nan),
              "sigma_m": truth.get("measurement_noise_m", np.nan)}
    return float(values.get(name, np.nan))


def _markdown_table(frame: pd.DataFrame) -> str:
    header = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, rule, *body])


def write_report(inputs: ReportInputs, out) -> dict[str, Path]:
    """Fit, plot and write the report into ``out``; returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dataset = inputs.dataset
    table = fit_dataset(dataset)
    written = {"phenomenology": out / "phenomenology.csv"}
    table.to_csv(written["phenomenology"], index=False, float_format="%.6g")
    spans = resistance_per_blow(dataset)
    written["resistance"] = out / "resistance.csv"
    spans.to_csv(written["resistance"], index=False, float_format="%.6g")

    try:
        scaling: ScalingPrefactors | None = scaling_prefactors(table)
    except ValueError as err:
        scaling = None
        inputs.notes.append(f"scaling fits skipped: {err}")

    written["fig1b"] = figures.figure_single_series(dataset, out / "fig1b_series.png")
    written["fig2a"] = figures.figure_energy(dataset, out / "fig2a_energy.png")
    written["fig2b"] = figures.figure_diameter(dataset, out / "fig2b_diameter.png")
    written["fig2c"] = figures.figure_density(dataset, out / "fig2c_density.png")
    written["fig3a"] = figures.figure_master_curve(dataset, table, out / "fig3a_master_curve.png")
    if scaling is not None:
        written["fig3bc"] = figures.figure_crossover_scaling(table, scaling,
                                                             out / "fig3bc_scaling.png")
    written["fig4"] = figures.figure_confinement(dataset, table, out / "fig4_confinement.png")
    written["resistance_figure"] = figures.figure_resistance(dataset, out / "resistance.png")

    posterior = inputs.posterior
    if inputs.posterior_dir is not None:
        posterior = posterior or _posterior_rows(inputs.posterior_dir)
        written["ratio"] = figures.figure_ratio(posterior.ratio, scaling, out / "ratio.png")
        if posterior.residuals is not None:
            written["residuals"] = out / "residuals.csv"
            posterior.residuals.to_csv(written["residuals"], index=False, float_format="%.6g")

    written["report"] = out / "report.md"
    written["report"].write_text(_page(dataset, table, scaling, posterior, written, inputs,
                                       spans))
    return written


def _page(dataset, table, scaling, posterior, written, inputs, spans) -> str:
    n_exp, n_depths = len(dataset.experiments), len(dataset.impacts)
    ratio = dataset.confinement()
    n_confined = int(np.sum(ratio >= CONFINED_ABOVE))
    truth = _truth(dataset)
    lines = ["# Penetration by successive impacts: analysis of a campaign", ""]
    lines += [f"Data: `{dataset.source}`, {n_exp} experiments, {n_depths} measured depths "
              f"({n_exp - n_confined} with d/D < {CONFINED_ABOVE}, {n_confined} "
              "confined)."]
    if truth is not None:
        stated = ", ".join(f"{k} = {truth[k]}" for k in ("K_v", "K_z", "janssen_ratio")
                           if k in truth)
        lines += ["", f"**These data are synthetic** (`truth.json` beside them: {stated}; "
                  "the shipped replica is described in `data/README.md`)."]
    lines += ["", "## 1. Two regimes and a master curve", "",
              "Each series is fitted by least squares with the paper's master curve "
              "`(z_N - z_0)/z_c = (N/N_c)/(1 + N/N_c)^(2/3)` for the crossover depth `z_c` and "
              "the crossover impact number `N_c`, and with its confined form "
              "`(N/N_c)^(alpha+2/3)/(1+N/N_c)^(2/3)` for the large-N exponent `alpha`. The "
              "uncertainties are least-squares ones (residual-scaled covariance): they treat "
              "the residuals as independent and are a lower bound when increments scatter.",
              "", f"![single series]({written['fig1b'].name})",
              f"![energy]({written['fig2a'].name})",
              f"![diameter]({written['fig2b'].name})",
              f"![density]({written['fig2c'].name})",
              f"![master curve]({written['fig3a'].name})", ""]
    shown = table[["experiment_id", "d_over_D", "z_c_m", "z_c_m_sd", "N_c", "N_c_sd", "alpha",
                   "alpha_sd"]].copy()
    shown["z_c [mm]"] = [_fmt(to_mm(v), to_mm(s)) for v, s in zip(shown.z_c_m, shown.z_c_m_sd,
                                                              strict=True)]
    shown["N_c"] = [_fmt(v, s) for v, s in zip(table.N_c, table.N_c_sd, strict=True)]
    shown["alpha"] = [_fmt(v, s) for v, s in zip(table.alpha, table.alpha_sd, strict=True)]
    shown["d/D"] = [f"{v:.2f}" for v in shown.d_over_D]
    lines += [_markdown_table(shown[["experiment_id", "d/D", "z_c [mm]", "N_c", "alpha"]]), ""]

    lines += ["## 2. Crossover scaling: A and B", ""]
    if scaling is None:
        lines += ["Not enough unbounded experiments for the scaling fits.", ""]
    else:
        lines += [
            f"Over the {scaling.A.n_points} unbounded experiments, `z_c/d = A v_i/sqrt(g d)` "
            f"gives **A = {_fmt(scaling.A.slope, scaling.A.slope_sd)}** (paper: {PAPER['A']}) "
            f"and `N_c = B rho v_i d^(5/2)/(m sqrt g)` gives "
            f"**B = {_fmt(scaling.B.slope, scaling.B.slope_sd)}** (paper: {PAPER['B']}).",
            "Through `A = sqrt(3 K_v/K_z)` and `B = 2 sqrt(3) sqrt(K_v^3/K_z)` they imply "
            f"K_v/K_z = {_fmt(scaling.ratio, scaling.ratio_sd)} (paper 0.4 ± 0.2), "
            f"sqrt(K_v^3/K_z) = {_fmt(scaling.root, scaling.root_sd)} (paper 4 ± 3), "
            f"K_v = {_fmt(scaling.inertial, scaling.inertial_sd)}, "
            f"K_z = {_fmt(scaling.friction, scaling.friction_sd)}."
            + ("" if truth is None else
               f" The generator's truths give A = {_truth_value(truth, 'A'):.3g} and "
               f"B = {_truth_value(truth, 'B'):.3g}."), "",
            f"![scaling]({written['fig3bc'].name})", ""]
    lines += ["## 3. Confinement", "",
              f"For d/D >= {CONFINED_ABOVE} the walls change the law towards `ln N`: "
              "the fitted exponent alpha drops below 1/3.", "",
              f"![confinement]({written['fig4'].name})", ""]
    small = table[table.d_over_D < CONFINED_ABOVE].alpha
    big = table[table.d_over_D >= CONFINED_ABOVE].alpha
    lines += [f"Mean alpha: {_fmt(small.mean())} for d/D < {CONFINED_ABOVE} "
              f"({small.size} series), {_fmt(big.mean()) if big.size else 'n/a'} above "
              f"({big.size} series).", ""]

    lines += _resistance_section(spans, dataset, written)
    lines += ["## 5. The ODE model's posterior", ""]
    if posterior is None:
        lines += ["No posterior given: run `granular-hammer infer DATA_DIR --out OUT` and then "
                  "`granular-hammer report OUT --out REPORT` to compare the Bayesian fit of "
                  "the full impact-by-impact model with the scaling estimates above.", ""]
    else:
        summary, ratio_draws, verdict, residuals = posterior
        rows = [n for n in sites.KEY_ROWS if n in summary.index]
        post = summary.loc[rows, ["mean", "sd", "hdi_3%", "hdi_97%", "r_hat", "ess_bulk"]]
        post = post.reset_index().rename(columns={post.index.name or "index": "parameter"})
        if truth is not None:
            post["truth"] = [_truth_value(truth, name) for name in post["parameter"]]
        post = post.map(lambda v: f"{v:.4g}" if isinstance(v, float) else v)
        lines += [
            "The posterior of the impact-by-impact model (hierarchical, with process noise "
            "unless the infer run said otherwise) uses every depth, not two fitted numbers "
            "per series:", "", _markdown_table(post), "",
            f"K_v/K_z = {ratio_draws.mean():.3f} ± {ratio_draws.std():.3f} (posterior mean ± "
            "sd), against the paper's 0.4 ± 0.2 by eye"
            + (f" and {_fmt(scaling.ratio, scaling.ratio_sd)} from the scaling fit above."
               if scaling is not None else "."),
            "", f"![ratio]({written['ratio'].name})", "", "```", verdict, "```", ""]
        if sites.HARDENING in summary.index:
            beta = summary.loc[sites.HARDENING]
            lines += [f"The fit's open beds have the history term (a +hardening law): K_z "
                      f"is the friction of the first blow, and blow N meets N^beta times it, "
                      f"beta = {_fmt(beta['mean'], beta['sd'])}, so the ratio above is the "
                      "first blow's; the paper's law has beta = 0.", ""]
        if sites.K_Z_JANSSEN in summary.index:
            kz_j, kz = summary.loc[sites.K_Z_JANSSEN], summary.loc[sites.K_Z]
            lines += [f"The experiments under the Janssen-like law have their own population "
                      f"(--kz-population per-law): K_z_janssen = "
                      f"{_fmt(kz_j['mean'], kz_j['sd'])}, against the open beds' K_z = "
                      f"{_fmt(kz['mean'], kz['sd'])}; the ratio above is the open beds'.", ""]
        lines += _residual_lines(residuals)
    comparison = (results.read_comparison_markdown(inputs.posterior_dir)
                  if inputs.posterior_dir else None)
    if comparison is not None:
        lines += [comparison.replace("## Model comparison", "## 6. Model comparison"), ""]
    lines += _virtual_experiments(dataset, posterior)
    lines += ["## Caveats", "",
              "- The master curve is an interpolation between the asymptotes `z_N - z_0 = N L0` "
              "and `z_N^3 - z_0^3 = 3 N (T0 v_i)^2 L0`; with `z_0` comparable to `z_N` (50 mm "
              "in the paper) and the pure-drag increment only a scaling estimate, the fitted "
              "z_c and N_c are not exactly `sqrt(3) v_i T0` and `sqrt(3) T0 v_i/L0`, so A and B "
              "carry a bias of their own besides their sd: on simulated data compare them "
              "with the truths quoted in section 2; the ODE posterior has no such bias. "
              "Of the two, `K_z = 3 B / (2 A^3)` rests on the N^(1/3) regime alone and is "
              "unbiased on the model's own data when z_N >> z_0; `A = sqrt(3 K_v/K_z)` rests "
              "on an early increment of exactly L0, while the model's first blows go "
              "L0 ln(drag/friction) deep, so A and K_v/K_z from the scaling fits come out "
              "low (tests/test_phenomenology.py).",
              "- Least-squares sd assume independent residuals; impact-to-impact scatter makes "
              "them correlated.", ""]
    lines += [f"- {note}" for note in inputs.notes]
    lines += ["", "Files: " + ", ".join(f"`{p.name}`" for p in written.values()), ""]
    return "\n".join(lines)


TIE_NATS = 1.0
"""Differences of elpd below this are called a tie (leave-future-out has no standard
error; PSIS-LOO also ties under twice its ``dse``)."""


def _ranking(totals: pd.DataFrame, method: str, score: str, dse: str | None = None):
    """``(claim, detail)``: which candidate ``score`` (an elpd column) puts first and
    by how much over the second, with the standard error of that difference where
    the column ``dse`` gives it; a lead under :data:`TIE_NATS` or under twice its
    standard error is a tie, not a preference."""
    ordered = totals.sort_values(score, ascending=False)
    best, second = ordered.iloc[0], ordered.iloc[1]
    gap = float(best[score] - second[score])
    error = float(second[dse]) if dse is not None and dse in ordered else float("nan")
    lead = f"{gap:.1f} +- {error:.1f} nats" if np.isfinite(error) else f"{gap:.1f} nats"
    if gap < TIE_NATS or (np.isfinite(error) and gap < 2 * error):
        bound = (f"twice its standard error or {TIE_NATS:.0f} nat" if np.isfinite(error)
                 else f"{TIE_NATS:.0f} nat")
        return (f"{method} does not separate `{best['model']}` and `{second['model']}`",
                f"({lead}: under {bound})")
    return f"{method} prefers `{best['model']}`", f"by {lead} over `{second['model']}`"


def _doubtful_fits(totals: pd.DataFrame) -> list[str]:
    """One line per candidate whose fit or leave-future-out refit did not converge
    (R-hat above its target or undefined, divergences), has a parameter piled against
    its prior's bound, or whose future density is not finite: a comparison of elpds is
    only as good as the fits behind them."""
    from granular_hammer.inference.fit import R_HAT_TARGET

    lines = []
    for _, row in totals.iterrows():
        problems = []
        for label, r_hat, divergences in (
                ("fit", row.get("max_r_hat"), row.get("divergences")),
                ("leave-future-out refit", row.get("lfo_max_r_hat"), row.get("lfo_divergences"))):
            said = []
            if r_hat is not None and not float(r_hat) <= R_HAT_TARGET:  # NaN included
                said.append(f"max R-hat {float(r_hat):.3g}")
            if divergences is not None and np.isfinite(divergences) and divergences > 0:
                said.append(f"{int(divergences)} divergence" + ("s" if divergences > 1 else ""))
            if said:
                problems.append(f"its {label} has " + " and ".join(said))
        for label, column in (("fit", "at_prior_bound"),
                              ("leave-future-out refit", "lfo_at_prior_bound")):
            said = row.get(column)
            if isinstance(said, str) and said:
                problems.append(f"in its {label}, {said} (the bound, not the data, sets it)")
        lfo = row.get("elpd_lfo")
        if lfo is not None and not np.isfinite(lfo):
            problems.append(f"its leave-future-out density is {lfo} (the refit's draws "
                            "cannot predict the rest of a series)")
        if problems:
            lines.append(f"- `{row['model']}`: " + "; ".join(problems))
    return lines


def comparison_markdown(per: pd.DataFrame, totals: pd.DataFrame, fraction: float) -> str:
    """The model-comparison tables (``granular-hammer compare``) as Markdown."""
    names = list(totals["model"])
    lines = [f"## Model comparison: {' vs '.join(names)}", "",
             "PSIS-LOO (ArviZ) on the pointwise log-likelihood, and leave-future-out: each "
             f"model refitted on the first {fraction:.0%} of every series predicts the rest "
             "(joint predictive density of the future blows). Higher elpd is better; "
             "differences of a few nats are within noise (compare with `dse`).", ""]
    several = len(totals) > 1
    loo = (" ".join(_ranking(totals, "PSIS-LOO", "elpd_loo", "dse"))
           if several and "elpd_loo" in totals else None)
    if several and "elpd_lfo" in totals:
        claim, detail = _ranking(totals, "Leave-future-out", "elpd_lfo")
        lines += [f"**{claim}** {detail}" + (f"; {loo}." if loo else "."), ""]
    elif loo:
        lines += [f"**{loo}** (leave-future-out not run).", ""]
    doubts = _doubtful_fits(totals)
    if doubts:
        lines += ["**Fits not to trust** (the ranking above counts them as they are):", "",
                  *doubts, ""]
    for _, row in totals.iterrows():
        if isinstance(row.get("law_parameter"), str) and row["law_parameter"]:
            lines.append(f"- `{row['model']}`: {row['law_parameter']} = "
                         f"{row['law_parameter_mean']:.3g} +- {row['law_parameter_sd']:.2g} "
                         f"(94 % HDI {row['law_parameter_hdi_3%']:.3g} to "
                         f"{row['law_parameter_hdi_97%']:.3g})")
    if lines[-1].startswith("- `"):
        lines.append("")
    # the bound sentences are in "Fits not to trust" above, too long for a cell
    shown = totals.drop(columns=[c for c in ("at_prior_bound", "lfo_at_prior_bound")
                                 if c in totals])
    shown = shown.map(lambda v: f"{v:.2f}" if isinstance(v, float) else v)
    lines += [_markdown_table(shown), ""]
    table = per.reset_index().map(lambda v: f"{v:.2f}" if isinstance(v, float) else v)
    lines += ["Per experiment:", "", _markdown_table(table), ""]
    return "\n".join(lines)


__all__ = ["PAPER", "ReportInputs", "comparison_markdown", "resolve_inputs", "write_report"]

