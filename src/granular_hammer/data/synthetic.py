"""Synthetic data sets from the model: deterministic depths plus realistic noise.

Noise sources, each optional: independent photo measurement error (Gaussian,
``noise_m``), impact-to-impact scatter (each blow's increment multiplied by a
log-normal factor of log-sd ``increment_scatter``; it accumulates along a
series) and missed photos (``missing_fraction`` of the measurements dropped).

The factor's convention is the model's (:mod:`granular_hammer.inference.kalman`):
``exp(s eta)``, ``eta ~ N(0, 1)``, whose median is one and mean ``exp(s^2 / 2)``;
``scatter_convention="mean-one"`` divides it by ``exp(s^2 / 2)`` (data that another
simulator, or a physical process, may make) to show what the difference does to a
fit (``benchmarks/scatter_convention.py``; the docs' model page).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from granular_hammer.data.schema import Dataset, experiment_fields, validate_impacts
from granular_hammer.precision import enable_float64

SCATTER_CONVENTIONS = ("median-one", "mean-one")
"""The increment factor's median is one (the model's), or its mean."""


def _per_experiment(value, n, name):
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have one value per experiment")
    return arr


def simulate_dataset(experiments: pd.DataFrame, inertial, friction, janssen_length=None,
                     n_impacts=125, noise_m: float = 0.0, increment_scatter: float = 0.0,
                     missing_fraction: float = 0.0, seed: int = 0, solver: str = "diffrax",
                     options=None, source: str = "<simulated>", include_weight: bool = False,
                     law: str = "lateral", law_parameters=None,
                     scatter_convention: str = "median-one") -> Dataset:
    """Simulate measured series for a validated experiment table.

    Args:
        experiments: validated table (see :mod:`granular_hammer.data.schema`).
        inertial, friction: K_v, K_z, scalars or one per experiment.
        janssen_length: lambda [m]: None for the open-bed law (``law``) everywhere, a
            scalar for the Janssen-like law everywhere, or one per experiment with NaN
            meaning the open-bed law for that experiment.
        n_impacts: blows per experiment (scalar or one per experiment).
        noise_m: sd of the photo measurement error [m]; 0 gives the model exactly.
        increment_scatter: log-sd of the multiplicative scatter of each increment.
        scatter_convention: ``"median-one"`` (the model's: the factor ``exp(s eta)``
            has median one, mean ``exp(s^2 / 2)``) or ``"mean-one"`` (the same factor
            divided by ``exp(s^2 / 2)``: not the model's).
        missing_fraction: probability that a photo is missing (never the last one).
        seed: seed of numpy's random generator.
        solver, options: one-blow solver (``"diffrax"`` or ``"closed_form"``) and its
            :class:`~granular_hammer.physics.ode.SolverOptions`.
        include_weight: add the weight ``m g`` of impactor and hammer.
        law: friction law of the experiments without a Janssen length (``lateral``,
            ``lateral+tip``, ``power``, ``lateral+hardening``, ``power+hardening``, or
            a registered one: :data:`granular_hammer.law_table.LAWS`).
        law_parameters: the law parameters by name, scalars or one per experiment
            (``{"n": 1.6}`` for the power law; ``K_p`` of the tip pressure ``K_p rho g
            d^2 z`` acts under any law, the others only under a law that owns them);
            absent ones are at their neutral values.

    Returns:
        :class:`Dataset` with the experiment table and the simulated impacts.

    Raises:
        ImpactorCannotStopError: an experiment whose impactor would never stop.
    """
    enable_float64()  # the package computes in float64 (granular_hammer.precision)
    from granular_hammer.physics.laws import JANSSEN, has_closed_form, law_index, law_named
    from granular_hammer.physics.ode import SolverOptions, campaign_series
    from granular_hammer.physics.parameters import (
        Experiment,
        ImpactorCannotStopError,
        Prefactors,
    )

    n_exp = len(experiments)
    rng = np.random.default_rng(seed)
    counts = _per_experiment(n_impacts, n_exp, "n_impacts").astype(int)
    if np.any(counts < 1):
        raise ValueError("n_impacts must be >= 1")
    n_max = int(counts.max())
    if janssen_length is None:
        lam = np.full(n_exp, np.nan)
    else:
        lam = _per_experiment(janssen_length, n_exp, "janssen_length")
    confined = np.isfinite(lam)
    open_law = law
    law = np.where(confined, JANSSEN.index, law_index(law))
    prefactors = Prefactors(
        inertial=_per_experiment(inertial, n_exp, "inertial"),
        friction=_per_experiment(friction, n_exp, "friction"),
        janssen_length=np.where(confined, lam, np.inf),
        law_parameters={name: _per_experiment(value, n_exp, name)
                        for name, value in (law_parameters or {}).items()},
    )
    if solver == "closed_form" and not bool(np.all(np.asarray(has_closed_form(law)))):
        raise ValueError(f"the {law_named(open_law).name} law has no closed form: simulate "
                         "it with the diffrax or quadrature solver")
    if scatter_convention not in SCATTER_CONVENTIONS:
        raise ValueError(f"scatter_convention must be one of {SCATTER_CONVENTIONS}, got "
                         f"{scatter_convention!r}")
    factors = np.exp(increment_scatter * rng.standard_normal((n_exp, n_max)))
    if scatter_convention == "mean-one":
        factors /= np.exp(0.5 * increment_scatter**2)
    series = campaign_series(Experiment(**experiment_fields(experiments)), prefactors, n_max,
                             law, SolverOptions() if options is None else options,
                             method=solver, increment_factors=factors,
                             include_weight=include_weight)
    rest = np.asarray(series.came_to_rest)
    solved = np.asarray(series.solver_succeeded).all(axis=1)
    ids = list(experiments["experiment_id"])
    if not rest.all():
        bad = [ids[i] for i in np.flatnonzero(~rest)]
        raise ImpactorCannotStopError(
            f"the impactor never comes to rest in experiment(s) {bad}: resistance at rest "
            "does not exceed the weight, or K_z = 0")
    if not solved.all():
        bad = [ids[i] for i in np.flatnonzero(~solved)]
        raise RuntimeError(f"a one-blow solve failed in experiment(s) {bad}: the ODE "
                           "solver's step budget, or the closed form's precision at very "
                           "weak drag (use the quadrature solver)")
    depth = np.asarray(series.depth) + noise_m * rng.standard_normal((n_exp, n_max))
    keep = np.arange(1, n_max + 1)[None, :] <= counts[:, None]
    if missing_fraction > 0:
        dropped = rng.random((n_exp, n_max)) < missing_fraction
        last = np.zeros_like(keep)
        last[np.arange(n_exp), counts - 1] = True
        keep &= ~dropped | last
    rows, cols = np.nonzero(keep)
    impacts = pd.DataFrame({
        "experiment_id": [ids[r] for r in rows],
        "impact": (cols + 1).astype(int),
        "depth_m": depth[rows, cols],
    })
    impacts = validate_impacts(impacts, source, experiments)
    return Dataset(experiments.reset_index(drop=True), impacts.reset_index(drop=True), source)


__all__ = ["SCATTER_CONVENTIONS", "simulate_dataset"]
