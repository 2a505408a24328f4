"""The friction laws' forces, evaluated per experiment.

The laws and the parameters they own are one table, :mod:`granular_hammer.law_table`
(readable without JAX; re-exported here). An experiment selects its law by the
entry's ``index``, an integer that ``vmap`` carries like any other array (``law``
arguments below); :class:`LawChoice` adds the laws that can occur, so that only those
are evaluated. A prefactors' ``law_parameters`` holds the law parameters by name;
:func:`law_values` gives each experiment the value its law reads (the neutral one
where its law does not own the parameter).

All forces are in newtons and oppose the downward motion of the impactor.
"""

from __future__ import annotations

from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from granular_hammer.law_table import (
    EXPONENT,
    HARDENING,
    JANSSEN,
    LATERAL,
    LATERAL_HARDENING,
    LATERAL_TIP,
    LAWS,
    PARAMETERS,
    POWER,
    POWER_HARDENING,
    TIP,
    FrictionLaw,
    LawParameter,
    law_index,
    law_named,
    law_names,
    register_law,
    unregister_law,
)
from granular_hammer.physics.parameters import GRAVITY, Experiment, Prefactors


class LawChoice:
    """An experiment's law index together with the laws that can occur (static).

    ``select`` and ``by_law`` given one evaluate only the laws in ``used``, instead of
    every entry of :data:`LAWS` (a campaign on one law computes one law, not four;
    the filter's gradient takes 40 % less, the docs' design notes). ``used`` must
    hold every index that ``index`` takes; it is part of the tree's structure, not a
    leaf (``index`` is the leaf that ``vmap`` batches). Built by :func:`law_choice`."""

    __slots__ = ("index", "used")

    def __init__(self, index, used: tuple[int, ...]):
        self.index, self.used = index, tuple(used)

    def __repr__(self) -> str:
        return f"LawChoice(index={self.index!r}, used={self.used})"


def _flatten_choice(choice: LawChoice):
    return (choice.index,), choice.used


jax.tree_util.register_pytree_node(
    LawChoice, _flatten_choice, lambda used, children: LawChoice(children[0], used))


def law_choice(law, used=None) -> LawChoice:
    """``law`` (indices) as a :class:`LawChoice` over ``used`` (default: the indices
    that occur in ``law``, which must then be concrete)."""
    if isinstance(law, LawChoice):
        return law
    if used is None:
        used = np.unique(np.asarray(law)).tolist()
    return LawChoice(jnp.asarray(law, dtype=int), tuple(sorted(int(k) for k in used)))


def as_law(law, n: int | None = None):
    """A law argument as an int index array (broadcast to ``(n,)`` if given), or the
    :class:`LawChoice` it is, with its index broadcast likewise."""
    if isinstance(law, LawChoice):
        index = law.index if n is None else jnp.broadcast_to(law.index, (n,))
        return LawChoice(index, law.used)
    law = jnp.asarray(law, dtype=int)
    return law if n is None else jnp.broadcast_to(law, (n,))


def _indices(law):
    """``(index array, laws that can occur)`` of a law argument."""
    if isinstance(law, LawChoice):
        return law.index, law.used
    return jnp.asarray(law), tuple(range(len(LAWS)))


def select(law, values):
    """``values[law]`` elementwise: the value of every law that can occur is computed
    and the experiment's picked (what ``lax.switch`` does under ``vmap`` anyway), so
    each such entry must be finite on every input (see :func:`safe_length`).
    ``values`` has one entry per law of :data:`LAWS` (only those that can occur are
    read); ``law`` is an index array or a :class:`LawChoice`."""
    index, used = _indices(law)
    out = values[used[0]]
    for k in used[1:]:
        out = jnp.where(index == k, values[k], out)
    return out


def by_law(law, field: str, *args):
    """Evaluate the table's ``field`` for every law that can occur and pick the
    experiment's; a law without that function (no closed form) gives NaN."""
    _, used = _indices(law)
    values = []
    for entry in LAWS:
        function = getattr(entry, field)
        if entry.index not in used:
            values.append(None)
        else:
            values.append(jnp.full(jnp.shape(args[0]), jnp.nan) if function is None
                          else function(*args))
    return select(law, values)


def uses_length(law):
    """Whether the experiment's law uses the Janssen length."""
    return select(law, [jnp.asarray(entry.uses_length) for entry in LAWS])


def owns(law, name: str):
    """Whether the experiment's law owns the parameter ``name`` [bool array]."""
    return select(law, [jnp.asarray(entry.owns(name)) for entry in LAWS])


def reads(law, name: str):
    """Whether the physics reads the parameter ``name`` under the experiment's law:
    where the law owns it, or everywhere for an ``every_law`` parameter (the tip)."""
    if PARAMETERS[name].every_law:
        return jnp.asarray(True)
    return owns(law, name)


def has_closed_form(law):
    """Whether the closed form covers the experiment's law."""
    return select(law, [jnp.asarray(entry.closed_form) for entry in LAWS])


