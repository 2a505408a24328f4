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


RESISTANCE_WINDOWS = 3
"""Each series is cut into this many equal spans of blows for :func:`resistance_per_blow`."""


def resistance_per_blow(dataset: Dataset, windows: int = RESISTANCE_WINDOWS,
                        short: str = "skip") -> pd.DataFrame:
    """The granular resistance each series met, read from its depths by energy
    balance alone: no model, no fit.

    Every blow gives the impactor the energy ``E = m_i^2 g h / m``, all of it spent
    along the advance against drag and friction (the weight's work ``m g dz`` is
    left out: a few per cent of it at most). Over a span of blows ``N_a -> N_b`` the
    mean resistance is ``F = (N_b - N_a) E / (z_b - z_a)``, and the friction
    prefactor that the paper's lateral law ``F = K_z rho g d z^2`` would need to
    absorb that energy is

        ``K_z,eff = 3 (N_b - N_a) E / (rho g d (z_b^3 - z_a^3))``,

    exact for that law when drag takes no share. Drag's share of a blow's energy is
    about ``dz / L0`` (``L0 = m / (K_v rho d^2)``, centimetres), so ``K_z,eff`` is an
    upper bound on K_z early in a series and tends to it where each advance is much
    shorter than L0. Under the paper's unbounded law ``K_z,eff`` therefore levels
    off and the local exponent ``n = d ln F / d ln z`` between two spans tends to 2;
    under its confined law ``F ~ exp(z / lambda)`` the exponent grows as
    ``z / lambda``. A resistance that grows faster than the law allows is what the
    model can only absorb as increment scatter.

    Returns one row per experiment and span: ``experiment_id``, ``first``/``last``
    blow of the span (measured blows nearest the span's ends; 0 is the start at z0),
    ``depth_from_m``, ``depth_to_m``, ``depth_m`` (where the span's force is placed:
    the depth at which ``z^2`` equals its mean over the span, so that the lateral law's
    exponent comes out exactly 2), ``mean_resistance_n``, ``K_z_eff`` and ``exponent``
    (from the previous span; NaN for the first span, or where a span did not
    advance). A series with fewer than ``windows + 1`` measured depths is left out
    (``short="skip"``) or cut into as many spans as it has depths less one
    (``short="fewer"``).
    """
    if short not in ("skip", "fewer"):
        raise ValueError(f"short must be 'skip' or 'fewer', got {short!r}")
    energy, scale = _blow_energy_and_scale(dataset.experiment_batch())
    rows = []
    for k, (exp_id, impact, depth) in enumerate(_series_from_start(dataset)):
        spans = windows if short == "skip" else min(windows, impact.size - 1)
        if spans < 1 or impact.size < spans + 1:
            continue
        targets = np.linspace(0, impact[-1], spans + 1)
        ends = np.unique([int(np.argmin(np.abs(impact - t))) for t in targets])
        previous = None
        for a, b in zip(ends[:-1], ends[1:], strict=True):
            blows, advance = impact[b] - impact[a], depth[b] - depth[a]
            moved = advance > 0
            force = blows * energy[k] / advance if moved else np.nan
            kz = (3.0 * blows * energy[k] / (scale[k] * (depth[b] ** 3 - depth[a] ** 3))
                  if moved else np.nan)
            middle = math.sqrt((depth[a] ** 2 + depth[a] * depth[b] + depth[b] ** 2) / 3.0)
            exponent = (math.log(force / previous[0]) / math.log(middle / previous[1])
                        if previous is not None and moved and np.isfinite(previous[0])
                        and middle > previous[1] else np.nan)
            rows.append({"experiment_id": exp_id, "first": int(impact[a]), "last": int(impact[b]),
                         "depth_from_m": depth[a], "depth_to_m": depth[b], "depth_m": middle,
                         "mean_resistance_n": force, "K_z_eff": kz, "exponent": exponent})
            previous = (force, middle)
    frame = pd.DataFrame(rows, columns=["experiment_id", "first", "last", "depth_from_m",
                                        "depth_to_m", "depth_m", "mean_resistance_n", "K_z_eff",
                                        "exponent"])
    return frame.astype({"first": int, "last": int} | {c: float for c in frame.columns[3:]})


