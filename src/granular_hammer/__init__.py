"""granular-hammer: penetration of a cylinder into sand by successive hammer blows.

Importing the package switches JAX to float64 (``jax_enable_x64``): the
closed-form oracles are checked to 1e-9 m and NUTS needs accurate gradients,
neither of which float32 delivers.
"""

import jax

jax.config.update("jax_enable_x64", True)

from granular_hammer.closed_form import closed_form_rest_depth, closed_form_series  # noqa: E402
from granular_hammer.model import (  # noqa: E402
    ImpactSeries,
    SolverOptions,
    campaign_series,
    impact_series,
    rest_depth,
    time_domain_rest_depth,
)
from granular_hammer.params import (  # noqa: E402
    GRAVITY,
    Experiment,
    ImpactorCannotStopError,
    Prefactors,
    stack_experiments,
)

__version__ = "0.1.0"

__all__ = [
    "GRAVITY",
    "Experiment",
    "ImpactSeries",
    "ImpactorCannotStopError",
    "Prefactors",
    "SolverOptions",
    "campaign_series",
    "closed_form_rest_depth",
    "closed_form_series",
    "impact_series",
    "rest_depth",
    "stack_experiments",
    "time_domain_rest_depth",
]
