"""The physics: pure JAX functions of arrays (no pandas, no numpyro, no files).

* :mod:`~granular_hammer.physics.parameters`: the set-up (:class:`Experiment`) and
  the prefactors (:class:`Prefactors`).
* :mod:`~granular_hammer.physics.laws`: the table of quasi-static friction laws and
  the force laws built on it.
* :mod:`~granular_hammer.physics.impacts`: the impact chain (``lax.scan`` over
  blows, ``vmap`` over experiments) shared by every one-blow solver.
* :mod:`~granular_hammer.physics.closed_form`: the exact one-blow solution (oracle,
  fast path, slope for the Kalman filter).
* :mod:`~granular_hammer.physics.ode`: the diffrax integrator of one blow.
* :mod:`~granular_hammer.physics.solvers`: :class:`UnrolledERK`.
* :mod:`~granular_hammer.physics.sharding`: a campaign spread over devices.

Everything here computes in float64 and refuses float32
(:func:`granular_hammer.enable_float64`; importing does not switch it).
"""

from granular_hammer.physics.closed_form import (
    closed_form_campaign,
    closed_form_rest_depth,
    closed_form_series,
)
from granular_hammer.physics.impacts import ImpactSeries
from granular_hammer.physics.laws import LAWS, law_index
from granular_hammer.physics.ode import (
    SolverOptions,
    campaign_series,
    impact_series,
    rest_depth,
    time_domain_rest_depth,
)
from granular_hammer.physics.parameters import (
    GRAVITY,
    Experiment,
    ImpactorCannotStopError,
    Prefactors,
    stack_experiments,
)

__all__ = [
    "GRAVITY", "LAWS", "Experiment", "ImpactSeries", "ImpactorCannotStopError", "Prefactors",
    "SolverOptions", "campaign_series", "closed_form_campaign", "closed_form_rest_depth",
    "closed_form_series", "impact_series", "law_index", "rest_depth", "stack_experiments",
    "time_domain_rest_depth",
]