def _blow_energy_and_scale(e) -> tuple[np.ndarray, np.ndarray]:
    """Per experiment of a batched ``Experiment`` (``Dataset.experiment_batch``): the
    energy a blow gives, ``m_i^2 g h / m`` [J], and the lateral law's force scale
    ``rho g d`` [N/m^2]."""
    energy = np.asarray(e.hammer_mass) ** 2 * GRAVITY * np.asarray(e.drop_height) / np.asarray(
        e.total_mass)
    return energy, np.asarray(e.bulk_density) * GRAVITY * np.asarray(e.impactor_diameter)


def _series_from_start(dataset: Dataset):
    """``(experiment_id, impact, depth)`` per experiment, each starting with blow 0 at
    the initial depth."""
    z0 = dataset.experiments["initial_depth_m"].to_numpy(float)
    for k, exp_id in enumerate(dataset.experiment_ids):
        series = dataset.impacts[dataset.impacts["experiment_id"] == exp_id].sort_values("impact")
        yield (exp_id, np.r_[0, series["impact"].to_numpy(int)],
               np.r_[z0[k], series["depth_m"].to_numpy(float)])


SCALING_FIRST_BLOW = 1
"""First blow used by :func:`resistance_scaling`."""
SCALING_LAGS = 3
"""Lags of the Newey-West covariance in :func:`resistance_scaling` (blows)."""
_SCALING_NODES = 32


class ResistanceScaling(NamedTuple):
    """The friction ``F = K rho g d^(3-alpha) z^alpha N^beta`` with the paper's drag
    ``K_v rho d^2 v^2``, fitted blow by blow to the depths.

    Attributes:
        alpha, alpha_sd: the exponent of depth (the lateral law: 2).
        beta, beta_sd: the exponent of the blow number at a given depth (both of
            the paper's laws: 0; above 0 the bed hardens with the blows).
        friction, friction_sd: ``K`` (the lateral law's K_z where alpha = 2).
        inertial, inertial_sd: ``K_v``.
        residual_sd: rms misfit of the log energy of a blow (about the relative
            error of its advance).
        correlation: correlation of ``ln z`` and ``ln N`` over the blows used (near
            1 the two exponents cannot be told apart).
        n_blows, n_series: blows and series used.
        excluded: blows left out because they did not advance.
        at_bound: names of the parameters that ended on a search bound ("" if none).
        converged: whether the least-squares search met its tolerances.
        aic: ``n ln(RSS / n) + 2 p`` (lower is better), to compare ``history`` modes.
        gamma, gamma_sd: ``history="blows+energy"``: the exponent of the blow energy
            (NaN otherwise).
    """

    alpha: float
    alpha_sd: float
    beta: float
    beta_sd: float
    friction: float
    friction_sd: float
    inertial: float
    inertial_sd: float
    residual_sd: float
    correlation: float
    n_blows: int
    n_series: int
    excluded: int
    at_bound: str
    converged: bool
    aic: float
    gamma: float = math.nan
    gamma_sd: float = math.nan


_SCALING_BOUNDS = {"alpha": (0.0, 30.0), "beta": (-5.0, 5.0), "gamma": (-5.0, 5.0),
                   "inertial": (math.log(1e-3), math.log(1e3))}
HISTORIES = ("blows", "series", "blows+energy")


