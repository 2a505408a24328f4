"""The report's paragraphs on the resistance's scaling with the blows and the
posterior-predictive residuals."""

from __future__ import annotations

import pandas as pd

from granular_hammer.units import to_mm
from granular_hammer.viz.report.text import fmt, markdown_table

SCALING_BETA_RESOLVED = 0.05
"""Smallest |beta| the report calls a dependence on the blows (with 3 sd as well):
the resistance changes by 3.5 % per doubling of N."""


def scaling_paragraph(fit, without_each: dict | None = None, per_series=None,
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
            f"{fit.beta_sd:.2f}**, K = {fmt(fit.friction)} ± {fmt(fit.friction_sd)}, K_v = "
            f"{fmt(fit.inertial)} ± {fmt(fit.inertial_sd)}; the misfit of a blow's log energy "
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


def residual_lines(residuals: pd.DataFrame | None) -> list[str]:
    """Section 5's residual structure (:func:`~granular_hammer.inference.posterior.
    residual_summary`): where the data leave the posterior predictive."""
    if residuals is None or residuals.empty:
        return []
    from granular_hammer.inference.posterior import residual_summary

    table = residual_summary(residuals)

    def mm(column):
        return [fmt(to_mm(v), digits=2) for v in table[column]]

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
            markdown_table(rows), ""]


__all__ = ["SCALING_BETA_RESOLVED", "residual_lines", "scaling_paragraph"]
