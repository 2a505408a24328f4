"""The Laplace start: the posterior mode (BFGS, then Newton to a stated decrement)
and the inverse Hessian there, in which NUTS is whitened.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from granular_hammer.inference import sites
from granular_hammer.inference.model import Priors
from granular_hammer.inference.potential import Potential, potential
from granular_hammer.inference.problem import Problem
from granular_hammer.inference.settings import InferenceSettings, model_of


class LaplaceStart(NamedTuple):
    """Posterior mode in the unconstrained space and the inverse Hessian there."""

    x: np.ndarray
    covariance: np.ndarray
    converged: bool


def laplace_start(problem: Problem, settings: InferenceSettings,
                  priors: Priors = Priors(), separate: dict | None = None) -> LaplaceStart:
    """Posterior mode (:func:`mode_and_hessian`, unconstrained space) and the inverse
    Hessian there: NUTS samples in coordinates whitened by it.

    With ``separate`` (the no-pooling fit's unconstrained values, see
    :func:`no_pooling`) the search starts at the point that fit gives
    (:func:`start_from_separate`), and from the prior's bulk only if that does not
    converge; without, from the prior's bulk. The prior's bulk alone was not safe: on
    clean data it once ended at a wrong point where the chains never moved (the
    docs' design notes). Of the points tried the first converged one is kept, else
    the lowest.

    Directions of non-positive or tiny curvature (a hierarchical funnel near
    tau -> 0) get unit variance, the prior's scale, so the matrix is always positive
    definite. Compiled once per model and data shape.
    """
    pot = potential(model_of(settings, priors, problem), problem)
    starts = [] if separate is None else [start_from_separate(pot, problem, separate)]
    starts.append(None)
    tried = []
    for start in starts:
        x, hessian, converged = mode_and_hessian(pot, problem, start)
        value = float(pot.value_and_grad(problem, x)[0])  # compiled; energy runs eagerly
        tried.append((converged, value if np.isfinite(value) else math.inf, x, hessian))
        if converged:
            break
    converged, _, x, hessian = min(tried, key=lambda t: (not t[0], t[1]))
    eigenvalues, vectors = np.linalg.eigh(hessian)
    covariance = (vectors / np.maximum(eigenvalues, 1.0)) @ vectors.T
    return LaplaceStart(x, covariance, converged)


def start_from_separate(pot: Potential, problem: Problem, separate: dict):
    """A start for the hierarchy from the no-pooling fit's values ``separate``
    (unconstrained): its noise, scatter, lambda and the other shared sites as they
    are, the population log K at the mean of the series' own (per law where the
    Janssen-law experiments have their own population; the whitened ``eta_K`` at 0,
    the series' pooled mean), each experiment at its
    own (the data-centred ``eps_K`` at 0, the conditional posterior's centre for a
    series that its normal approximation describes; classic: its log K_z, eps_K_v
    0); the spreads at the prior's bulk."""
    values = pot.layout.unravel(pot.start(problem))  # NumPy: nothing compiled op by op
    for name, value in separate.items():
        if name in values and np.shape(values[name]) == np.shape(value):
            values[name] = np.asarray(value, dtype=float)
    own_v = np.asarray(separate[sites.LOG_K_V_EXPERIMENT])
    own_z = np.asarray(separate[sites.LOG_K_Z_EXPERIMENT])
    if sites.ETA_K in values:  # the population means whitened: at the series' pooled mean
        values[sites.ETA_K] = np.zeros_like(values[sites.ETA_K])
    else:
        values[sites.LOG_K_V] = np.mean(own_v)
        values[sites.LOG_K_Z] = np.mean(own_z)
    if sites.LOG_K_Z_JANSSEN in values:  # per-law: each population at its own series' mean
        confined = np.asarray(problem.confined)
        values[sites.LOG_K_Z] = np.mean(own_z[~confined])
        values[sites.LOG_K_Z_JANSSEN] = np.mean(own_z[confined])
    if sites.EPS_K in values:
        values[sites.EPS_K] = np.zeros_like(values[sites.EPS_K])
    if sites.EPS_K_V in values:
        values[sites.EPS_K_V] = np.zeros_like(values[sites.EPS_K_V])
    return pot.layout.ravel(values)  # the sites of the start, nothing added: its layout


NEWTON_DECREMENT = 1e-6
"""The mode search has converged when half the Newton decrement ``g^T H^-1 g / 2`` (the
potential's predicted drop to the mode, in nats) is below this, at a positive-definite
Hessian: a statement about the point, not an optimiser's stopping flag."""


def finite_difference_hessian(grad, x, step: float = 1e-5):
    """Central differences of the exact gradient, symmetrised. The points are made in
    NumPy (in JAX each sum and row was a small compiled program of its own)."""
    x = np.asarray(x, dtype=float)
    eye = np.eye(x.size)
    hessian = np.stack([(np.asarray(grad(x + step * e)) - np.asarray(grad(x - step * e)))
                        / (2 * step) for e in eye])
    return 0.5 * (hessian + hessian.T)


def saddle_free(hessian, floor: float = 1.0, power: float = 1.0):
    """``|H|^power`` (eigenvalues by absolute value, at least ``floor``): positive
    definite, the curvature's scale in every direction, and the right sign where H
    has none; ``power=-1`` gives its inverse (exactly symmetric)."""
    eigenvalues, vectors = np.linalg.eigh(hessian)
    product = (vectors * np.maximum(np.abs(eigenvalues), floor) ** power) @ vectors.T
    # A + A.T is symmetric to the bit; the two products V S V^T and (V S V^T)^T
    # computed apart are not (BLAS sums them in other orders), and SciPy's BFGS
    # refuses a hess_inv0 that is not exactly symmetric (scipy.linalg.issymmetric).
    return 0.5 * (product + product.T)


def mode_and_hessian(pot: Potential, problem: Problem, start=None, newton_steps: int = 30):
    """The posterior mode from ``start`` (default ``pot.start(problem)``, the prior's
    bulk) and the Hessian there (central
    differences of the exact gradient): ``(x, hessian, converged)``.

    BFGS, its inverse Hessian started from the saddle-free curvature at the start
    (from the identity it left for a far basin on clean data), then Newton steps with
    the finite-difference Hessian and a backtracking line search until the Newton
    decrement says the mode is reached (:data:`NEWTON_DECREMENT`). L-BFGS-B, used
    before, reported success after 4 iterations at a gradient of 1e3 on 12 clean
    series x 100 blows, and the centres and precisions built on that point were
    wrong (7 of 12 series without a positive-definite block)."""
    from scipy.optimize import minimize

    def grad(x):
        return pot.value_and_grad(problem, x)[1]

    def objective(x):  # NumPy in and out: the compiled program takes it as it is
        value, gradient = pot.value_and_grad(problem, np.asarray(x, dtype=float))
        return float(value), np.asarray(gradient, dtype=float)

    x = np.asarray(pot.start(problem) if start is None else start, dtype=float)
    value, gradient = objective(x)
    if not np.isfinite(value):
        return x, finite_difference_hessian(grad, x), False
    inverse = saddle_free(finite_difference_hessian(grad, x), power=-1.0)
    result = minimize(objective, x, jac=True, method="BFGS",
                      options={"maxiter": 1000, "gtol": 1e-8,
                               "hess_inv0": inverse})
    if np.isfinite(result.fun) and result.fun <= value:
        x, (value, gradient) = result.x, objective(result.x)
    converged = False
    for _ in range(newton_steps):
        hessian = finite_difference_hessian(grad, x)
        eigenvalues = np.linalg.eigvalsh(hessian)
        definite = bool(np.all(eigenvalues > 0))
        direction = np.linalg.solve(hessian if definite else saddle_free(hessian), gradient)
        decrement = float(gradient @ direction)
        if definite and 0.5 * decrement < NEWTON_DECREMENT:
            converged = True
            break
        step = 1.0
        while step > 1e-10:  # backtracking (Armijo) along the Newton direction
            trial = x - step * direction
            trial_value, trial_gradient = objective(trial)
            if np.isfinite(trial_value) and trial_value <= value - 1e-4 * step * decrement:
                break
            step *= 0.5
        else:
            break  # no descent along the direction: not converged
        x, value, gradient = trial, trial_value, trial_gradient
    else:
        hessian = finite_difference_hessian(grad, x)
    return np.asarray(x, dtype=float), hessian, converged


__all__ = ["NEWTON_DECREMENT", "LaplaceStart", "finite_difference_hessian", "laplace_start",
           "mode_and_hessian", "saddle_free", "start_from_separate"]
