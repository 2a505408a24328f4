"""The paper's phenomenological analysis, with least-squares uncertainties.

Independent of the ODE model, as in the paper: each series is fitted with the
master curve ``(z_N - z_0)/z_c = (N/N_c) / (1 + N/N_c)^(2/3)`` (crossover depth
``z_c``, crossover impact number ``N_c``), and with its confined generalisation
``(N/N_c)^(alpha + 2/3) / (1 + N/N_c)^(2/3)`` (large-N exponent ``alpha``). The
scaling laws ``z_c/d = A v_i/sqrt(g d)`` and ``N_c = B rho v_i d^(5/2)/(m sqrt(g))``
over the unbounded experiments then give ``A`` and ``B``, and through
``A = sqrt(3 K_v/K_z)``, ``B = 2 sqrt(3) sqrt(K_v^3/K_z)`` the model's prefactors.

Uncertainties are least-squares ones: the covariance of the fitted parameters
scaled by the residual variance (``scipy.optimize.curve_fit`` with
``absolute_sigma=False``). They assume independent residuals; a series whose
increments scatter accumulates correlated errors, so these sd are a lower bound
on the real uncertainty. The Bayesian model (:mod:`granular_hammer.inference.fit`)
is the honest alternative; the report shows both.

Numerics here are NumPy/SciPy (float64): nothing here is differentiated.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy.optimize import OptimizeWarning, curve_fit

from granular_hammer.data.schema import Dataset
from granular_hammer.paper import CONFINED_ABOVE, GRAVITY, prefactors_from_amplitudes

UNBOUNDED_EXPONENT = 1.0 / 3.0
"""alpha of the unbounded master curve (``z_N ~ N^(1/3)`` at large N)."""

def master_curve(impact, crossover_depth, crossover_impacts, alpha=UNBOUNDED_EXPONENT):
    """``z_N - z_0`` [m] of the master curve (``alpha = 1/3``) or its confined form."""
    x = np.asarray(impact, dtype=float) / crossover_impacts
    return crossover_depth * x ** (alpha + 2.0 / 3.0) / (1.0 + x) ** (2.0 / 3.0)


class SeriesFit(NamedTuple):
    """Least-squares fit of one series.

    Attributes:
        crossover_depth: z_c [m] and its sd.
        crossover_impacts: N_c [-] and its sd.
        alpha: large-N exponent and its sd (``1/3`` and 0 when held fixed).
        residual_sd: rms residual [m].
        n_points: number of depths used.
    """

    crossover_depth: float
    crossover_depth_sd: float
    crossover_impacts: float
    crossover_impacts_sd: float
    alpha: float
    alpha_sd: float
    residual_sd: float
    n_points: int


def fit_series(impact, depth, initial_depth, free_alpha: bool = False) -> SeriesFit:
    """Fit ``z_c``, ``N_c`` (and ``alpha`` if ``free_alpha``) to one measured series.

    The fit is in ``log z_c``, ``log N_c`` (positive by construction); the sd of
    z_c and N_c are propagated to first order. Raises ``ValueError`` when the
    series has fewer points than parameters plus one, or the fit fails.
    """
    impact = np.asarray(impact, dtype=float)
    rise = np.asarray(depth, dtype=float) - float(initial_depth)
    n_params = 3 if free_alpha else 2
    if impact.size < n_params + 1:
        raise ValueError(f"a series needs at least {n_params + 1} depths to fit, got {impact.size}")

    def model(n, log_zc, log_nc, alpha=UNBOUNDED_EXPONENT):
        return master_curve(n, np.exp(log_zc), np.exp(log_nc), alpha)

    # Start: N_c of a few blows, z_c from the last depth on the master curve.
    start_nc = 3.0
    last = master_curve(impact[-1], 1.0, start_nc)
    start = [math.log(max(rise[-1], 1e-6) / last), math.log(start_nc)]
    if free_alpha:
        start.append(UNBOUNDED_EXPONENT)
    bounds = ([-20.0, -10.0, -0.5][:n_params], [5.0, 12.0, 2.0][:n_params])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OptimizeWarning)
        try:
            values, covariance = curve_fit(model, impact, rise, p0=start, bounds=bounds,
                                           absolute_sigma=False, max_nfev=10_000)
        except RuntimeError as err:
            raise ValueError(f"master-curve fit did not converge: {err}") from err
    sd = np.sqrt(np.clip(np.diag(covariance), 0.0, np.inf))
    residual = rise - model(impact, *values)
    z_c, n_c = math.exp(values[0]), math.exp(values[1])
    return SeriesFit(
        crossover_depth=z_c, crossover_depth_sd=z_c * sd[0],
        crossover_impacts=n_c, crossover_impacts_sd=n_c * sd[1],
        alpha=float(values[2]) if free_alpha else UNBOUNDED_EXPONENT,
        alpha_sd=float(sd[2]) if free_alpha else 0.0,
        residual_sd=float(np.sqrt(np.mean(residual**2))), n_points=int(impact.size))


def scaling_variables(dataset: Dataset) -> pd.DataFrame:
    """Per experiment: d/D, v_i, ``v_i/sqrt(g d)`` (z_c/d axis) and
    ``rho v_i d^(5/2)/(m sqrt g)`` (N_c axis), from
    :class:`~granular_hammer.physics.parameters.Experiment`."""
    e = dataset.experiment_batch()
    d, v_i = np.asarray(e.impactor_diameter), np.asarray(e.impact_velocity)
    m, rho = np.asarray(e.total_mass), np.asarray(e.bulk_density)
    return pd.DataFrame({
        "experiment_id": dataset.experiment_ids,
        "d_over_D": dataset.confinement(),
        "impact_velocity_m_s": v_i,
        "froude": v_i / np.sqrt(GRAVITY * d),
        "crossover_scale": rho * v_i * d**2.5 / (m * math.sqrt(GRAVITY)),
        "impactor_diameter_m": d,
    })


def fit_dataset(dataset: Dataset) -> pd.DataFrame:
    """``phenomenology.csv``: one row per experiment.

    Columns: ``experiment_id``, ``z_c_m``, ``N_c``, ``alpha`` and their ``_sd``
    (z_c, N_c from the master curve with alpha = 1/3, as the paper's Fig. 3;
    alpha from the fit with alpha free, Fig. 4), the scaling variables, ``d_over_D``,
    ``n_impacts`` and the rms residuals [m]. A series that cannot be fitted gets NaN
    and a reason in ``note``.
    """
    table = scaling_variables(dataset)
    z0 = dict(zip(dataset.experiments["experiment_id"],
                  dataset.experiments["initial_depth_m"].to_numpy(float), strict=True))
    rows = []
    for exp_id in table["experiment_id"]:
        series = dataset.impacts[dataset.impacts["experiment_id"] == exp_id]
        impact = series["impact"].to_numpy(float)
        depth = series["depth_m"].to_numpy(float)
        row = {"experiment_id": exp_id, "n_impacts": int(impact.size), "note": ""}
        try:
            fixed = fit_series(impact, depth, z0[exp_id], free_alpha=False)
            free = fit_series(impact, depth, z0[exp_id], free_alpha=True)
        except ValueError as err:
            row.update(z_c_m=np.nan, z_c_m_sd=np.nan, N_c=np.nan, N_c_sd=np.nan,
                       alpha=np.nan, alpha_sd=np.nan, residual_m=np.nan,
                       residual_alpha_m=np.nan, note=str(err))
        else:
            row.update(z_c_m=fixed.crossover_depth, z_c_m_sd=fixed.crossover_depth_sd,
                       N_c=fixed.crossover_impacts, N_c_sd=fixed.crossover_impacts_sd,
                       alpha=free.alpha, alpha_sd=free.alpha_sd, residual_m=fixed.residual_sd,
                       residual_alpha_m=free.residual_sd)
        rows.append(row)
    fits = pd.DataFrame(rows)
    columns = ["experiment_id", "z_c_m", "z_c_m_sd", "N_c", "N_c_sd", "alpha", "alpha_sd"]
    merged = fits[columns + ["n_impacts", "residual_m", "residual_alpha_m", "note"]].merge(
        table, on="experiment_id")
    return merged[columns + [c for c in merged.columns if c not in columns]]


class ScalingFit(NamedTuple):
    """``y = slope x`` through the origin, with its sd (least squares, scatter-scaled).

    Attributes:
        slope, slope_sd: the prefactor (A or B) and its sd.
        n_points: experiments used.
    """

    slope: float
    slope_sd: float
    n_points: int


def fit_through_origin(x, y, y_sd=None) -> ScalingFit:
    """Weighted least squares of ``y = slope x``; the sd is scaled by the scatter.

    Weights are ``1/y_sd^2`` when given (per-point uncertainties), otherwise equal.
    The slope's sd is the larger of the weight-based one and the one implied by the
    actual scatter of the points about the line (reduced chi-square above one
    inflates it), so dispersion between preparations is not hidden.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    keep = np.isfinite(x) & np.isfinite(y)
    if y_sd is not None:
        y_sd = np.asarray(y_sd, float)
        keep &= np.isfinite(y_sd) & (y_sd > 0)
    x, y = x[keep], y[keep]
    if x.size < 2:
        raise ValueError(f"a scaling fit needs at least 2 experiments, got {x.size}")
    w = np.ones_like(x) if y_sd is None else 1.0 / y_sd[keep] ** 2
    slope = float(np.sum(w * x * y) / np.sum(w * x * x))
    chi2 = float(np.sum(w * (y - slope * x) ** 2)) / (x.size - 1)
    variance = 1.0 / float(np.sum(w * x * x))
    if y_sd is None:
        variance *= chi2
    else:
        variance *= max(chi2, 1.0)
    return ScalingFit(slope, math.sqrt(variance), int(x.size))


