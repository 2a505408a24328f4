"""The numbers of a ./scripts/dem_analysis.sh run, in one text, for the README's
"Virtual experiments" section and data/dem/README.md: the posteriors' key rows and
each experiment's K_z, the comparisons' totals, the hold-outs blow by blow in
summary, the residuals of the posterior predictive check, the bed preparations, and
how the open beds' K_z scales with the drop height (and with the impactor's diameter
once the campaign has two).

Usage: .venv/bin/python scripts/dem_digest.py OUT
       .venv/bin/python scripts/dem_digest.py --table RECORD DATA
Prints the digest and writes OUT/digest.txt, OUT/series_table.md (one row per series:
its set-up, last depth, K_z under the paper's law and under lateral+hardening, the
posterior predictive residuals and the hold-out under both) and
OUT/friction_scaling.csv (the regression of log K_z per experiment on log h and log d
over the posterior draws, from the posteriors, which the kept record in
data/dem/analysis does not hold). With --table, only the series table, from a kept
record (data/dem/analysis, whose files dem_analysis_keep.sh renames) and the data
set it was computed on.
"""

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from granular_hammer.inference.posterior import residual_summary

ROWS = ["K_v", "K_z", "K_v/K_z", "lambda/D", "K_z_janssen", "beta", "n",
        "increment_scatter", "tau_K_v", "tau_K_z", "sigma_m"]
FITS = ["fit", "fit_weight", "fit_hardening", "fit_per_law"]
COMPARISONS = ["fit", "laws", "populations"]
HOLDOUTS = ["holdout", "holdout_hardening", "holdout_per_law", "holdout_diameter",
            "holdout_preparation", "holdout_preparation_hardening"]


def _fits(out, lines):
    for fit in FITS:
        path = out / fit / "summary.csv"
        if not path.exists():
            continue
        table = pd.read_csv(path, index_col=0)
        lines.append(f"--- {fit}")
        for row in ROWS + [r for r in table.index if str(r).startswith("K_z_experiment")]:
            if row in table.index:
                r = table.loc[row]
                lines.append(f"  {row:40s} {r['mean']:.4g} ± {r['sd']:.3g}  "
                             f"[{r['hdi_3%']:.4g}, {r['hdi_97%']:.4g}]  r_hat {r['r_hat']:.3f}"
                             f"  ess {r['ess_bulk']:.0f}")
        diagnostics = out / fit / "diagnostics.txt"
        if diagnostics.exists():
            lines.append("  " + " | ".join(diagnostics.read_text().split("\n")).strip())


def _comparisons(out, lines):
    for folder in COMPARISONS:
        path = out / folder / "comparison_totals.csv"
        if path.exists():
            lines.append(f"--- {folder}/comparison_totals.csv")
            lines.append(pd.read_csv(path).to_string(float_format=lambda x: f"{x:.2f}"))


def _median_off(r):
    """A hold-out summary row's median error after the last blow, in per cent."""
    return 100 * (r.last_median_m / r.last_depth_m - 1)


def _holdouts(out, lines):
    for folder in HOLDOUTS:
        path = out / folder / "holdout_summary.csv"
        if not path.exists():
            continue
        lines.append(f"--- {folder}")
        for _, r in pd.read_csv(path).iterrows():
            lines.append(
                f"  {r.experiment_id:22s} inside {r.inside_fraction:.2f}  first outside "
                f"{r.first_outside}  last {1e3 * r.last_depth_m:.1f} mm, predicted "
                f"{1e3 * r.last_median_m:.1f} [{1e3 * r.last_lo_m:.1f}, {1e3 * r.last_hi_m:.1f}]"
                f" ({_median_off(r):+.0f} %)  fit ok {r.fit_ok}, r_hat {r.fit_max_r_hat:.3f}, "
                f"divergences {r.fit_divergences}"
                + (f" at target_accept {r.fit_target_accept:g}"
                   if "fit_target_accept" in r else ""))


