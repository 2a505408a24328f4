"""The report page: ``phenomenology.csv``, the paper's figures and ``report.md``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from granular_hammer.analysis.phenomenology import (
    ScalingPrefactors,
    fit_dataset,
    scaling_prefactors,
)
from granular_hammer.analysis.resistance import resistance_per_blow
from granular_hammer.data import results
from granular_hammer.inference import sites
from granular_hammer.paper import CONFINED_ABOVE
from granular_hammer.units import to_mm
from granular_hammer.viz import paper_figures as figures
from granular_hammer.viz.report.dem_section import (
    resistance_section,
    virtual_experiments,
)
from granular_hammer.viz.report.inputs import ReportInputs, posterior_rows, truth_of
from granular_hammer.viz.report.scaling_text import residual_lines
from granular_hammer.viz.report.text import PAPER, fmt, markdown_table, truth_value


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
        posterior = posterior or posterior_rows(inputs.posterior_dir)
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
    truth = truth_of(dataset)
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
    shown["z_c [mm]"] = [fmt(to_mm(v), to_mm(s)) for v, s in zip(shown.z_c_m, shown.z_c_m_sd,
                                                              strict=True)]
    shown["N_c"] = [fmt(v, s) for v, s in zip(table.N_c, table.N_c_sd, strict=True)]
    shown["alpha"] = [fmt(v, s) for v, s in zip(table.alpha, table.alpha_sd, strict=True)]
    shown["d/D"] = [f"{v:.2f}" for v in shown.d_over_D]
    lines += [markdown_table(shown[["experiment_id", "d/D", "z_c [mm]", "N_c", "alpha"]]), ""]

    lines += ["## 2. Crossover scaling: A and B", ""]
    if scaling is None:
        lines += ["Not enough unbounded experiments for the scaling fits.", ""]
    else:
        lines += [
            f"Over the {scaling.A.n_points} unbounded experiments, `z_c/d = A v_i/sqrt(g d)` "
            f"gives **A = {fmt(scaling.A.slope, scaling.A.slope_sd)}** (paper: {PAPER['A']}) "
            f"and `N_c = B rho v_i d^(5/2)/(m sqrt g)` gives "
            f"**B = {fmt(scaling.B.slope, scaling.B.slope_sd)}** (paper: {PAPER['B']}).",
            "Through `A = sqrt(3 K_v/K_z)` and `B = 2 sqrt(3) sqrt(K_v^3/K_z)` they imply "
            f"K_v/K_z = {fmt(scaling.ratio, scaling.ratio_sd)} (paper 0.4 ± 0.2), "
            f"sqrt(K_v^3/K_z) = {fmt(scaling.root, scaling.root_sd)} (paper 4 ± 3), "
            f"K_v = {fmt(scaling.inertial, scaling.inertial_sd)}, "
            f"K_z = {fmt(scaling.friction, scaling.friction_sd)}."
            + ("" if truth is None else
               f" The generator's truths give A = {truth_value(truth, 'A'):.3g} and "
               f"B = {truth_value(truth, 'B'):.3g}."), "",
            f"![scaling]({written['fig3bc'].name})", ""]
    lines += ["## 3. Confinement", "",
              f"For d/D >= {CONFINED_ABOVE} the walls change the law towards `ln N`: "
              "the fitted exponent alpha drops below 1/3.", "",
              f"![confinement]({written['fig4'].name})", ""]
    small = table[table.d_over_D < CONFINED_ABOVE].alpha
    big = table[table.d_over_D >= CONFINED_ABOVE].alpha
    lines += [f"Mean alpha: {fmt(small.mean())} for d/D < {CONFINED_ABOVE} "
              f"({small.size} series), {fmt(big.mean()) if big.size else 'n/a'} above "
              f"({big.size} series).", ""]

    lines += resistance_section(spans, dataset, written)
    lines += ["## 5. The ODE model's posterior", ""]
    if posterior is None:
        lines += ["No posterior given: run `granular-hammer infer DATA_DIR --out OUT` and then "
                  "`granular-hammer report OUT --out REPORT` to compare the Bayesian fit of "
                  "the full impact-by-impact model with the scaling estimates above.", ""]
    else:
        summary, ratio_draws, verdict, residuals = posterior
        rows = [n for n in sites.key_rows() if n in summary.index]
        post = summary.loc[rows, ["mean", "sd", "hdi_3%", "hdi_97%", "r_hat", "ess_bulk"]]
        post = post.reset_index().rename(columns={post.index.name or "index": "parameter"})
        if truth is not None:
            post["truth"] = [truth_value(truth, name) for name in post["parameter"]]
        post = post.map(lambda v: f"{v:.4g}" if isinstance(v, float) else v)
        lines += [
            "The posterior of the impact-by-impact model (hierarchical, with process noise "
            "unless the infer run said otherwise) uses every depth, not two fitted numbers "
            "per series:", "", markdown_table(post), "",
            f"K_v/K_z = {ratio_draws.mean():.3f} ± {ratio_draws.std():.3f} (posterior mean ± "
            "sd), against the paper's 0.4 ± 0.2 by eye"
            + (f" and {fmt(scaling.ratio, scaling.ratio_sd)} from the scaling fit above."
               if scaling is not None else "."),
            "", f"![ratio]({written['ratio'].name})", "", "```", verdict, "```", ""]
        if sites.HARDENING in summary.index:
            beta = summary.loc[sites.HARDENING]
            lines += [f"The fit's open beds have the history term (a +hardening law): K_z "
                      f"is the friction of the first blow, and blow N meets N^beta times it, "
                      f"beta = {fmt(beta['mean'], beta['sd'])}, so the ratio above is the "
                      "first blow's; the paper's law has beta = 0.", ""]
        if sites.K_Z_JANSSEN in summary.index:
            kz_j, kz = summary.loc[sites.K_Z_JANSSEN], summary.loc[sites.K_Z]
            lines += [f"The experiments under the Janssen-like law have their own population "
                      f"(--kz-population per-law): K_z_janssen = "
                      f"{fmt(kz_j['mean'], kz_j['sd'])}, against the open beds' K_z = "
                      f"{fmt(kz['mean'], kz['sd'])}; the ratio above is the open beds'.", ""]
        lines += residual_lines(residuals)
    comparison = (results.read_comparison_markdown(inputs.posterior_dir)
                  if inputs.posterior_dir else None)
    if comparison is not None:
        lines += [comparison.replace("## Model comparison", "## 6. Model comparison"), ""]
    lines += virtual_experiments(dataset, posterior)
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


__all__ = ["write_report"]