class ScalingPrefactors(NamedTuple):
    """A, B and the model prefactors they imply, with first-order sd.

    ``ratio = K_v/K_z = A^2/3``; ``root = sqrt(K_v^3/K_z) = B/(2 sqrt 3)``;
    ``K_v = root/ratio^(1/2)`` ... solved exactly: ``K_v = B/(2 A)``,
    ``K_z = 3 K_v / A^2``.
    """

    A: ScalingFit
    B: ScalingFit
    ratio: float
    ratio_sd: float
    root: float
    root_sd: float
    inertial: float
    inertial_sd: float
    friction: float
    friction_sd: float


def scaling_prefactors(table: pd.DataFrame,
                       threshold: float = CONFINED_ABOVE) -> ScalingPrefactors:
    """A from ``z_c/d`` vs ``v_i/sqrt(g d)`` and B from ``N_c`` vs ``rho v_i d^(5/2)/(m sqrt g)``.

    Uses the experiments with ``d/D < threshold`` (the unbounded law). The sd of
    K_v = B/(2A) and K_z = 3 K_v/A^2 treat A and B as independent.
    """
    unbounded = table[table["d_over_D"] < threshold]
    a_fit = fit_through_origin(unbounded["froude"],
                               unbounded["z_c_m"] / unbounded["impactor_diameter_m"],
                               unbounded["z_c_m_sd"] / unbounded["impactor_diameter_m"])
    b_fit = fit_through_origin(unbounded["crossover_scale"], unbounded["N_c"],
                               unbounded["N_c_sd"])
    a, sa, b, sb = a_fit.slope, a_fit.slope_sd, b_fit.slope, b_fit.slope_sd
    ratio, ratio_sd = a**2 / 3.0, 2.0 * a * sa / 3.0
    root, root_sd = b / (2.0 * math.sqrt(3.0)), sb / (2.0 * math.sqrt(3.0))
    kv, kz = prefactors_from_amplitudes(a, b)
    kv_sd = kv * math.hypot(sb / b, sa / a)
    kz_sd = kz * math.hypot(sb / b, 3.0 * sa / a)
    return ScalingPrefactors(a_fit, b_fit, ratio, ratio_sd, root, root_sd, kv, kv_sd, kz, kz_sd)


__all__ = ["ScalingFit", "ScalingPrefactors", "SeriesFit", "UNBOUNDED_EXPONENT", "fit_dataset",
           "fit_series", "fit_through_origin", "master_curve", "scaling_prefactors",
           "scaling_variables"]