def safe_length(janssen_length, law):
    """The Janssen length where the law uses it, 1 elsewhere. Double-where: a law
    that does not use it must not see ``lambda = inf``, or its gradient becomes
    ``inf * 0 = NaN``."""
    return jnp.where(uses_length(law), janssen_length, 1.0)


def law_values(law, values: Mapping):
    """Every registered parameter as the experiment's law reads it: the given value
    where the law reads it (:func:`reads`), the neutral one elsewhere and where none
    is given. Double-where, like :func:`safe_length`: a law never sees another law's
    value (a power law's ``n`` far from 2, say), so each entry stays finite."""
    out = {}
    for name, parameter in PARAMETERS.items():
        value = values.get(name)
        out[name] = (jnp.asarray(parameter.neutral, dtype=float) if value is None
                     else jnp.where(reads(law, name), value, parameter.neutral))
    return out


def owned_values(law, values: Mapping):
    """Per experiment, each parameter in ``values`` where the experiment's law owns it
    and its neutral value elsewhere (what inference gives each experiment from one
    population value); a ``None`` value (a fit without it) is left out."""
    return {name: jnp.where(owns(law, name), value, PARAMETERS[name].neutral)
            for name, value in values.items() if value is not None}


def may_harden(law) -> bool:
    """Whether any law that can occur has the history term (static: from a
    :class:`LawChoice`'s ``used``; a bare index array could be any law). Where none
    does, the chains skip the per-blow factor (6-14 % of a lateral-law filter
    gradient)."""
    _, used = _indices(law)
    return any(LAWS[k].owns(HARDENING.name) for k in used)


def hardening_factor(blow, prefactors: Prefactors, law):
    """``N^beta`` of blow ``blow`` (1 for the first) where the law has the history term,
    exactly 1 elsewhere: the factor on the friction prefactor during that blow."""
    beta = prefactors.law_parameters.get(HARDENING.name)
    if beta is None:
        return jnp.ones_like(jnp.asarray(blow, dtype=float))
    beta = jnp.where(owns(law, HARDENING.name), beta, 0.0)
    return jnp.asarray(blow, dtype=float) ** beta


def at_blow(prefactors: Prefactors, blow, law) -> Prefactors:
    """The prefactors in force during blow ``blow`` (1 for the first): the friction
    times :func:`hardening_factor`; unchanged, bit for bit, for a law without it.
    (Every law with the history term reads it through here or through the filter's
    per-blow coefficient, whatever its shape.)"""
    if not may_harden(law):
        return prefactors
    factor = hardening_factor(blow, prefactors, law)
    return eqx.tree_at(lambda p: p.friction, prefactors, prefactors.friction * factor)


def shape(depth, janssen_length, values: Mapping, impactor_diameter, law):
    """``f(z)`` of the experiment's law [m^2] (the friction per ``K_z rho g d``);
    ``values``: the law parameters by name (see :func:`law_values`)."""
    return by_law(law, "shape", depth, safe_length(janssen_length, law),
                  law_values(law, values), impactor_diameter)


# Force laws [N] ----------------------------------------------------------------

def inertial_drag(speed_sq, bulk_density, impactor_diameter, inertial_prefactor):
    """Collisional drag ``K_v rho d^2 v^2`` [N], written in ``v^2`` [m^2 s^-2]."""
    return inertial_prefactor * bulk_density * impactor_diameter**2 * speed_sq


def friction(depth, bulk_density, impactor_diameter, friction_prefactor, janssen_length, law,
             values: Mapping | None = None):
    """Lateral friction ``K_z rho g d f(z)`` of the experiment's law [N]."""
    return (friction_prefactor * bulk_density * GRAVITY * impactor_diameter
            * shape(depth, janssen_length, values or {}, impactor_diameter, law))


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
    return (friction(depth, rho, d, prefactors.friction, prefactors.janssen_length, law,
                     prefactors.law_parameters)
            + tip_pressure(depth, rho, d, prefactors.parameter(TIP.name)))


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
    resistive = (prefactors.friction > 0) | (prefactors.parameter(TIP.name) > 0)
    if not include_weight:
        return resistive
    at_rest = quasi_static_resistance(start_depth, experiment, prefactors, law)
    return resistive & (at_rest > weight(experiment.total_mass))


__all__ = [
    "EXPONENT", "HARDENING", "JANSSEN", "LATERAL", "LATERAL_HARDENING", "LATERAL_TIP", "LAWS",
    "PARAMETERS", "POWER", "POWER_HARDENING", "TIP", "FrictionLaw", "LawParameter",
    "LawChoice", "as_law", "by_law", "law_choice", "law_index", "law_named", "law_names",
    "register_law", "unregister_law",
    "can_stop", "friction", "friction_confined", "friction_unbounded", "has_closed_form",
    "inertial_drag", "law_values", "net_resistance", "owned_values", "owns",
    "quasi_static_resistance", "reads", "safe_length", "select", "shape", "tip_pressure",
    "uses_length", "weight", "at_blow", "hardening_factor", "may_harden",
]
