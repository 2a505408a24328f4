"""Data sets on disk: two tidy CSV files, strictly validated, and padded arrays.

A data set is a folder with ``experiments.csv`` (one row per experiment) and
``impacts.csv`` (one row per measured depth); ``data/README.md`` describes the
columns. Every check runs before any computation; a refusal is a
:class:`DataError` whose message names the file, the row (the file's line
number, the header being line 1) and the column.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from granular_hammer.units import to_g, to_mm

EXPERIMENTS_FILE = "experiments.csv"
IMPACTS_FILE = "impacts.csv"

EXPERIMENT_COLUMNS = [
    "experiment_id", "impactor_diameter_m", "impactor_mass_kg", "hammer_mass_kg",
    "drop_height_m", "bulk_density_kg_m3", "container_diameter_m", "initial_depth_m",
]
OPTIONAL_EXPERIMENT_COLUMNS = ["grain_material", "grain_diameter_m"]
IMPACT_COLUMNS = ["experiment_id", "impact", "depth_m"]

# column -> (field of Experiment, largest plausible SI value, what a too-large value suggests)
_PHYSICAL = {
    "impactor_diameter_m": ("impactor_diameter", 1.0, "millimetres"),
    "impactor_mass_kg": ("impactor_mass", 50.0, "grams"),
    "hammer_mass_kg": ("hammer_mass", 50.0, "grams"),
    "drop_height_m": ("drop_height", 10.0, "millimetres"),
    "bulk_density_kg_m3": ("bulk_density", 20_000.0, "a wrong unit"),
    "container_diameter_m": ("container_diameter", 10.0, "millimetres"),
    "initial_depth_m": ("initial_depth", 5.0, "millimetres"),
    "grain_diameter_m": (None, 0.1, "millimetres"),
}
_SMALLEST_DENSITY = 100.0  # below this a bulk density in kg/m3 is most likely g/cm3
_LARGEST_DEPTH = 10.0  # [m]; a larger depth_m is most likely in millimetres
MAX_IMPACT = 100_000
"""Largest impact number accepted: the model simulates every blow up to the last one
measured, so a series is sized by its largest impact number, not by its rows."""
MAX_SIMULATED_BLOWS = 20_000_000
"""Largest experiments x blows rectangle a data set may ask the model to simulate
(160 MB per float64 array); the padded arrays of a data set are this size."""
MONOTONIC_TOLERANCE = 1.5e-3
"""A depth this much [m] shallower than an earlier one is flagged as non-monotonic."""


class DataError(ValueError):
    """Bad input in a data set; the message names file, row and column."""

    def __init__(self, file, row, column, problem):
        self.file, self.row, self.column, self.problem = str(file), row, column, problem
        where = [self.file]
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column}")
        super().__init__(f"{', '.join(where)}: {problem}")


class DataWarning(UserWarning):
    """Suspicious but admissible input (e.g. a series that goes up beyond noise)."""


def file_line(index: int) -> int:
    """The file's line number of a pandas row index (row 0 is line 2: line 1 is the
    header), for error messages that name the row."""
    return int(index) + 2


def read_csv_file(path: Path, required: list[str]) -> pd.DataFrame:
    """A CSV file as strings, with the ``required`` columns present; any problem is a
    :class:`DataError` naming the file (and the row and column where there is one)."""
    if path.is_dir():
        raise DataError(path, None, None, "is a folder, not a CSV file")
    if not path.is_file():
        raise DataError(path, None, None, "file not found")
    if path.stat().st_size == 0:
        raise DataError(path, None, None, "file is empty (0 bytes): expected a header line "
                        f"with the columns {', '.join(required)}, then data rows")
    try:
        frame = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True,
                            encoding="utf-8-sig")
    except pd.errors.EmptyDataError:
        raise DataError(path, None, None, "no header line and no data (only blank lines)") \
            from None
    except UnicodeDecodeError as err:
        raise DataError(path, None, None, f"not UTF-8 text (byte {err.start} is "
                        f"{err.object[err.start:err.start + 1]!r}): save the file as UTF-8 "
                        "CSV") from None
    except (pd.errors.ParserError, ValueError) as err:
        reason = " ".join(str(err).split()).rstrip(". ")
        raise DataError(path, None, None, f"not a readable CSV file: {reason}") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    for column in required:
        if column not in frame.columns:
            raise DataError(path, 1, column, "required column is missing from the header")
    if frame.columns.duplicated().any():
        dup = frame.columns[frame.columns.duplicated()][0]
        raise DataError(path, 1, dup, "column appears twice in the header")
    if len(frame) == 0:
        raise DataError(path, None, None, "no data rows")
    # A row with fewer fields than the header leaves NaN in the missing cells: empty.
    frame = frame.fillna("")
    return frame.map(lambda s: s.strip() if isinstance(s, str) else s)


def numeric_column(frame: pd.DataFrame, path: Path, column: str, allow_empty: bool = False):
    """A column of ``frame`` as floats; a cell that is not a finite number (or empty,
    unless ``allow_empty``) is a :class:`DataError` naming file, row and column."""
    raw = frame[column]
    values = pd.to_numeric(raw.where(raw != "", None), errors="coerce").astype(float)
    for i in np.flatnonzero(values.isna().to_numpy() | ~np.isfinite(values.to_numpy())):
        text = raw.iloc[i]
        if text == "" and allow_empty:
            continue
        what = "empty" if text == "" else f"not a finite number: {text!r}"
        raise DataError(path, file_line(i), column, f"value is {what}")
    return values


def _check_range(values: pd.Series, path: Path, column: str, *, minimum: float,
                 strict: bool = True) -> None:
    for i, value in enumerate(values):
        if value is None or math.isnan(value):
            continue
        bad = value <= minimum if strict else value < minimum
        if bad:
            sign = ">" if strict else ">="
            raise DataError(path, file_line(i), column,
                            f"must be {sign} {minimum:g}, got {value:g}")
    _, largest, unit = _PHYSICAL.get(column, (None, math.inf, ""))
    for i, value in enumerate(values):
        if value is not None and not math.isnan(value) and value > largest:
            raise DataError(path, file_line(i), column,
                            f"{value:g} is implausibly large for SI units; it looks like "
                            f"{unit} (this column is in SI units)")


def validate_experiments(frame: pd.DataFrame, path: Path) -> pd.DataFrame:
    """Check and type the experiment table; raise :class:`DataError` on the first problem."""
    ids = frame["experiment_id"]
    for i, value in enumerate(ids):
        if value == "":
            raise DataError(path, file_line(i), "experiment_id", "empty experiment id")
    duplicated = ids.duplicated()
    if duplicated.any():
        i = int(np.flatnonzero(duplicated.to_numpy())[0])
        raise DataError(path, file_line(i), "experiment_id",
                        f"duplicate experiment id {ids.iloc[i]!r}")
    out = frame.copy()
    for column in EXPERIMENT_COLUMNS[1:]:
        allow_empty = column == "container_diameter_m"
        values = numeric_column(frame, path, column, allow_empty=allow_empty)
        if column == "initial_depth_m":
            _check_range(values, path, column, minimum=0.0, strict=False)
        else:
            _check_range(values, path, column, minimum=0.0)
        out[column] = values
    for i, rho in enumerate(out["bulk_density_kg_m3"]):
        if rho < _SMALLEST_DENSITY:
            raise DataError(path, file_line(i), "bulk_density_kg_m3",
                            f"{rho:g} kg/m3 is implausibly small; it looks like g/cm3")
    if "grain_diameter_m" in frame.columns:
        values = numeric_column(frame, path, "grain_diameter_m", allow_empty=True)
        _check_range(values, path, "grain_diameter_m", minimum=0.0)
        out["grain_diameter_m"] = values
    narrow = out["container_diameter_m"] <= out["impactor_diameter_m"]
    if narrow.any():
        i = int(np.flatnonzero(narrow.to_numpy())[0])
        raise DataError(path, file_line(i), "container_diameter_m",
                        f"container ({out['container_diameter_m'].iloc[i]:g} m) is not wider "
                        f"than the impactor ({out['impactor_diameter_m'].iloc[i]:g} m)")
    return out


def validate_impacts(frame: pd.DataFrame, path: Path, experiments: pd.DataFrame) -> pd.DataFrame:
    """Check and type the measurements against the experiment table."""
    known = set(experiments["experiment_id"])
    for i, value in enumerate(frame["experiment_id"]):
        if value not in known:
            raise DataError(path, file_line(i), "experiment_id",
                            f"unknown experiment id {value!r} (not in {EXPERIMENTS_FILE})")
    impact = numeric_column(frame, path, "impact")
    for i, value in enumerate(impact):
        if value != round(value) or value < 1:
            got = frame["impact"].iloc[i]
            raise DataError(path, file_line(i), "impact",
                            f"impact number must be an integer >= 1, got {got!r}")
        if value > MAX_IMPACT:
            raise DataError(path, file_line(i), "impact",
                            f"impact number {frame['impact'].iloc[i]} is beyond the largest "
                            f"accepted, {MAX_IMPACT:,}: the model simulates every blow up to "
                            "the last one, so a series this long is refused (split it, or "
                            "check for a typo)")
    depth = numeric_column(frame, path, "depth_m")
    for i, value in enumerate(depth):
        if value > _LARGEST_DEPTH:
            raise DataError(path, file_line(i), "depth_m",
                            f"{value:g} is implausibly large for metres; it looks like "
                            "millimetres (this column is in SI units)")
    out = frame.copy()
    out["impact"] = impact.astype(int)
    out["depth_m"] = depth
    duplicated = out.duplicated(["experiment_id", "impact"])
    if duplicated.any():
        i = int(np.flatnonzero(duplicated.to_numpy())[0])
        raise DataError(path, file_line(i), "impact",
                        f"duplicate measurement for experiment {out['experiment_id'].iloc[i]!r}, "
                        f"impact {out['impact'].iloc[i]}")
    z0 = out["experiment_id"].map(experiments.set_index("experiment_id")["initial_depth_m"])
    above = out["depth_m"] < z0
    if above.any():
        i = int(np.flatnonzero(above.to_numpy())[0])
        raise DataError(path, file_line(i), "depth_m",
                        f"depth {out['depth_m'].iloc[i]:g} m is above the initial depth "
                        f"{z0.iloc[i]:g} m of experiment {out['experiment_id'].iloc[i]!r}")
    for exp_id, series in out.sort_values("impact").groupby("experiment_id", sort=False):
        drop = series["depth_m"].cummax() - series["depth_m"]
        if (drop > MONOTONIC_TOLERANCE).any():
            j = series.index[int(np.argmax(drop.to_numpy() > MONOTONIC_TOLERANCE))]
            warnings.warn(
                f"{path}, row {file_line(j)}, column depth_m: experiment {exp_id!r} rises by "
                f"{to_mm(drop.max()):.1f} mm, more than measurement noise "
                f"({to_mm(MONOTONIC_TOLERANCE):.1f} mm)", DataWarning, stacklevel=3)
    cells = len(known) * int(out["impact"].max())
    if cells > MAX_SIMULATED_BLOWS:
        i = int(np.argmax(out["impact"].to_numpy()))
        raise DataError(path, file_line(i), "impact",
                        f"{len(known)} experiments x {int(out['impact'].max()):,} blows = "
                        f"{cells:,} blows to simulate, more than the {MAX_SIMULATED_BLOWS:,} "
                        "accepted in one data set: split the campaign")
    missing = known - set(out["experiment_id"])
    if missing:
        warnings.warn(f"{path}: experiments without measurements: {sorted(missing)}",
                      DataWarning, stacklevel=3)
    return out


@dataclass
class Dataset:
    """A validated data set: the experiment table and the measurements (SI)."""

    experiments: pd.DataFrame
    impacts: pd.DataFrame
    source: str = "<memory>"

    @property
    def experiment_ids(self) -> list[str]:
        return list(self.experiments["experiment_id"])

    def confinement(self) -> np.ndarray:
        """d / D per experiment (0 for an unbounded bed)."""
        return confinement(self.experiments)

    def experiment_fields(self) -> dict[str, np.ndarray]:
        """The set-up columns as arrays named by the fields of
        :class:`~granular_hammer.physics.parameters.Experiment` (D = inf when unbounded)."""
        return experiment_fields(self.experiments)

    def experiment_batch(self):
        """The experiment table as one batched :class:`Experiment` (imports JAX)."""
        from granular_hammer.physics.parameters import Experiment

        return Experiment(**self.experiment_fields())

    def padded(self) -> tuple[np.ndarray, np.ndarray]:
        """``(depth, mask)``: the ragged series padded to experiments x impacts (the
        largest impact number), depth 0 where ``mask`` is False (gaps allowed)."""
        ids = self.experiment_ids
        n_impacts = int(self.impacts["impact"].max())
        depth = np.zeros((len(ids), n_impacts))
        mask = np.zeros((len(ids), n_impacts), dtype=bool)
        row = {exp_id: k for k, exp_id in enumerate(ids)}
        rows = self.impacts["experiment_id"].map(row).to_numpy()
        cols = self.impacts["impact"].to_numpy(int) - 1
        depth[rows, cols] = self.impacts["depth_m"].to_numpy(float)
        mask[rows, cols] = True
        return depth, mask


EXPERIMENT_FIELDS = {column: field for column, (field, _, _) in _PHYSICAL.items() if field}
"""CSV column -> field of :class:`~granular_hammer.physics.parameters.Experiment`."""


def experiment_fields(table) -> dict[str, np.ndarray]:
    """Set-up columns of an experiment table (a DataFrame, or one row of it as a
    Series) as float arrays named by the fields of ``Experiment``; an empty container
    diameter (unbounded bed) becomes ``inf``."""
    fields = {}
    for column, field in EXPERIMENT_FIELDS.items():
        value = np.asarray(table[column], dtype=float)
        if column == "container_diameter_m":
            value = np.where(np.isnan(value), np.inf, value)
        fields[field] = value
    return fields


def confinement(table) -> np.ndarray:
    """d / D of an experiment table (0 for an unbounded bed): the one place it is
    computed from data (``Experiment.confinement`` is the same ratio in JAX)."""
    fields = experiment_fields(table)
    return fields["impactor_diameter"] / fields["container_diameter"]


def load_dataset(folder) -> Dataset:
    """Read and validate a data-set folder; raise :class:`DataError` on bad input."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(folder, None, None, "data-set folder not found")
    exp_path = folder / EXPERIMENTS_FILE
    experiments = validate_experiments(read_csv_file(exp_path, EXPERIMENT_COLUMNS), exp_path)
    imp_path = folder / IMPACTS_FILE
    impacts = validate_impacts(read_csv_file(imp_path, IMPACT_COLUMNS), imp_path, experiments)
    return Dataset(experiments, impacts, str(folder))


