"""What a report is made from: the data set, an ``infer`` output folder's posterior,
and the side files beside the data (validated before anything is written)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from granular_hammer.data import results
from granular_hammer.data.schema import DataError, Dataset, load_dataset
from granular_hammer.inference import sites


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
        inputs.posterior = posterior_rows(inputs.posterior_dir)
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


class PosteriorRows(NamedTuple):
    """What the report takes from an ``infer`` folder."""

    summary: pd.DataFrame
    ratio: np.ndarray  # K_v/K_z draws
    verdict: str
    residuals: pd.DataFrame | None = None  # posterior.predictive_residuals, if it has them


def posterior_rows(posterior_dir: Path) -> PosteriorRows:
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


def truth_of(dataset: Dataset) -> dict | None:
    """The generator's truths when the data folder carries a ``truth.json`` (simulated)."""
    import json

    path = Path(str(dataset.source)) / results.TRUTH
    if not path.exists():
        return None
    return json.loads(path.read_text())


def side_file(dataset: Dataset, name: str) -> dict | None:
    import json

    path = Path(str(dataset.source)) / name
    return json.loads(path.read_text()) if path.exists() else None


__all__ = ["PosteriorRows", "ReportInputs", "check_side_files", "posterior_rows", "resolve_inputs",
           "side_file", "truth_of"]
