"""Closed-form solution of one impact: the oracle of the ODE model, and a fast solver.

In ``u = v^2`` the equation of motion is linear,
``du/dz = -a u - b z^2 - q z + 2 g w`` (unbounded) or
``du/dz = -a u - c exp(z / lambda) - q z + 2 g w`` (confined), with
``a = 1 / L0``, ``b = 2 K_z rho g d / m``, ``c = b lambda^2``, ``q = 2 K_p rho g d^2 / m``
and ``w`` = 1 when the weight is included. Its solution from ``u(z_{N-1}) = v_i^2`` is
``u(z) = (v_i^2 - u_p(z_{N-1})) exp(-a (z - z_{N-1})) + u_p(z)`` with the particular
solution ``u_p``; the rest depth ``z_N`` is the first root of ``u``. The root is found
by safeguarded Newton iterations and differentiated implicitly (custom JVP), so
forward and reverse mode both work.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from granular_hammer.chain import ImpactSeries, check_series, run_campaign, run_series
from granular_hammer.forces import _safe_length, quasi_static_resistance, weight
from granular_hammer.params import GRAVITY, Experiment, Prefactors

_NEWTON_ITERATIONS = 20


def _particular_solution(z, experiment: Experiment, prefactors: Prefactors, confined,
                         weight_factor):
    m = experiment.total_mass
    rho, d = experiment.bulk_density, experiment.impactor_diameter
    a = 1.0 / experiment.inertial_length(prefactors.inertial)
    b = 2.0 * prefactors.friction * rho * GRAVITY * d / m
    q = 2.0 * prefactors.tip * rho * GRAVITY * d**2 / m
    lam = _safe_length(prefactors.janssen_length, confined)
    unbounded = -b * (z**2 / a - 2.0 * z / a**2 + 2.0 / a**3)
    walls = -b * lam**2 / (a + 1.0 / lam) * jnp.exp(z / lam)
    tip = -q * (z / a - 1.0 / a**2)
    return jnp.where(confined, walls, unbounded) + tip + 2.0 * GRAVITY * weight_factor / a


def speed_sq_along_path(z, start_depth, start_speed_sq, experiment: Experiment,
                        prefactors: Prefactors, confined=False, weight_factor=0.0):
    """Exact ``v^2(z)`` [m^2 s^-2] during one advance that starts at ``start_depth`` [m]."""
    a = 1.0 / experiment.inertial_length(prefactors.inertial)
    u_start = _particular_solution(start_depth, experiment, prefactors, confined, weight_factor)
    u_here = _particular_solution(z, experiment, prefactors, confined, weight_factor)
    return (start_speed_sq - u_start) * jnp.exp(-a * (z - start_depth)) + u_here


def _upper_bound(start_depth, experiment, prefactors, confined, weight_factor):
    """A depth the impactor cannot pass [m], from energy with drag dropped."""
    m, v2 = experiment.total_mass, experiment.impact_velocity**2
    rho, d, kz = experiment.bulk_density, experiment.impactor_diameter, prefactors.friction
    k = kz * rho * GRAVITY * d
    # Work against (resistance at start - weight) over the whole advance.
    at_rest = (quasi_static_resistance(start_depth, experiment, prefactors, confined)
               - weight_factor * weight(m))
    energy_bound = jnp.where(at_rest > 0, 0.5 * m * v2 / jnp.where(at_rest > 0, at_rest, 1.0),
                             jnp.inf)
    # Friction-only closed forms (valid bounds without the weight; the tip only helps).
    cubic = jnp.cbrt(start_depth**3 + 1.5 * m * v2 / k) - start_depth
    lam = _safe_length(prefactors.janssen_length, confined)
    log_law = lam * jnp.log1p(0.5 * m * v2 / (k * lam**3) * jnp.exp(-start_depth / lam))
    friction_bound = jnp.where(weight_factor > 0, jnp.inf, jnp.where(confined, log_law, cubic))
    # Resistance frozen at its start value (it only grows): exact L0 log1p(drag / R0),
    # the tight bound when inertia dominates (weak friction).
    drag = prefactors.inertial * rho * d**2 * v2
    frozen_bound = jnp.where(at_rest > 0, experiment.inertial_length(prefactors.inertial)
                             * jnp.log1p(drag / jnp.where(at_rest > 0, at_rest, 1.0)), jnp.inf)
    return start_depth + jnp.minimum(jnp.minimum(energy_bound, friction_bound), frozen_bound)


def _residual(z, theta):
    start_depth, experiment, prefactors, confined, weight_factor = theta
    return speed_sq_along_path(z, start_depth, experiment.impact_velocity**2, experiment,
                               prefactors, confined > 0.5, weight_factor)


@jax.custom_jvp
def _root(theta):
    """``(z_N, converged)``: the root and a 0/1 flag (a float, so it can ride the JVP)."""
    return _newton(theta)


def _newton(theta):
    """Safeguarded Newton in a ``lax.while_loop``: stops when the step is negligible
    (quadratic convergence from the bracket midpoint reaches 1e-15 m in 4-5
    iterations across the paper's ranges; weak friction, K_z ~ 1e-4, needs more), at
    most ``_NEWTON_ITERATIONS``, with a bisection fallback whenever Newton leaves the
    bracket. A loop, not unrolled code: the custom JVP never differentiates through
    it, and the compiled program stays small."""
    start_depth, experiment, prefactors, confined, weight_factor = theta
    lo = start_depth
    hi = _upper_bound(start_depth, experiment, prefactors, confined > 0.5, weight_factor)
    residual_and_slope = jax.value_and_grad(lambda z: _residual(z, theta))

    def negligible(step, z):
        return jnp.abs(step) <= 1e-12 * (1.0 + jnp.abs(z))

    def cond(carry):
        k, z, _, _, step = carry
        return (k < _NEWTON_ITERATIONS) & ~negligible(step, z)

    def body(carry):
        k, z, lo, hi, _ = carry
        u, slope = residual_and_slope(z)
        lo = jnp.where(u > 0, z, lo)
        hi = jnp.where(u > 0, hi, z)
        newton = z - u / slope
        z_new = jnp.where((newton >= lo) & (newton <= hi), newton, 0.5 * (lo + hi))
        return k + 1, z_new, lo, hi, z_new - z

    start = (jnp.array(0), 0.5 * (lo + hi), lo, hi, jnp.asarray(jnp.inf, dtype=float))
    _, z, _, _, step = jax.lax.while_loop(cond, body, start)
    return z, jnp.where(negligible(step, z), 1.0, 0.0)


@_root.defjvp
def _root_jvp(primals, tangents):
    (theta,), (theta_dot,) = primals, tangents
    z, converged = _root(theta)
    slope = jax.grad(_residual)(z, theta)
    _, residual_dot = jax.jvp(lambda th: _residual(z, th), (theta,), (theta_dot,))
    return (z, converged), (-residual_dot / slope, jnp.zeros_like(converged))


def closed_form_rest_depth(start_depth, experiment: Experiment, prefactors: Prefactors,
                           confined=False, weight_factor=0.0):
    """Rest depth z_N [m] after one blow from ``start_depth`` [m], in closed form.

    Returns ``(rest_depth, converged)``: the signature of a one-impact solver (the
    second item is False if Newton's last step was not negligible). Call it with
    prefactors that can stop the impactor (see :func:`granular_hammer.forces.can_stop`).
    """
    theta = (jnp.asarray(start_depth, dtype=float), experiment, prefactors,
             jnp.asarray(confined, dtype=float), jnp.asarray(weight_factor, dtype=float))
    depth, converged = _root(theta)
    return depth, jax.lax.stop_gradient(converged) > 0.5


def closed_form_series(experiment: Experiment, prefactors: Prefactors, n_impacts: int,
                       confined=False, include_weight: bool = False,
                       check: bool = True) -> ImpactSeries:
    """Rest depths after ``n_impacts`` blows, in closed form; see :class:`ImpactSeries`."""
    series = run_series(closed_form_rest_depth, experiment, prefactors, n_impacts, confined,
                        include_weight)
    return check_series(series) if check else series


def closed_form_campaign(experiments: Experiment, prefactors: Prefactors, n_impacts: int,
                         confined=False, include_weight: bool = False) -> ImpactSeries:
    """Closed-form series for a batch of experiments (``vmap``); no eager check."""
    return run_campaign(closed_form_rest_depth, experiments, prefactors, n_impacts, confined,
                        include_weight)


def friction_only_depths(experiment: Experiment, prefactors: Prefactors, n_impacts: int,
                         confined=False):
    """Exact z_N [m] of the friction-only model (no drag, no weight, no tip).

    Unbounded: ``z_N^3 = z_0^3 + 3 N m v_i^2 / (2 K_z rho g d)``; confined:
    ``z_N = lambda ln[exp(z_0 / lambda) + N m v_i^2 / (2 K_z rho g d lambda^3)]``.
    """
    n = jnp.arange(1, n_impacts + 1)
    m, v2, z0 = experiment.total_mass, experiment.impact_velocity**2, experiment.initial_depth
    k = prefactors.friction * experiment.bulk_density * GRAVITY * experiment.impactor_diameter
    lam = _safe_length(prefactors.janssen_length, confined)
    cubic = jnp.cbrt(z0**3 + 1.5 * n * m * v2 / k)
    log_law = lam * jnp.log(jnp.exp(z0 / lam) + 0.5 * n * m * v2 / (k * lam**3))
    return jnp.where(confined, log_law, cubic)


__all__ = [
    "closed_form_campaign",
    "closed_form_rest_depth",
    "closed_form_series",
    "friction_only_depths",
    "speed_sq_along_path",
]
