"""The layout of an output folder, owned here: what ``infer`` and ``compare`` write
and what ``report``, ``plan``, ``holdout`` and ``design`` read.

An ``infer`` folder holds::

    posterior.nc              ArviZ InferenceData (posterior, sample_stats,
                              posterior_predictive, log_likelihood, observed_data);
                              the predictive and the log-likelihood of every k-th
                              draw (about 1000 in all; the draw coordinate says which)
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
PROVENANCE = "provenance.json"  # a DEM campaign's description (granular_hammer.dem)
CHECKS = "checks.json"  # its bed's checks against measured physics
SIDE_FILES = (TRUTH, PROVENANCE, CHECKS)
"""Files that describe a data set and travel with its copy in an ``infer`` folder."""
COMPARISON = "comparison.csv"
COMPARISON_TOTALS = "comparison_totals.csv"
COMPARISON_MARKDOWN = "comparison.md"


class ResultsError(ValueError):
    """A folder that is not (or not a complete) output folder."""


def is_fit_folder(folder) -> bool:
    return (Path(folder) / POSTERIOR).exists()


def write_fit(out, dataset, idata, summary, verdict: str, data_source=None) -> Path:
    """Write a fit: the data (and the :data:`SIDE_FILES` found in ``data_source``: the
    truth of a simulated data set, the provenance and checks of a DEM campaign),
    ``posterior.nc``, ``summary.csv`` and ``diagnostics.txt``."""
    from granular_hammer.data.schema import write_dataset

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_dataset(dataset, out / DATA)
    for name in SIDE_FILES if data_source is not None else ():
        if (Path(data_source) / name).exists():
            shutil.copy(Path(data_source) / name, out / DATA / name)
    write_netcdf(stored_draws(idata), out / POSTERIOR)
    summary.to_csv(out / SUMMARY, index_label="parameter")
    (out / DIAGNOSTICS).write_text(verdict + "\n")
    return out


def write_netcdf(idata, path) -> Path:
    """``idata`` to one netCDF-4 file, a group per ArviZ group, as
    ``InferenceData.to_netcdf`` writes it (``az.from_netcdf`` reads it back), but each
    variable stored in one chunk, uncompressed: h5netcdf's default chunks made the
    1000 x 1200 predictive and log-likelihood of a 12-series fit 0.8 s each to write,
    one chunk 0.14 s. ArviZ's own writer gave 20.3 MB with and without its zlib
    option; this one 23.0 MB, for 0.7 s of writing instead of 1.8 s."""
    import xarray as xr

    path = Path(path)
    mode = "w"
    if idata.attrs:
        xr.Dataset(attrs=idata.attrs).to_netcdf(path, mode=mode, engine="h5netcdf")
        mode = "a"
    for group in idata.groups():
        data = getattr(idata, group)
        encoding = {name: {"chunksizes": var.shape} for name, var in data.data_vars.items()
                    if var.ndim and all(var.shape) and var.dtype.kind in "fiub"}
        data.to_netcdf(path, mode=mode, group=group, engine="h5netcdf", encoding=encoding)
        mode = "a"
    return path


def stored_draws(idata):
    """``idata`` as ``posterior.nc`` keeps it: every draw of the posterior, and of the
    per-observation groups (log-likelihood; the predictive is thinned already) the
    draws the predictive kept, about ``posterior.PREDICTIVE_DRAWS``: 4 x 1000
    log-likelihood draws of 1200 depths were 38 of 73 MB and 1.4 s of writing each
    ``infer``, for a PSIS-LOO of the saved file that 1000 draws serve as well. A fit in
    memory keeps them all (``compare`` computes its LOO there)."""
    if "log_likelihood" not in idata.groups() or "posterior_predictive" not in idata.groups():
        return idata
    kept = idata.posterior_predictive["draw"].values
    if len(kept) == idata.log_likelihood.sizes["draw"]:
        return idata
    stored = idata.copy()
    stored.log_likelihood = idata.log_likelihood.sel(draw=kept)
    return stored


def posterior_file(folder) -> Path:
    path = Path(folder) / POSTERIOR
    if not path.exists():
        raise ResultsError(f"{path}: not found (run `granular-hammer infer` first)")
    return path


def read_posterior(folder):
    """The InferenceData of an ``infer`` folder (a :class:`ResultsError` naming the
    file if it is not one: unreadable, or without a posterior group)."""
    import arviz as az

    path = posterior_file(folder)
    try:
        idata = az.from_netcdf(str(path))
    except Exception as err:  # netCDF4/h5netcdf/xarray raise many kinds on a bad file
        raise ResultsError(f"{path}: not a readable posterior file ({type(err).__name__}: "
                           f"{str(err).splitlines()[0] if str(err) else 'no detail'})") from None
    if "posterior" not in idata.groups():
        raise ResultsError(f"{path}: has no posterior group (not written by `granular-hammer "
                           "infer`)")
    return idata


def data_dir(folder) -> Path:
    """The copy of the fitted data set in an ``infer`` folder."""
    path = Path(folder) / DATA
    if not (path / "experiments.csv").exists():
        raise ResultsError(f"{folder} holds {POSTERIOR} but no {DATA}/ copy of the data set; "
                           "re-run `granular-hammer infer` to write one")
    return path


SUMMARY_COLUMNS = ("mean", "sd", "hdi_3%", "hdi_97%", "r_hat", "ess_bulk")
"""The columns of ``summary.csv`` that readers use (ArviZ's summary writes them)."""


def read_summary(folder):
    """``summary.csv`` of an ``infer`` folder, one row per parameter (a
    :class:`ResultsError` naming the file if it cannot be read or lacks a column of
    :data:`SUMMARY_COLUMNS`)."""
    import pandas as pd

    path = Path(folder) / SUMMARY
    if not path.is_file():
        raise ResultsError(f"{path}: not found (run `granular-hammer infer` first)")
    try:
        table = pd.read_csv(path, index_col=0)
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as err:
        raise ResultsError(f"{path}: not a readable CSV file ({str(err).splitlines()[0]})"
                           ) from None
    missing = [c for c in SUMMARY_COLUMNS if c not in table.columns]
    if missing:
        raise ResultsError(f"{path}: no column {', '.join(missing)} (not written by "
                           "`granular-hammer infer`)")
    for column in SUMMARY_COLUMNS:
        if not pd.api.types.is_numeric_dtype(table[column]):
            raise ResultsError(f"{path}: column {column} holds text where numbers belong")
    return table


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
           "POSTERIOR", "ResultsError", "SUMMARY", "SUMMARY_COLUMNS", "TRUTH", "data_dir",
           "is_fit_folder", "posterior_file", "read_comparison_markdown", "read_posterior",
           "read_summary", "read_verdict", "stored_draws", "write_comparison", "write_fit",
           "write_netcdf"]