def load_experiments(path) -> pd.DataFrame:
    """Read and validate one experiments CSV (for ``simulate``)."""
    path = Path(path)
    if path.is_dir():
        path = path / EXPERIMENTS_FILE
    return validate_experiments(read_csv_file(path, EXPERIMENT_COLUMNS), path)


def _json_ready(value):
    """``value`` with every non-finite float (an unbounded bed's infinite container
    diameter, a draw beyond range) as ``None``, and numpy scalars as Python ones."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    return value


def write_json(path, value) -> Path:
    """Write strict JSON (no ``Infinity``/``NaN``, which strict parsers refuse): a
    non-finite number is written as ``null``."""
    import json
    import os

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")  # atomic: a stop never leaves half a file
    tmp.write_text(json.dumps(_json_ready(value), indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)
    return path


def _format_float(x):
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else repr(float(x))


def write_dataset(dataset: Dataset, folder) -> Path:
    """Write a data set (exact float round trip); creates the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    exp = dataset.experiments.copy()
    for column in EXPERIMENT_COLUMNS[1:] + ["grain_diameter_m"]:
        if column in exp.columns:
            exp[column] = exp[column].map(_format_float)
    ordered = EXPERIMENT_COLUMNS + [c for c in exp.columns if c not in EXPERIMENT_COLUMNS]
    exp[ordered].to_csv(folder / EXPERIMENTS_FILE, index=False)
    imp = dataset.impacts.copy()
    imp["depth_m"] = imp["depth_m"].map(_format_float)
    ordered = IMPACT_COLUMNS + [c for c in imp.columns if c not in IMPACT_COLUMNS]
    imp[ordered].to_csv(folder / IMPACTS_FILE, index=False)
    return folder


