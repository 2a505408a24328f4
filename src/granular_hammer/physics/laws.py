"""The quasi-static friction laws, in one table, and the forces built on them.

Each law is one :class:`FrictionLaw` entry of :data:`LAWS`: its force, the pieces its
closed form needs, the friction-only bound that brackets the root, and whether it
uses the Janssen length. An experiment selects its law by the entry's ``index``, an
integer that ``vmap`` carries like any other array (``law`` arguments below; ``True``
and ``False`` still read as the Janssen-like and the lateral law). Adding a law is
one entry here, its prior (:mod:`granular_hammer.inference.model`) and a CLI choice.

All forces are in newtons and oppose the downward motion of the impactor.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from granular_hammer.physics.parameters import GRAVITY, Experiment, Prefactors


class FrictionLaw(NamedTuple):
    """One quasi-static lateral friction law ``F(z) = K_z rho g d f(z)``.

    Attributes:
        name: the name used on the command line and in data files.
        index: its position in :data:`LAWS` (what an experiment's ``law`` holds).
        shape: ``f(z, lam)`` [m^2]: the force per ``K_z rho g d``.
        particular: the friction part of the particular solution of
            ``du/dz = -a u - b f(z)``: ``(z, b, a, lam) -> u_p`` [m^2 s^-2].
        friction_only: depth reached from ``start`` when friction alone absorbs the
            kinetic energy ``u / b`` (``u = v^2``), ``(start, work, lam) -> z`` with
            ``work = u / b`` [m^3]; the closed form's bracket and the friction-only oracle.
        uses_length: whether ``lam`` (the Janssen length) enters the law.
    """

    name: str
    index: int
    shape: Callable
    particular: Callable
    friction_only: Callable
    uses_length: bool


def _lateral_shape(z, lam):
    return z**2


def _lateral_particular(z, b, a, lam):
    ia = 1.0 / a
    return -b * ia * (z**2 - 2.0 * z * ia + 2.0 * ia**2)


def _lateral_friction_only(start, work, lam):
    # z^3 = z0^3 + 3 work
    return jnp.cbrt(start**3 + 3.0 * work)


def _janssen_shape(z, lam):
    return lam**2 * jnp.exp(z / lam)


def _janssen_particular(z, b, a, lam):
    return -b * lam**2 / (a + 1.0 / lam) * jnp.exp(z / lam)


def _janssen_friction_only(start, work, lam):
    # lam^3 (e^{z/lam} - e^{z0/lam}) = work, written so that e^{z0/lam} never overflows
    return start + lam * jnp.log1p(work / lam**3 * jnp.exp(-start / lam))


LATERAL = FrictionLaw("lateral", 0, _lateral_shape, _lateral_particular,
                      _lateral_friction_only, uses_length=False)
"""The paper's unbounded law ``K_z rho g d z^2``."""

JANSSEN = FrictionLaw("janssen", 1, _janssen_shape, _janssen_particular,
                      _janssen_friction_only, uses_length=True)
"""The paper's confined law ``K_z rho g d lambda^2 exp(z / lambda)`` (walls: ``ln N``)."""

LAWS: tuple[FrictionLaw, ...] = (LATERAL, JANSSEN)
"""Every law, in index order."""


def law_index(name: str) -> int:
    """The index of the law called ``name``."""
    for law in LAWS:
        if law.name == name:
            return law.index
    raise ValueError(f"unknown friction law {name!r}; known: "
                     + ", ".join(law.name for law in LAWS))


def select(law, values):
    """``values[law]`` elementwise: every law's value is computed and the experiment's
    picked (what ``lax.switch`` does under ``vmap`` anyway), so each entry must be
    finite on every input (see :func:`safe_length`)."""
    law = jnp.asarray(law)
    out = values[0]
    for k in range(1, len(values)):
        out = jnp.where(law == k, values[k], out)
    return out


def by_law(law, field: str, *args):
    """Evaluate the table's ``field`` for every law and pick the experiment's."""
    return select(law, [getattr(entry, field)(*args) for entry in LAWS])


def uses_length(law):
    """Whether the experiment's law uses the Janssen length."""
    return select(law, [jnp.asarray(entry.uses_length) for entry in LAWS])


def safe_length(janssen_length, law):
    """The Janssen length where the law uses it, 1 elsewhere. Double-where: a law
    that does not use it must not see ``lambda = inf``, or its gradient becomes
    ``inf * 0 = NaN``."""
    return jnp.where(uses_length(law), janssen_length, 1.0)


# Force laws [N] ----------------------------------------------------------------

def inertial_drag(speed_sq, bulk_density, impactor_diameter, inertial_prefactor):
    """Collisional drag ``K_v rho d^2 v^2`` [N], written in ``v^2`` [m^2 s^-2]."""
    return inertial_prefactor * bulk_density * impactor_diameter**2 * speed_sq


def friction(depth, bulk_density, impactor_diameter, friction_prefactor, janssen_length, law):
    """Lateral friction ``K_z rho g d f(z)`` of the experiment's law [N]."""
    lam = safe_length(janssen_length, law)
    return (friction_prefactor * bulk_density * GRAVITY * impactor_diameter
            * by_law(law, "shape", depth, lam))


def friction_unbounded(depth, bulk_density, impactor_diameter, friction_prefactor):
    """Lateral friction in an unbounded bed ``K_z rho g d z^2`` [N]."""
    return friction(depth, bulk_density, impactor_diameter, friction_prefactor, 1.0,
                    LATERAL.index)


def friction_confined(depth, bulk_density, impactor_diameter, friction_prefactor,
                      janssen_length):
    """Janssen-like friction near walls ``K_z rho g d lambda^2 exp(z / lambda)`` [N]."""
    return friction(depth, bulk_density, impactor_diameter, friction_prefactor,
                    janssen_length, JANSSEN.index)


def tip_pressure(depth, bulk_density, impactor_diameter, tip_prefactor):
    """Hydrostatic-like pressure on the tip ``K_p rho g d^2 z`` [N] (off when K_p = 0)."""
    return tip_prefactor * bulk_density * GRAVITY * impactor_diameter**2 * depth


def weight(total_mass):
    """Weight ``m g`` of the moving impactor plus hammer [N]."""
    return total_mass * GRAVITY


def quasi_static_resistance(depth, experiment: Experiment, prefactors: Prefactors, law):
    """Velocity-independent resistance: the law's friction plus the tip pressure [N]."""
    rho, d = experiment.bulk_density, experiment.impactor_diameter
    return (friction(depth, rho, d, prefactors.friction, prefactors.janssen_length, law)
            + tip_pressure(depth, rho, d, prefactors.tip))


def net_resistance(depth, speed_sq, experiment: Experiment, prefactors: Prefactors, law,
                   include_weight: bool = False):
    """Total decelerating force on the impactor, drag + quasi-static - weight [N]."""
    drag = inertial_drag(speed_sq, experiment.bulk_density, experiment.impactor_diameter,
                         prefactors.inertial)
    force = drag + quasi_static_resistance(depth, experiment, prefactors, law)
    if include_weight:
        force = force - weight(experiment.total_mass)
    return force


def can_stop(start_depth, experiment: Experiment, prefactors: Prefactors, law,
             include_weight: bool = False):
    """Whether the bed can bring the impactor to rest below ``start_depth``.

    Every law's friction grows with depth, so any positive friction or tip prefactor
    eventually stops the impactor without its weight; with the weight, the
    quasi-static resistance at the start depth must exceed ``m g`` (otherwise the
    cylinder would sink on its own). Pure drag never does: ``v^2`` only decays
    exponentially.
    """
    resistive = (prefactors.friction > 0) | (prefactors.tip > 0)
    if not include_weight:
        return resistive
    at_rest = quasi_static_resistance(start_depth, experiment, prefactors, law)
    return resistive & (at_rest > weight(experiment.total_mass))


__all__ = [
    "JANSSEN", "LATERAL", "LAWS", "FrictionLaw", "by_law", "can_stop", "friction",
    "friction_confined", "friction_unbounded", "inertial_drag", "law_index", "net_resistance",
    "quasi_static_resistance", "safe_length", "select", "tip_pressure", "uses_length", "weight",
]
