"""Closed-form solution of one impact: the oracle of the ODE model, and a fast solver.

In ``u = v^2`` the equation of motion is linear,
``du/dz = -a u - Q(z) + g_w`` with ``Q(z) = b f(z) + q z``, ``f`` the shape of the
experiment's friction law (``z^2`` lateral, ``lambda^2 exp(z / lambda)`` Janssen-like;
:mod:`granular_hammer.physics.laws` holds each law's particular solution and bound),
``a = 1 / L0``, ``b = 2 K_z rho g d / m``, ``q = 2 K_p rho g d^2 / m`` and
``g_w = 2 g`` when the weight is included (0 otherwise). Its solution from
``u(z_{N-1}) = v_i^2`` is ``u(z) = (v_i^2 - u_p(z_{N-1})) exp(-a (z - z_{N-1})) + u_p(z)``
with the particular solution ``u_p``; the rest depth ``z_N`` is the first root of
``u``. A law without a particular solution (the power law) uses the same solution
in integral form, ``u(z) = e^{-a D} v_i^2 - D int_0^1 (Q(z_{N-1} + D t) - g_w)
e^{-a D (1 - t)} dt`` with ``D = z - z_{N-1}``, the integral by 32-point
Gauss-Legendre quadrature (error below 1e-13 relative for ``a D <= 15``, i.e. up to
15 inertial lengths in one blow): ``method="quadrature"``, same Newton, bracket and
implicit derivatives. The root is found by safeguarded Newton iterations and differentiated
implicitly (custom JVP), so forward and reverse mode both work.

Everything is written in the coefficients of that equation
(:class:`ImpactCoefficients`, computed once per series), and
:func:`rest_depth_and_slope` returns the root together with ``dz_N / dz_{N-1}``,
which the Kalman filter needs: both follow from the equation itself, since along a
solution ``du/dz = -a u - Q + g_w``, so at the root ``du/dz = g_w - Q(z_N)`` and
``du/dz_{N-1} = (a v_i^2 + Q(z_{N-1}) - g_w) exp(-a (z_N - z_{N-1}))``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from granular_hammer.physics import laws
from granular_hammer.physics.array_types import Array
from granular_hammer.physics.impacts import ImpactSeries, check_series, run_campaign, run_series
from granular_hammer.physics.parameters import GRAVITY, Experiment, Prefactors
from granular_hammer.precision import require_float64

_NEWTON_ITERATIONS = 20
_FLOOR_ULPS = 64.0
_FLOOR_DEPTH_M = 1e-6
"""The largest bound on a root's error (the floor over ``|du/dz|``) accepted at the
rounding floor [m]. The bound is 40-100 times the actual error (measured against
diffrax on replica set-ups at K_v = 0.001-0.03), so accepted roots are good to about
1e-8 m; K_v = 0.01 passes on every replica set-up, K_v = 0.001 is flagged."""
_QUADRATURE_NODES = 32


def _gauss_legendre(n: int):
    import numpy as np

    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w  # on [0, 1]


_NODES, _WEIGHTS = _gauss_legendre(_QUADRATURE_NODES)


class ImpactCoefficients(NamedTuple):
    """Coefficients of ``du/dz = -a u - Q(z) + g_w`` for one set-up and prefactors.

    Attributes:
        drag: ``a = 1 / L0 = 2 K_v rho d^2 / m`` [1/m].
        friction: ``b = 2 K_z rho g d / m`` [1/(m s^2)].
        tip: ``q = 2 K_p rho g d^2 / m`` [1/s^2].
        janssen_length: ``lambda`` [m] (1 where the law does not use it).
        speed_sq: impact speed squared ``v_i^2`` [m^2/s^2].
        weight: ``g_w`` = 2 g with the weight included, else 0 [m/s^2].
        law: index of the friction law in :data:`~granular_hammer.physics.laws.LAWS`.
        values: every law parameter as the law reads it (:func:`~granular_hammer.
            physics.laws.law_values`: neutral where the law does not own it).
        diameter: impactor diameter ``d`` [m] (the power law's scale).
    """

    drag: Array
    friction: Array
    tip: Array
    janssen_length: Array
    speed_sq: Array
    weight: Array
    law: Array
    values: dict
    diameter: Array


def impact_coefficients(experiment: Experiment, prefactors: Prefactors, law=0,
                        weight_factor=0.0) -> ImpactCoefficients:
    """:class:`ImpactCoefficients` of a set-up (differentiable in every input)."""
    m = experiment.total_mass
    rho, d = experiment.bulk_density, experiment.impactor_diameter
    return ImpactCoefficients(
        drag=1.0 / experiment.inertial_length(prefactors.inertial),
        friction=2.0 * prefactors.friction * rho * GRAVITY * d / m,
        tip=2.0 * prefactors.parameter(laws.TIP.name) * rho * GRAVITY * d**2 / m,
        janssen_length=laws.safe_length(prefactors.janssen_length, law),
        speed_sq=experiment.impact_velocity**2,
        weight=2.0 * GRAVITY * jnp.asarray(weight_factor, dtype=float),
        law=laws.as_law(law),
        values=laws.law_values(law, prefactors.law_parameters),
        diameter=d,
    )


def _resistance(z, c: ImpactCoefficients):
    """``Q(z)``: twice the quasi-static resistance per unit mass [m/s^2]."""
    return (c.friction * laws.by_law(c.law, "shape", z, c.janssen_length, c.values, c.diameter)
            + c.tip * z)


def _particular_solution(z, c: ImpactCoefficients):
    ia = 1.0 / c.drag
    friction = laws.by_law(c.law, "particular", z, c.friction, c.drag, c.janssen_length,
                           c.values, c.diameter)
    tip = -c.tip * ia * (z - ia)
    return friction + tip + c.weight * ia


def _speed_sq_terms(z, start_depth, start_speed_sq, c: ImpactCoefficients,
                    quadrature: bool = False):
    """The two terms whose sum is ``u(z)`` along the advance that starts at
    ``(start_depth, start_speed_sq)``: the decayed start and the particular
    solution (or, with ``quadrature``, the integral of the resistance). Their
    size, not the sum's, sets the rounding error of ``u``."""
    if quadrature:
        start_depth = jnp.asarray(start_depth)
        span = z - start_depth
        nodes = start_depth[..., None] + span[..., None] * _NODES
        integrand = ((_resistance(nodes, _expand(c)) - c.weight[..., None])
                     * jnp.exp(-(c.drag * span)[..., None] * (1.0 - _NODES)))
        return (start_speed_sq * jnp.exp(-c.drag * span),
                -span * jnp.sum(integrand * _WEIGHTS, axis=-1))
    decayed = ((start_speed_sq - _particular_solution(start_depth, c))
               * jnp.exp(-c.drag * (z - start_depth)))
    return decayed, _particular_solution(z, c)


def _expand(c: ImpactCoefficients) -> ImpactCoefficients:
    """Coefficients broadcast against a trailing axis of quadrature nodes."""
    return jax.tree.map(lambda x: jnp.asarray(x)[..., None], c)  # a LawChoice's index too


def _speed_sq(z, start_depth, start_speed_sq, c: ImpactCoefficients, quadrature: bool = False):
    """``u(z)`` along the advance that starts at ``(start_depth, start_speed_sq)``."""
    decayed, particular = _speed_sq_terms(z, start_depth, start_speed_sq, c, quadrature)
    return decayed + particular


def speed_sq_along_path(z, start_depth, start_speed_sq, experiment: Experiment,
                        prefactors: Prefactors, law=0, weight_factor=0.0):
    """Exact ``v^2(z)`` [m^2 s^-2] during one advance that starts at ``start_depth`` [m]."""
    c = impact_coefficients(experiment, prefactors, law, weight_factor)
    return _speed_sq(z, start_depth, start_speed_sq, c)


def _residual(z, start_depth, c: ImpactCoefficients, quadrature: bool = False):
    return _speed_sq(z, start_depth, c.speed_sq, c, quadrature)


def _upper_bound(start_depth, c: ImpactCoefficients):
    """A depth the impactor cannot pass [m], from energy with drag dropped."""
    v2 = c.speed_sq
    # Work against (resistance at start - weight) over the whole advance.
    at_rest = _resistance(start_depth, c) - c.weight
    stopping = at_rest > 0
    at_rest = jnp.where(stopping, at_rest, 1.0)
    energy_bound = jnp.where(stopping, v2 / at_rest, jnp.inf)
    # Friction-only closed forms (valid bounds without the weight; the tip only helps).
    friction_only = laws.by_law(c.law, "friction_only", start_depth, v2 / c.friction,
                                c.janssen_length, c.values, c.diameter) - start_depth
    friction_bound = jnp.where(c.weight > 0, jnp.inf, friction_only)
    # Resistance frozen at its start value (it only grows): exact L0 log1p(drag / R0),
    # the tight bound when inertia dominates (weak friction).
    frozen_bound = jnp.where(stopping, jnp.log1p(c.drag * v2 / at_rest) / c.drag, jnp.inf)
    return start_depth + jnp.minimum(jnp.minimum(energy_bound, friction_bound), frozen_bound)


def _newton(start_depth, c: ImpactCoefficients, quadrature: bool = False):
    """Safeguarded Newton in a ``lax.while_loop``: stops when the step is negligible
    or the residual is down to the rounding error of its terms (quadratic
    convergence from the bracket midpoint reaches 1e-15 m in 4-5 iterations across
    the paper's ranges; weak friction, K_z ~ 1e-4, needs more), at most
    ``_NEWTON_ITERATIONS``, starting from the bracket's midpoint, with a bisection
    fallback whenever Newton leaves the bracket. A loop, not unrolled code: the
    custom JVP never differentiates through it, and unrolled iterations measured
    slower."""
    lo = start_depth
    hi = _upper_bound(start_depth, c)

    def tolerance(z):
        return 1e-12 * (1.0 + jnp.abs(z))

    def cond(carry):
        k, z, _, _, step, at_floor, _ = carry
        return (k < _NEWTON_ITERATIONS) & (jnp.abs(step) > tolerance(z)) & ~at_floor

    def body(carry):
        k, z, lo, hi, _, _, _ = carry
        decayed, particular = _speed_sq_terms(z, start_depth, c.speed_sq, c, quadrature)
        u = decayed + particular
        # Weak drag (K_v ~ 0.01) makes both terms ~1e8 times u's scale: the residual
        # then cannot get below its rounding error and Newton would never meet the
        # step tolerance. Within 64 ulps of the terms the root is as exact as it gets,
        # which is exact enough only while that rounding moves the root by less than
        # _FLOOR_DEPTH_M: weaker drag still (K_v ~ 1e-3 and below, the terms 1e11
        # times u's scale) leaves a root wrong by up to micrometres (centimetres at
        # K_v = 1e-4), and the blow is reported as not converged instead
        # (method="quadrature" has no such cancellation).
        floor = _FLOOR_ULPS * jnp.finfo(u.dtype).eps * (jnp.abs(decayed) + jnp.abs(particular))
        at_floor = jnp.abs(u) <= floor
        slope = -c.drag * u - _resistance(z, c) + c.weight  # du/dz from the equation
        precise = floor <= _FLOOR_DEPTH_M * jnp.abs(slope)
        lo = jnp.where(u > 0, z, lo)
        hi = jnp.where(u > 0, hi, z)
        newton = z - u / slope
        # At the root, rounding can put the Newton point a few ulps past the bracket
        # edge that z itself just became; rejecting it would bisect away from the
        # root and never converge. Within the tolerance it is clipped instead.
        inside = (newton >= lo - tolerance(z)) & (newton <= hi + tolerance(z))
        z_new = jnp.where(inside, jnp.clip(newton, lo, hi), 0.5 * (lo + hi))
        return k + 1, z_new, lo, hi, z_new - z, at_floor, precise

    start = (jnp.array(0), 0.5 * (lo + hi), lo, hi, jnp.asarray(jnp.inf, dtype=float),
             jnp.array(False), jnp.array(True))
    _, z, _, _, step, at_floor, precise = jax.lax.while_loop(cond, body, start)
    return z, jnp.where((jnp.abs(step) <= tolerance(z)) | (at_floor & precise), 1.0, 0.0)


def _slope_at_root(z, start_depth, c: ImpactCoefficients):
    """``dz_N / dz_{N-1}`` at the root ``z`` (implicit function theorem). The equation
    is linear in ``u = v^2`` with a constant ``a`` for every law, so this holds for
    any friction law, closed form or not: ``du/dz_{N-1}`` solves the homogeneous
    equation from ``a v_i^2 + Q(z_{N-1}) - g_w``, and ``du/dz = g_w - Q(z_N)`` at the
    root. It needs only ``Q`` at the two depths."""
    push = ((c.drag * c.speed_sq + _resistance(start_depth, c) - c.weight)
            * jnp.exp(-c.drag * (z - start_depth)))
    return push / (_resistance(z, c) - c.weight)


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def rest_depth_and_slope(start_depth, c: ImpactCoefficients, quadrature: bool = False):
    """Rest depth ``z_N`` [m] after one blow from ``start_depth``, ``dz_N / dz_{N-1}``,
    and a 0/1 convergence flag (a float, so it can ride the JVP).

    Differentiable to first order in ``start_depth`` and the coefficients, the
    slope included, which is what a filter's gradient needs. ``quadrature``
    (static): the solution in integral form, for laws without a particular solution.
    """
    z, converged = _newton(start_depth, c, quadrature)
    return z, _slope_at_root(z, start_depth, c), converged


@rest_depth_and_slope.defjvp
def _rest_depth_and_slope_jvp(quadrature, primals, tangents):
    start_depth, c = primals
    start_dot, c_dot = tangents
    z, slope, converged = rest_depth_and_slope(start_depth, c, quadrature)
    _, residual_dot = jax.jvp(lambda s, k: _residual(z, s, k, quadrature), (start_depth, c),
                              (start_dot, c_dot))
    z_dot = residual_dot / (_resistance(z, c) - c.weight)  # -R_theta / R_z
    _, slope_dot = jax.jvp(_slope_at_root, (z, start_depth, c), (z_dot, start_dot, c_dot))
    return (z, slope, converged), (z_dot, slope_dot, jnp.zeros_like(converged))


def slope_at_rest(rest, start_depth, experiment: Experiment, prefactors: Prefactors, law=0,
                  weight_factor=0.0):
    """``dz_N / dz_{N-1}`` [-] from the rest depth ``rest`` of a blow that started at
    ``start_depth``, whichever solver found it (see :func:`_slope_at_root`): what the
    Kalman filter needs from the diffrax path, without differentiating the solver."""
    c = impact_coefficients(experiment, prefactors, law, weight_factor)
    return _slope_at_root(rest, start_depth, c)


def closed_form_rest_depth(start_depth, experiment: Experiment, prefactors: Prefactors,
                           law=0, weight_factor=0.0):
    """Rest depth z_N [m] after one blow from ``start_depth`` [m], in closed form.

    Returns ``(rest_depth, converged)``: the signature of a one-impact solver (the
    second item is False if Newton's last step was not negligible). Call it with
    prefactors that can stop the impactor (see :func:`granular_hammer.physics.laws.can_stop`).
    """
    require_float64("closed_form_rest_depth")
    c = impact_coefficients(experiment, prefactors, law, weight_factor)
    depth, _, converged = rest_depth_and_slope(jnp.asarray(start_depth, dtype=float), c)
    return depth, jax.lax.stop_gradient(converged) > 0.5


def quadrature_rest_depth(start_depth, experiment: Experiment, prefactors: Prefactors,
                          law=0, weight_factor=0.0):
    """Rest depth z_N [m] after one blow, from the solution in integral form (any
    law, the power law included; see the module docstring). The signature of a
    one-impact solver, like :func:`closed_form_rest_depth`."""
    c = impact_coefficients(experiment, prefactors, law, weight_factor)
    depth, _, converged = rest_depth_and_slope(jnp.asarray(start_depth, dtype=float), c, True)
    return depth, jax.lax.stop_gradient(converged) > 0.5


def closed_form_series(experiment: Experiment, prefactors: Prefactors, n_impacts: int,
                       law=0, include_weight: bool = False,
                       check: bool = True) -> ImpactSeries:
    """Rest depths after ``n_impacts`` blows, in closed form; see :class:`ImpactSeries`."""
    series = run_series(closed_form_rest_depth, experiment, prefactors, n_impacts, law,
                        include_weight)
    return check_series(series) if check else series


def closed_form_campaign(experiments: Experiment, prefactors: Prefactors, n_impacts: int,
                         law=0, include_weight: bool = False) -> ImpactSeries:
    """Closed-form series for a batch of experiments (``vmap``); no eager check."""
    return run_campaign(closed_form_rest_depth, experiments, prefactors, n_impacts, law,
                        include_weight)


def friction_only_depths(experiment: Experiment, prefactors: Prefactors, n_impacts: int,
                         law=0):
    """Exact z_N [m] of the friction-only model (no drag, no weight, no tip): N blows
    of energy ``m v_i^2 / 2`` each absorbed by friction alone. Lateral:
    ``z_N^3 = z_0^3 + 3 N m v_i^2 / (2 K_z rho g d)``; Janssen-like:
    ``z_N = lambda ln[exp(z_0 / lambda) + N m v_i^2 / (2 K_z rho g d lambda^3)]``.
    With the history term (lateral+hardening), blow ``k`` meets ``k^beta`` times the
    friction, so ``N`` becomes ``sum_{k <= N} k^(-beta)``.
    """
    blows = jnp.arange(1, n_impacts + 1)
    n = jnp.cumsum(1.0 / laws.hardening_factor(blows, prefactors, law))
    m, v2, z0 = experiment.total_mass, experiment.impact_velocity**2, experiment.initial_depth
    k = prefactors.friction * experiment.bulk_density * GRAVITY * experiment.impactor_diameter
    lam = laws.safe_length(prefactors.janssen_length, law)
    return laws.by_law(law, "friction_only", z0, 0.5 * n * m * v2 / k, lam,
                       laws.law_values(law, prefactors.law_parameters),
                       experiment.impactor_diameter)


__all__ = [
    "ImpactCoefficients",
    "closed_form_campaign",
    "closed_form_rest_depth",
    "closed_form_series",
    "friction_only_depths",
    "impact_coefficients",
    "quadrature_rest_depth",
    "rest_depth_and_slope",
    "slope_at_rest",
    "speed_sq_along_path",
]