def summarize_dataset(dataset: Dataset) -> str:
    """A one-screen text summary: experiments, series lengths, regimes covered."""
    from granular_hammer.paper import CONFINED_ABOVE as walls

    e = dataset.experiments
    counts = dataset.impacts.groupby("experiment_id").size().reindex(dataset.experiment_ids)
    counts = counts.fillna(0).astype(int)
    last = dataset.impacts.groupby("experiment_id")["impact"].max().reindex(dataset.experiment_ids)
    gaps = int((last.fillna(0) - counts).sum())
    confinement = dataset.confinement()
    from granular_hammer.paper import GRAVITY

    energy = e["hammer_mass_kg"] * GRAVITY * e["drop_height_m"]
    lines = [
        f"data set {dataset.source}: OK",
        f"  experiments: {len(e)}   measured depths: {len(dataset.impacts)}   "
        f"missing photos (gaps): {gaps}",
        f"  impacts per series: min {counts.min()}, median {int(counts.median())}, "
        f"max {counts.max()}",
        f"  impactor diameter d: {to_mm(e['impactor_diameter_m'].min()):.0f}-"
        f"{to_mm(e['impactor_diameter_m'].max()):.0f} mm   "
        f"impactor mass m0: {to_g(e['impactor_mass_kg'].min()):.0f}-"
        f"{to_g(e['impactor_mass_kg'].max()):.0f} g",
        "  bulk density rho: "
        f"{', '.join(f'{r:g}' for r in sorted(e['bulk_density_kg_m3'].unique()))} kg/m3",
        f"  impact energy E = m_i g h: {energy.min():.3g}-{energy.max():.3g} J",
        f"  confinement d/D: unbounded {int((confinement == 0).sum())}, "
        f"d/D < {walls}: {int(((confinement > 0) & (confinement < walls)).sum())}, "
        f"d/D >= {walls}: {int((confinement >= walls).sum())}"
        + (f" (max {confinement.max():.2f})" if confinement.max() > 0 else ""),
    ]
    width = max(len(i) for i in dataset.experiment_ids)
    lines.append("  series:")
    ratio = dict(zip(dataset.experiment_ids, confinement, strict=True))
    for exp_id, n in counts.items():
        row = e.set_index("experiment_id").loc[exp_id]
        dd = "unbounded" if ratio[exp_id] == 0 else f"d/D={ratio[exp_id]:.2f}"
        lines.append(f"    {exp_id:<{width}}  {n:4d} depths"
                     f"  d={to_mm(row['impactor_diameter_m']):.0f} mm"
                     f"  rho={row['bulk_density_kg_m3']:g}  h={to_mm(row['drop_height_m']):.0f} mm"
                     f"  {dd}")
    return "\n".join(lines)


__all__ = [
    "EXPERIMENT_FIELDS", "DataError", "DataWarning", "Dataset", "confinement", "experiment_fields",
    "load_dataset", "load_experiments", "summarize_dataset", "validate_experiments",
    "validate_impacts", "write_dataset", "write_json",
]
