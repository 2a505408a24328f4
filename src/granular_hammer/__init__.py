"""granular-hammer: penetration of a cylinder into sand by successive hammer blows.

Layers (each imports only the ones above it):

* :mod:`granular_hammer.physics`: parameters, the friction-law table, the impact
  chain, the closed form and the diffrax integrator. Pure JAX, float64.
* :mod:`granular_hammer.data`: the CSV format and its validation, synthetic data
  sets, the layout of output folders. No JAX until a data set is simulated.
* :mod:`granular_hammer.inference`: problem preparation, priors and the numpyro
  model, likelihoods (Kalman filter), NUTS, posterior conversion, model comparison.
* :mod:`granular_hammer.analysis`: phenomenology (the paper's scaling fits),
  planning, leave-one-out prediction.
* :mod:`granular_hammer.viz`: figures and the report.
* :mod:`granular_hammer.cli`: the command line (parses, calls, prints).

The package computes in float64: the closed-form oracles are checked to 1e-9 m and
NUTS needs accurate gradients, neither of which float32 delivers. Nothing switches
it on by being imported: :func:`enable_float64` does (``granular_hammer.precision``),
and the command line and the entry points that fit or simulate (``infer``,
``simulate_dataset``, ...) call it; the physics functions refuse float32
(``Float64Required``). The top-level package itself imports nothing heavy, so that
reading data stays fast.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_PUBLIC = {
    "GRAVITY": "granular_hammer.physics",
    "Experiment": "granular_hammer.physics",
    "ImpactSeries": "granular_hammer.physics",
    "Float64Required": "granular_hammer.precision",
    "ImpactorCannotStopError": "granular_hammer.physics",
    "LAWS": "granular_hammer.physics",
    "Prefactors": "granular_hammer.physics",
    "SolverOptions": "granular_hammer.physics",
    "campaign_series": "granular_hammer.physics",
    "clear_caches": "granular_hammer.caches",
    "closed_form_rest_depth": "granular_hammer.physics",
    "closed_form_series": "granular_hammer.physics",
    "enable_float64": "granular_hammer.precision",
    "impact_series": "granular_hammer.physics",
    "law_index": "granular_hammer.physics",
    "rest_depth": "granular_hammer.physics",
    "stack_experiments": "granular_hammer.physics",
    "time_domain_rest_depth": "granular_hammer.physics",
}

__all__ = sorted(_PUBLIC)


_SUBPACKAGES = {"analysis", "caches", "choices", "cli", "data", "dem", "devices", "inference",
                "paper", "physics", "precision", "units", "viz"}


def __getattr__(name):
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    if name in _SUBPACKAGES:
        return importlib.import_module(f"granular_hammer.{name}")
    raise AttributeError(f"module 'granular_hammer' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_PUBLIC))
