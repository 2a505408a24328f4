"""The comparison's markdown page (``compare``): the ranking by each score, ties,
and the fits that are not to be trusted."""

from __future__ import annotations

import numpy as np
import pandas as pd

from granular_hammer.viz.report.text import markdown_table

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


def doubtful_fits(totals: pd.DataFrame) -> list[str]:
    """One line per candidate whose fit or leave-future-out refit did not converge
    (importance sampling: its k-hat or ESS check failed; NUTS: R-hat above its target
    or undefined, divergences), has a parameter piled against its prior's bound, or
    whose future density is not finite: a comparison of elpds is only as good as the
    fits behind them."""
    from granular_hammer.inference.settings import R_HAT_TARGET

    lines = []
    for _, row in totals.iterrows():
        problems = []
        for label, prefix in (("fit", ""), ("leave-future-out refit", "lfo_")):
            said = []
            if row.get(f"{prefix}path") == "importance":
                if not row.get(f"{prefix}ok", True):
                    said.append("importance weights that fail their checks (Pareto k-hat "
                                f"{float(row.get(f'{prefix}pareto_k_importance')):.2f})")
            else:
                r_hat, divergences = row.get(f"{prefix}max_r_hat"), row.get(f"{prefix}divergences")
                if r_hat is not None and not float(r_hat) <= R_HAT_TARGET:  # NaN included
                    said.append(f"max R-hat {float(r_hat):.3g}")
                if divergences is not None and np.isfinite(divergences) and divergences > 0:
                    said.append(f"{int(divergences)} divergence"
                                + ("s" if divergences > 1 else ""))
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
    doubts = doubtful_fits(totals)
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
    lines += [markdown_table(shown), ""]
    table = per.reset_index().map(lambda v: f"{v:.2f}" if isinstance(v, float) else v)
    lines += ["Per experiment:", "", markdown_table(table), ""]
    return "\n".join(lines)


__all__ = ["TIE_NATS", "comparison_markdown", "doubtful_fits"]
