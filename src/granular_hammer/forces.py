"""Force laws of the granular resistance: small pure functions of arrays.

All forces are in newtons and oppose the downward motion of the impactor.
"""

from __future__ import annotations

import jax.numpy as jnp

from granular_hammer.params import GRAVITY, Experiment, Prefactors


def inertial_drag(speed_sq, bulk_density, impactor_diameter, inertial_prefactor):
    """Collisional drag ``K_v rho d^2 v^2`` [N], written in ``v^2`` [m^2 s^-2]."""
    return inertial_prefactor * bulk_density * impactor_diameter**2 * speed_sq


def friction_unbounded(depth, bulk_density, impactor_diameter, friction_prefactor):
    """Lateral friction in an unbounded bed ``K_z rho g d z^2`` [N]."""
    return friction_prefactor * bulk_density * GRAVITY * impactor_diameter * depth**2


def friction_confined(depth, bulk_density, impactor_diameter, friction_prefactor, janssen_length):
    """Janssen-like friction near walls ``K_z rho g d lambda^2 exp(z / lambda)`` [N]."""
    return (friction_prefactor * bulk_density * GRAVITY * impactor_diameter
            * janssen_length**2 * jnp.exp(depth / janssen_length))


def tip_pressure(depth, bulk_density, impactor_diameter, tip_prefactor):
    """Hydrostatic-like pressure on the tip ``K_p rho g d^2 z`` [N] (off when K_p = 0)."""
    return tip_prefactor * bulk_density * GRAVITY * impactor_diameter**2 * depth


def weight(total_mass):
    """Weight ``m g`` of the moving impactor plus hammer [N]."""
    return total_mass * GRAVITY


def _safe_length(janssen_length, confined):
    # Double-where: the unused branch must not see lambda = inf, or its
    # gradient becomes inf * 0 = NaN.
    return jnp.where(confined, janssen_length, 1.0)


def quasi_static_resistance(depth, experiment: Experiment, prefactors: Prefactors, confined):
    """Velocity-independent resistance: friction (unbounded or confined) plus tip [N].

    Args:
        depth: tip depth z [m].
        experiment: set-up (uses rho, d).
        prefactors: K_z, lambda and K_p.
        confined: boolean, selects the Janssen-like law.
    """
    rho, d = experiment.bulk_density, experiment.impactor_diameter
    lam = _safe_length(prefactors.janssen_length, confined)
    unbounded = friction_unbounded(depth, rho, d, prefactors.friction)
    walls = friction_confined(depth, rho, d, prefactors.friction, lam)
    return jnp.where(confined, walls, unbounded) + tip_pressure(depth, rho, d, prefactors.tip)


def net_resistance(depth, speed_sq, experiment: Experiment, prefactors: Prefactors, confined,
                   include_weight: bool = False):
    """Total decelerating force on the impactor, drag + quasi-static - weight [N]."""
    drag = inertial_drag(speed_sq, experiment.bulk_density, experiment.impactor_diameter,
                         prefactors.inertial)
    force = drag + quasi_static_resistance(depth, experiment, prefactors, confined)
    if include_weight:
        force = force - weight(experiment.total_mass)
    return force


def can_stop(start_depth, experiment: Experiment, prefactors: Prefactors, confined,
             include_weight: bool = False):
    """Whether the bed can bring the impactor to rest below ``start_depth``.

    With the weight included, the quasi-static resistance at the start depth must
    exceed ``m g`` (otherwise the cylinder would sink on its own); without it, any
    positive friction or tip prefactor eventually stops it. Pure drag never does:
    ``v^2`` only decays exponentially.
    """
    resistive = (prefactors.friction > 0) | (prefactors.tip > 0)
    if not include_weight:
        return resistive
    at_rest = quasi_static_resistance(start_depth, experiment, prefactors, confined)
    return resistive & (at_rest > weight(experiment.total_mass))


__all__ = [
    "can_stop",
    "friction_confined",
    "friction_unbounded",
    "inertial_drag",
    "net_resistance",
    "quasi_static_resistance",
    "tip_pressure",
    "weight",
]
