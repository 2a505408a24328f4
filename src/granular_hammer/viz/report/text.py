"""Formatting shared by the report's sections: numbers with their sd, markdown
tables, the truths of simulated data."""

from __future__ import annotations

import numpy as np
import pandas as pd

from granular_hammer.paper import ESTIMATES, scaling_amplitudes

PAPER = ESTIMATES
"""The paper's estimates, as the report quotes them."""


def fmt(value, sd=None, digits=3) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    if sd is None:
        return f"{value:.{digits}g}"
    return f"{value:.{digits}g} ± {sd:.2g}"


def truth_value(truth: dict, name: str) -> float:
    kv, kz = truth.get("K_v", np.nan), truth.get("K_z", np.nan)
    a, b = scaling_amplitudes(kv, kz)
    values = {"K_v": kv, "K_z": kz, "K_v/K_z": kv / kz, "A": a, "B": b,
              "lambda/D": truth.get("janssen_ratio", np.nan),
              "increment_scatter": truth.get("increment_scatter", np.nan),
              "sigma_m": truth.get("measurement_noise_m", np.nan)}
    return float(values.get(name, np.nan))


def markdown_table(frame: pd.DataFrame) -> str:
    header = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, rule, *body])


__all__ = ["PAPER", "fmt", "markdown_table", "truth_value"]