def _residuals(out, lines):
    for folder in ["report", "report_hardening"]:
        path = out / folder / "residuals.csv"
        if not path.exists():
            continue
        table = pd.read_csv(path)
        lines.append(f"--- {folder}/residuals.csv (inside the 94 % band: "
                     f"{table['inside'].mean():.2f} of all depths)")
        for _, r in residual_summary(table).iterrows():
            lines.append(f"  {r.experiment_id:22s} mean residual over the first half "
                         f"{1e3 * r.first_half_mean_m:+.2f} mm, largest "
                         f"{1e3 * r.largest_abs_m:.2f} mm, inside {r.inside_fraction:.2f}")


def _preparations(out, lines):
    path = out / "preparations.csv"
    if not path.exists():
        return
    t = pd.read_csv(path)
    lines.append("--- preparations (second bed minus first, mm)")
    for (ref, other), g in t.groupby(["reference", "preparation"], sort=False):
        d = 1e3 * g["difference_m"]
        lines.append(f"  {other} - {ref}: {d.min():+.2f} to {d.max():+.2f}, last "
                     f"{d.iloc[-1]:+.2f}; bulk density ratio {g['bulk_density_ratio'].iloc[0]:.4f}")


# each table's file in a dem_analysis.sh run folder and in the kept record
SOURCES = {"fit": ("fit/summary.csv", "summary.csv"),
           "hardening": ("fit_hardening/summary.csv", "summary_hardening.csv"),
           "residuals": ("report/residuals.csv", "residuals.csv"),
           "residuals_hardening": ("report_hardening/residuals.csv", "residuals_hardening.csv"),
           "holdout": ("holdout/holdout_summary.csv", "holdout_summary.csv"),
           "holdout_hardening": ("holdout_hardening/holdout_summary.csv",
                                 "holdout_hardening_summary.csv")}


def _read(folder, key, **kwargs):
    for name in SOURCES[key]:
        if (folder / name).exists():
            return pd.read_csv(folder / name, **kwargs)
    return None