def resistance_scaling(dataset: Dataset, first_blow: int = SCALING_FIRST_BLOW,
                       lags: int = SCALING_LAGS, weight: bool = True,
                       history: str = "blows") -> ResistanceScaling | None:
    """Does the resistance depend on depth alone, or also on the blows the bed has
    taken? A test across the unbounded series, without the Bayesian model.

    Each blow ``N`` starts at the measured ``z_{N-1}`` with the energy ``E = m_i^2 g
    h / m`` and stops at the measured ``z_N``. Under the paper's equation of motion
    with a friction ``F(z) = K rho g d^(3-alpha) z^alpha N^beta`` (the power law of
    the package, with a factor for the blows taken) the kinetic energy ``w`` obeys
    ``dw/dz = -a w - F(z) + m g`` with ``a = 2 K_v rho d^2 / m``, whose exact stopping
    condition is ``E + m g J = N^beta int F(s) e^(a (s - z_{N-1})) ds`` over the
    advance, with ``J`` the same integral of 1 (32-point Gauss-Legendre; the weight
    term only where ``weight``). ``ln K``, ``alpha``, ``beta`` and ``ln K_v`` are
    fitted by least squares of the log of both sides over the blows of every
    unbounded series (``d/D`` below the confinement threshold) from ``first_blow``
    on. Both of the paper's unbounded laws give ``alpha = 2, beta = 0``; on the
    model's own depths the fit returns its K_z and K_v exactly (tested). Series
    hit from different heights reach a given depth after different numbers of blows,
    which is what separates ``beta`` from ``alpha``: within one series ``ln z`` and
    ``ln N`` are nearly collinear (``correlation``).

    ``history="series"`` fits the alternative: no ``N^beta`` (beta = 0, reported as
    NaN) but a prefactor of each series' own (``friction`` is then their geometric
    mean), i.e. a resistance set by the set-up (its blow energy, its bed) and not by
    the blows taken; ``history="blows+energy"`` keeps ``N^beta`` and multiplies the
    friction by ``(E / E_mean)^gamma`` as well (``E_mean`` the geometric mean over the
    blows used: ``K`` is the friction at that energy), the set-up's energy and the
    blows taken together; ``aic`` (``n ln(RSS/n) + 2 p``) compares them on the same
    blows.

    The sd are Newey-West (Bartlett kernel, ``lags`` blows) within each series and
    independent between series: successive blows of one series share their errors
    (a blow that went deep leaves less for the next). Checked by simulation (30
    replications of three 30-blow series with a 10 % scatter per advance): the
    errors over the sd have a spread of 1.1 for ``beta`` and 1.5 for ``alpha``, so
    ``alpha``'s sd is too small by about half again. A photo error of the order of
    a late blow's advance biases this per-blow fit (errors in the depths it starts
    from); it is meant for exact or nearly exact depths (a simulation, a precise
    rig). Blows that did not advance are left out (counted). Returns None with fewer
    than two unbounded series or fewer than eight usable blows.
    """
    from scipy.optimize import least_squares

    e = dataset.experiment_batch()
    energy, scale = _blow_energy_and_scale(e)
    mass = np.asarray(e.total_mass, float)
    drag_scale = 2.0 * np.asarray(e.bulk_density) * np.asarray(e.impactor_diameter) ** 2 / mass
    diameter = np.asarray(e.impactor_diameter, float)
    open_bed = dataset.confinement() < CONFINED_ABOVE
    rows, excluded = [], 0
    for k, (_, impact, depth) in enumerate(_series_from_start(dataset)):
        if not open_bed[k]:
            continue
        za, zb, n = depth[:-1], depth[1:], impact[1:]
        use = (n >= first_blow) & (np.diff(impact) == 1)
        moved = zb > za
        excluded += int(np.sum(use & ~moved))
        use &= moved
        for a_, b_, n_ in zip(za[use], zb[use], n[use], strict=True):
            rows.append((k, a_, b_, n_))
    if len(rows) < 8 or len({r[0] for r in rows}) < 2:
        return None
    k, za, zb, n = (np.array(c) for c in zip(*rows, strict=True))
    k = k.astype(int)
    nodes, weights = np.polynomial.legendre.leggauss(_SCALING_NODES)
    t, w = 0.5 * (nodes + 1.0), 0.5 * weights
    span = zb - za
    s = za[:, None] + span[:, None] * t  # quadrature nodes along each advance
    log_energy_in = np.log(energy[k])
    grav = GRAVITY * mass[k]

    if history not in HISTORIES:
        raise ValueError(f"history must be one of {', '.join(HISTORIES)}, got {history!r}")
    groups = np.unique(k)
    member = np.searchsorted(groups, k)
    per_series = history == "series"
    with_energy = history == "blows+energy"
    log_energy_ratio = log_energy_in - np.mean(log_energy_in)  # ln(E / E_mean)

    def unpack(theta):
        """(ln K per blow, alpha, beta, ln K_v) from the free parameters."""
        if per_series:
            return theta[2 + member], theta[0], 0.0, theta[1]
        if with_energy:
            return theta[4] + theta[3] * log_energy_ratio, theta[0], theta[1], theta[2]
        return theta[3], theta[0], theta[1], theta[2]

    def residual(theta):
        log_k, alpha, beta, log_kv = unpack(theta)
        a = drag_scale[k] * math.exp(log_kv)
        growth = a[:, None] * span[:, None] * t  # a (s - z_{N-1})
        log_w = np.log(w) + np.log(span)[:, None]
        friction = (log_k + np.log(scale[k] * diameter[k] ** (2.0 - alpha))
                    + beta * np.log(n) + _logsumexp(alpha * np.log(s) + growth + log_w))
        if not weight:
            return friction - log_energy_in
        # ln(E + m g J), J = (e^(a D) - 1) / a, without overflow at large a D
        x = a * span
        log_j = x + np.log(-np.expm1(-x)) - np.log(a)
        return friction - np.logaddexp(log_energy_in, np.log(grav) + log_j)

    # start: the lateral law without drag, K_z = F / (rho g d z^2)
    start_k = float(np.median(np.log(energy[k] / span / (scale[k] * za * zb))))
    names = (["alpha", "inertial"] if per_series else
             ["alpha", "beta", "inertial"] + (["gamma"] if with_energy else []))
    lower = [_SCALING_BOUNDS[name][0] for name in names]
    upper = [_SCALING_BOUNDS[name][1] for name in names]
    start = {"alpha": 2.0, "beta": 0.0, "gamma": 0.0, "inertial": 0.0}
    scales = {"alpha": 1.0, "beta": 0.1, "gamma": 0.1, "inertial": 1.0}
    start, scales = [start[name] for name in names], [scales[name] for name in names]
    n_k = len(groups) if per_series else 1
    fit = least_squares(residual, start + [start_k] * n_k,
                        bounds=(lower + [-np.inf] * n_k, upper + [np.inf] * n_k),
                        x_scale=scales + [1.0] * n_k, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    theta, r, jac = fit.x, fit.fun, fit.jac
    n_par = len(theta)
    bread = np.linalg.pinv(jac.T @ jac)
    meat = np.zeros((n_par, n_par))
    for g in groups:
        score = jac[k == g] * r[k == g, None]
        meat += score.T @ score
        for lag in range(1, min(lags, len(score) - 1) + 1):
            cross = score[lag:].T @ score[:-lag]
            meat += (1.0 - lag / (lags + 1.0)) * (cross + cross.T)
    dof = len(r) / max(1, len(r) - n_par)
    cov = bread @ meat @ bread * dof
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    at_bound = [name for name, value in zip(names, theta, strict=False)
                if min(abs(value - b) for b in _SCALING_BOUNDS[name]) < 1e-6]
    k_index = len(names) + np.arange(n_k)
    log_k = float(np.mean(theta[k_index]))
    log_k_sd = float(np.sqrt(max(np.mean(cov[np.ix_(k_index, k_index)]), 0.0)))
    beta, beta_sd = (math.nan, math.nan) if per_series else (float(theta[1]), float(sd[1]))
    gamma, gamma_sd = ((float(theta[3]), float(sd[3])) if with_energy
                       else (math.nan, math.nan))
    i_kv = names.index("inertial")
    friction, inertial = math.exp(log_k), math.exp(theta[i_kv])
    return ResistanceScaling(
        alpha=float(theta[0]), alpha_sd=float(sd[0]), beta=beta, beta_sd=beta_sd,
        friction=friction, friction_sd=friction * log_k_sd,
        inertial=inertial, inertial_sd=inertial * float(sd[i_kv]),
        residual_sd=float(np.sqrt(np.mean(r**2) * dof)),
        correlation=float(np.corrcoef(np.log(np.sqrt(za * zb)), np.log(n))[0, 1]),
        n_blows=len(r), n_series=len(np.unique(k)), excluded=excluded,
        at_bound=",".join(at_bound), converged=bool(fit.success),
        aic=float(len(r) * math.log(float(np.mean(r**2))) + 2 * n_par),
        gamma=gamma, gamma_sd=gamma_sd)


def resistance_scaling_without_each(dataset: Dataset, **options) -> dict:
    """:func:`resistance_scaling` with each unbounded series left out in turn (where
    three or more are there): ``{left-out id: fit or None}``, the robustness of a
    result that rests on a few series."""
    ids = [e for e, r in zip(dataset.experiment_ids, dataset.confinement(), strict=True)
           if r < CONFINED_ABOVE]
    if len(ids) < 3:
        return {}
    out = {}
    for left in ids:
        keep = dataset.experiments["experiment_id"] != left
        out[left] = resistance_scaling(
            Dataset(dataset.experiments[keep].reset_index(drop=True),
                    dataset.impacts[dataset.impacts["experiment_id"] != left],
                    dataset.source), **options)
    return out


def _logsumexp(x):
    top = np.max(x, axis=-1)
    return top + np.log(np.sum(np.exp(x - top[:, None]), axis=-1))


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


__all__ = ["RESISTANCE_WINDOWS", "SCALING_FIRST_BLOW", "SCALING_LAGS", "ResistanceScaling",
           "ScalingFit", "ScalingPrefactors", "SeriesFit", "fit_dataset", "fit_series",
           "fit_through_origin", "master_curve", "resistance_per_blow", "resistance_scaling",
           "resistance_scaling_without_each",
           "scaling_prefactors", "scaling_variables"]
