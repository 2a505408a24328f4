"""The layout of an output folder, owned here: what ``infer`` and ``compare`` write
and what ``report``, ``plan``, ``holdout`` and ``design`` read.

An ``infer`` folder holds::

    posterior.nc              ArviZ InferenceData (posterior, sample_stats,
                              posterior_predictive, log_likelihood, observed_data)
    summary.csv               one row per parameter (mean, sd, hdi_3%, hdi_97%, r_hat, ess_*)
    diagnostics.txt           the verdict (OK / CHECK) and its numbers
    data/                     the data set that was fitted (and truth.json if simulated)
    posterior_predictive.png, pair.png   figures

``compare`` adds ``comparison.csv`` (per experiment), ``comparison_totals.csv`` and
``comparison.md``; the report includes the latter when it finds it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

POSTERIOR = "posterior.nc"
SUMMARY = "summary.csv"
DIAGNOSTICS = "diagnostics.txt"
DATA = "data"
TRUTH = "truth.json"
COMPARISON = "comparison.csv"
COMPARISON_TOTALS = "comparison_totals.csv"
COMPARISON_MARKDOWN = "comparison.md"


class ResultsError(ValueError):
    """A folder that is not (or not a complete) output folder."""


def is_fit_folder(folder) -> bool:
    return (Path(folder) / POSTERIOR).exists()


def write_fit(out, dataset, idata, summary, verdict: str, data_source=None) -> Path:
    """Write a fit: the data (and the truth file of a simulated data set found in
    ``data_source``), ``posterior.nc``, ``summary.csv`` and ``diagnostics.txt``."""
    from granular_hammer.data.schema import write_dataset

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_dataset(dataset, out / DATA)
    if data_source is not None and (Path(data_source) / TRUTH).exists():
        shutil.copy(Path(data_source) / TRUTH, out / DATA / TRUTH)
    idata.to_netcdf(str(out / POSTERIOR))
    summary.to_csv(out / SUMMARY, index_label="parameter")
    (out / DIAGNOSTICS).write_text(verdict + "\n")
    return out


def posterior_file(folder) -> Path:
    path = Path(folder) / POSTERIOR
    if not path.exists():
        raise ResultsError(f"{path}: not found (run `granular-hammer infer` first)")
    return path


def read_posterior(folder):
    """The InferenceData of an ``infer`` folder."""
    import arviz as az

    return az.from_netcdf(str(posterior_file(folder)))


def data_dir(folder) -> Path:
    """The copy of the fitted data set in an ``infer`` folder."""
    path = Path(folder) / DATA
    if not (path / "experiments.csv").exists():
        raise ResultsError(f"{folder} holds {POSTERIOR} but no {DATA}/ copy of the data set; "
                           "re-run `granular-hammer infer` to write one")
    return path


def read_summary(folder):
    import pandas as pd

    return pd.read_csv(Path(folder) / SUMMARY, index_col=0)


def read_verdict(folder) -> str | None:
    path = Path(folder) / DIAGNOSTICS
    return path.read_text().strip() if path.exists() else None


def write_comparison(out, per, totals, markdown: str) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    per.to_csv(out / COMPARISON, float_format="%.6g")
    totals.to_csv(out / COMPARISON_TOTALS, index=False, float_format="%.6g")
    (out / COMPARISON_MARKDOWN).write_text(markdown)
    return out


def read_comparison_markdown(folder) -> str | None:
    path = Path(folder) / COMPARISON_MARKDOWN
    return path.read_text() if path.exists() else None


__all__ = ["COMPARISON", "COMPARISON_MARKDOWN", "COMPARISON_TOTALS", "DATA", "DIAGNOSTICS",
           "POSTERIOR", "ResultsError", "SUMMARY", "TRUTH", "data_dir", "is_fit_folder",
           "posterior_file", "read_comparison_markdown", "read_posterior", "read_summary",
           "read_verdict", "write_comparison", "write_fit"]
