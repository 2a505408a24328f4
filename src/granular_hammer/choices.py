"""Names and defaults that the command line and the library share, without JAX.

The command line offers these choices and defaults without importing JAX (``validate``
and ``report`` never do); the library's settings and checks take them from here, so
there is one list of each, not a copy kept in step by tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from granular_hammer.law_table import open_law_names

MODELS = ("unbounded", "confined", "auto")
"""Where the Janssen-like law applies: nowhere, everywhere, or where d/D >= 0.3."""
OPEN_LAWS = open_law_names()
"""Friction laws of open beds (the law table's, :mod:`granular_hammer.law_table`, less
the Janssen-like law, which :data:`MODELS` places): the command line's choices."""
NOISE_MODELS = ("measurement", "process")
FRICTION_POPULATIONS = ("shared", "per-law")
"""One population K_z for every experiment, or one per law (the Janssen-law
experiments around their own K_z_janssen)."""
HOLDOUT_LEAVE = ("setup", "series", "diameter")
"""What a hold-out fit leaves out with the held-out series."""
CHAIN_METHODS = ("parallel", "vectorized", "sequential")
HIERARCHIES = ("auto", "data-centred", "classic")
SOLVERS = ("auto", "closed_form", "quadrature", "diffrax")
SAMPLERS = ("auto", "nuts", "importance")
"""How a fit draws: importance sampling where its checks hold (auto), NUTS, or
importance sampling first whatever the draws."""
TARGET_ACCEPT = 0.9
"""NUTS's target acceptance probability."""
RETRY_TARGET_ACCEPT = 0.95
"""A fit with divergences is sampled once more at this target (None: never)."""


@dataclass(frozen=True)
class Sampling:
    """Default chain counts and lengths of a command that samples."""

    chains: int
    warmup: int
    draws: int | Literal["auto"]
    seed: int = 0


DEFAULT_SAMPLING = Sampling(chains=4, warmup=150, draws="auto")
"""Every fit's default: importance sampling where its checks hold, else NUTS with 150
warm-up iterations in phases of 30, 50 and 70 (inference.sampling) and draws "auto":
until every judged variable has R-hat <= 1.01 and ESS >= 400."""
SAMPLING = {
    # the default path for each of their fits, and its convergence rule: compare and
    # holdout used fixed 500 + 500 NUTS draws (2 chains for compare) until issue 38
    "infer": DEFAULT_SAMPLING,
    "compare": DEFAULT_SAMPLING,
    "holdout": DEFAULT_SAMPLING,
}
"""Per command; ``inference.fit.InferenceSettings`` defaults to ``SAMPLING["infer"]``."""
MAX_DRAWS = 5000
"""With ``draws="auto"``: the most draws per chain."""

__all__ = ["CHAIN_METHODS", "DEFAULT_SAMPLING", "FRICTION_POPULATIONS", "HIERARCHIES",
           "HOLDOUT_LEAVE", "MAX_DRAWS", "MODELS", "NOISE_MODELS", "OPEN_LAWS",
           "RETRY_TARGET_ACCEPT", "SAMPLERS", "SAMPLING", "SOLVERS", "Sampling", "TARGET_ACCEPT"]