def series_table(folder, experiments):
    """One markdown row per series of the analysis in ``folder`` (a run folder or the
    kept record); ``experiments`` is the data set's experiments.csv as a frame."""
    exps = experiments.set_index("experiment_id")
    fits = {k: _read(folder, k, index_col=0) for k in ("fit", "hardening")}
    residuals = {k: _read(folder, k) for k in ("residuals", "residuals_hardening")}
    source = residuals["residuals"]
    if source is None:
        return f"{folder}: no posterior predictive residuals (report/residuals.csv) to tabulate\n"
    first_half = {k: (residual_summary(v).set_index("experiment_id")["first_half_mean_m"]
                      if v is not None else None) for k, v in residuals.items()}
    holdouts = {k: _read(folder, k) for k in ("holdout", "holdout_hardening")}
    holdouts = {k: (v.set_index("experiment_id") if v is not None else None)
                for k, v in holdouts.items()}

    def kz(fit, exp_id):
        row = f"K_z_experiment[{exp_id}]"
        if fit is None or row not in fit.index:
            return "-"
        return f"{fit.loc[row, 'mean']:.3g} ± {fit.loc[row, 'sd']:.2g}"

    def residual(means, exp_id):
        return "-" if means is None else f"{1e3 * means[exp_id]:+.1f}"

    def held_out(table, exp_id):
        if table is None or exp_id not in table.index:
            return "-"
        r = table.loc[exp_id]
        return (f"{r.inside_fraction:.0%}, {_median_off(r):+.0f} %"
                + ("" if r.fit_ok else " (fit flagged)"))

    head = ("| series | container | d (mm) | h (cm) | blows | z_N (mm) | K_z, paper's law | "
            "K_z, lateral+hardening | residual, first half (mm): paper / hardening | "
            "hold-out inside band, median off at the last blow: paper / hardening |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    for exp_id in exps.index:
        e = exps.loc[exp_id]
        depths = source[source["experiment_id"] == exp_id]["depth_m"]
        if not len(depths):  # a series that this analysis did not have
            continue
        D = e["container_diameter_m"]
        container = f"tube D = {1e3 * D:.1f} mm" if np.isfinite(D) else "periodic"
        last = f"{1e3 * depths.iloc[-1]:.2f}"
        lines.append(
            f"| `{exp_id}` | {container} | {1e3 * e['impactor_diameter_m']:.0f} | "
            f"{1e2 * e['drop_height_m']:.0f} | {len(depths)} | {last} | "
            f"{kz(fits['fit'], exp_id)} | {kz(fits['hardening'], exp_id)} | "
            f"{residual(first_half['residuals'], exp_id)} / "
            f"{residual(first_half['residuals_hardening'], exp_id)} | "
            f"{held_out(holdouts['holdout'], exp_id)} / "
            f"{held_out(holdouts['holdout_hardening'], exp_id)} |")
    return "\n".join(lines) + "\n"


def friction_scaling(out):
    """Least squares of log K_z_e on log h (and log d where it varies) over the open
    beds, once per posterior draw: the exponents' mean, sd and 94 % interval."""
    import arviz as az

    rows = []
    for fit in ["fit", "fit_hardening", "fit_per_law"]:
        path = out / fit / "posterior.nc"
        if not path.exists():
            continue
        post = az.from_netcdf(path).posterior
        if "K_z_experiment" not in post:
            continue
        exps = pd.read_csv(out / fit / "data" / "experiments.csv").set_index("experiment_id")
        ids = [str(i) for i in post["experiment"].values]
        open_ids = [i for i in ids if not np.isfinite(exps.loc[i, "container_diameter_m"])]
        columns = {"log h": np.log(exps.loc[open_ids, "drop_height_m"].to_numpy(float)),
                   "log d": np.log(exps.loc[open_ids, "impactor_diameter_m"].to_numpy(float))}
        columns = {k: v - v.mean() for k, v in columns.items() if np.ptp(v) > 0}
        if not columns or len(open_ids) <= len(columns) + 1:
            continue
        design = np.column_stack([np.ones(len(open_ids))] + list(columns.values()))
        kz = post["K_z_experiment"].sel(experiment=open_ids).values.reshape(-1, len(open_ids))
        coef = np.linalg.lstsq(design, np.log(kz).T, rcond=None)[0][1:]  # (terms, draws)
        for name, c in zip(columns, coef, strict=True):
            rows.append({"fit": fit, "term": name, "mean": c.mean(), "sd": c.std(),
                         "hdi_3%": np.quantile(c, 0.03), "hdi_97%": np.quantile(c, 0.97),
                         "experiments": " ".join(open_ids)})
    return pd.DataFrame(rows)


def main(out):
    out = Path(out)
    lines = [f"digest of {out}"]
    _fits(out, lines)
    _comparisons(out, lines)
    _holdouts(out, lines)
    _residuals(out, lines)
    _preparations(out, lines)
    scaling = friction_scaling(out)
    if len(scaling):
        scaling.to_csv(out / "friction_scaling.csv", index=False, float_format="%.6g")
        lines.append("--- friction_scaling.csv: d log K_z_experiment / d log x over the open beds")
        for _, r in scaling.iterrows():
            lines.append(f"  {r['fit']:14s} {r['term']}: {r['mean']:.3f} ± {r['sd']:.3f} "
                         f"[{r['hdi_3%']:.3f}, {r['hdi_97%']:.3f}]")
    text = "\n".join(lines) + "\n"
    (out / "digest.txt").write_text(text)
    experiments = out / "fit" / "data" / "experiments.csv"
    if experiments.exists():
        (out / "series_table.md").write_text(series_table(out, pd.read_csv(experiments)))
    print(text, end="")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--table":
        print(series_table(Path(sys.argv[2]), pd.read_csv(Path(sys.argv[3]) / "experiments.csv")),
              end="")
    elif len(sys.argv) == 2:
        main(sys.argv[1])
    else:
        sys.exit(__doc__)
