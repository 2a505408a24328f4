"""The hierarchy's parameterisation: the no-pooling fit that gives the centring
constants of the data-centred form, and the choice between it and the classic form.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from granular_hammer.inference import sites
from granular_hammer.inference.mode import mode_and_hessian
from granular_hammer.inference.model import Priors, bound_model
from granular_hammer.inference.potential import potential
from granular_hammer.inference.problem import Problem
from granular_hammer.inference.settings import InferenceSettings, solver_for


def series_centres(problem: Problem, settings: InferenceSettings,
                   priors: Priors = Priors()) -> Problem:
    """``problem`` with the centring constants of the hierarchy (see :func:`no_pooling`)."""
    return no_pooling(problem, settings, priors)[0]


def no_pooling(problem: Problem, settings: InferenceSettings,
                priors: Priors = Priors()) -> tuple[Problem, dict]:
    """``problem`` with the centring constants of the hierarchy: where each series on
    its own (no pooling, the population priors) puts log (K_v, K_z), and the
    precision of its likelihood alone there (the 2 x 2 curvature block of that
    experiment, less the prior's). They are constants of a change of variables
    (:func:`~granular_hammer.inference.model._data_centred`): the posterior is the
    same whatever they are, only the sampler's geometry depends on them. An
    experiment whose block is not positive definite, or a no-pooling fit that fails,
    gets zero precision (the plain non-centred form). With confined experiments and
    one Janssen ratio, also how each centre moves with log lambda/D (``centre_slope``,
    :func:`~granular_hammer.inference.model._centring`). Also returns the fit's
    unconstrained values (the hierarchy's mode search starts from them)."""
    n_exp = problem.depth.shape[0]
    plain = replace(problem, centre=None, centre_precision=None, centre_slope=None,
                    centre_log_ratio=None)
    model = bound_model(priors, "none", settings.lambda_mode,
                        solver_for(settings, plain), settings.noise, True,
                        settings.include_weight)
    pot = potential(model, plain)
    x, hessian, converged = mode_and_hessian(pot, plain)
    values = pot.layout.unravel(x)
    index = pot.layout.unravel(np.arange(x.size, dtype=float))
    rows = np.stack([np.asarray(index[sites.LOG_K_V_EXPERIMENT], dtype=int),
                     np.asarray(index[sites.LOG_K_Z_EXPERIMENT], dtype=int)], axis=1)
    hessian = np.asarray(hessian)
    block = hessian[rows[:, :, None], rows[:, None, :]]  # (n_exp, 2, 2), prior included
    precision = block
    precision = precision - np.diag([1.0 / priors.log_inertial[1] ** 2,
                                     1.0 / priors.log_friction[1] ** 2])
    centre = np.stack([np.asarray(values[sites.LOG_K_V_EXPERIMENT]),
                       np.asarray(values[sites.LOG_K_Z_EXPERIMENT])], axis=1)
    ok = np.full(n_exp, converged) & np.all(np.isfinite(precision), axis=(1, 2))
    ok &= np.all(np.linalg.eigvalsh(np.where(ok[:, None, None], precision, 1.0)) > 0, axis=1)
    precision = np.where(ok[:, None, None], precision, 0.0)
    centre = np.where(ok[:, None], centre, 0.0)
    slope = log_ratio = None
    if sites.LAMBDA_OVER_D in index and np.all(ok):
        # the conditional mode of each series' (log K_v, log K_z) given log lambda/D in
        # the no-pooling posterior: -H_ee^-1 H_e,lambda, so that the centres follow the
        # ratio (zero for an open bed: lambda does not enter its likelihood)
        column = int(np.asarray(index[sites.LAMBDA_OVER_D]))
        cross = hessian[rows, column]  # (n_exp, 2)
        slope = -np.linalg.solve(block, cross[..., None])[..., 0]
        log_ratio = np.asarray(x)[column]
        if not np.all(np.isfinite(slope)):
            slope = log_ratio = None
    return replace(problem, centre=centre, centre_precision=precision, centre_slope=slope,
                   centre_log_ratio=log_ratio), values


def choose_parameterisation(centred: Problem, hierarchy: str = "auto",
                            groups: np.ndarray | None = None) -> tuple[str, str]:
    """Which parameterisation of the hierarchy to sample, and why (one line).

    ``auto``: the data-centred one wherever every series' no-pooling fit converged to
    a positive-definite block (its centring constants are then meaningful), the
    classic one (K_z centred, K_v non-centred) otherwise: the data-centred form takes
    half the leapfrog steps on the regimes measured, and the classic one's funnel
    reaches the tree-depth limit on clean data (the docs' design notes). The
    line gives the no-pooling spread of log K_z beyond the series' own errors (the
    method of moments) against a series' own sd: how much the preparations differ
    (around each group's mean where ``groups`` labels the populations: the per-law K_z).
    """
    if hierarchy == "data-centred":
        return "data-centred", "requested"
    if hierarchy == "classic":
        return "classic", "requested"
    precision = np.asarray(centred.centre_precision)
    usable = np.any(precision != 0, axis=(1, 2))
    if not np.all(usable):
        return "classic", (f"the no-pooling fit gave no usable estimate for {int(np.sum(~usable))}"
                           f" of {usable.size} series")
    covariance = np.linalg.inv(precision)
    own = float(np.mean(covariance[:, 1, 1]))
    labels = np.zeros(usable.size, int) if groups is None else np.asarray(groups, int)
    log_kz = np.asarray(centred.centre[:, 1])
    residual = log_kz - np.array([log_kz[labels == g].mean() for g in labels])
    dof = usable.size - np.unique(labels).size
    between = float(np.sum(residual**2) / dof) if dof > 0 else 0.0
    spread = math.sqrt(max(between - own, 0.0))
    return "data-centred", (f"every series' no-pooling fit converged; log K_z spread beyond "
                            f"their own error {spread:.3g} against a per-series sd of "
                            f"{math.sqrt(own):.3g}")


__all__ = ["choose_parameterisation", "no_pooling", "series_centres"]
