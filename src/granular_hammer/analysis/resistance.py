"""The granular resistance read from the depths alone: no model, no fit.

:func:`resistance_per_blow` books each blow's energy against its advance (the
energy balance) span by span; :func:`resistance_scaling` fits how that resistance
scales with depth and with the blows taken (``K_z,eff ~ z^alpha N^beta``), with and
without each series (:func:`resistance_scaling_without_each`). The energy balance
assumes that a blow's whole energy is spent as plastic work against its set: where
the rebound is large against the set (the DEM campaign's late blows,
:mod:`granular_hammer.dem.measures`), it is not a measurement of resistance.

Numerics here are NumPy/SciPy (float64): nothing here is differentiated.
"""


from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pandas as pd

from granular_hammer.data.schema import Dataset
from granular_hammer.paper import CONFINED_ABOVE, GRAVITY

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


__all__ = ["HISTORIES", "RESISTANCE_WINDOWS", "SCALING_FIRST_BLOW", "SCALING_LAGS",
           "ResistanceScaling", "resistance_per_blow", "resistance_scaling",
           "resistance_scaling_without_each"]
