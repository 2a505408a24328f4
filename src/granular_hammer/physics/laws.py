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

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from granular_hammer.physics.parameters import GRAVITY, Experiment, Prefactors


class FrictionLaw(NamedTuple):
    """One quasi-static lateral friction law ``F(z) = K_z rho g d f(z)``.

    Attributes:
        name: the name used on the command line and in data files.
        index: its position in :data:`LAWS` (what an experiment's ``law`` holds).
        shape: ``f(z, lam, n, d)`` [m^2]: the force per ``K_z rho g d`` (``lam`` the
            Janssen length, ``n`` the exponent, ``d`` the impactor diameter; each law
            reads what it needs).
        particular: the friction part of the particular solution of
            ``du/dz = -a u - b f(z)``, ``(z, b, a, lam) -> u_p`` [m^2 s^-2], for the
            closed form; ``None`` where the law has none (then the diffrax integrator
            solves each blow).
        friction_only: depth reached from ``start`` when friction alone absorbs the
            kinetic energy ``u / b`` (``u = v^2``), ``(start, work, lam, n, d) -> z`` with
            ``work = u / b`` [m^3]: the closed form's bracket and the friction-only oracle.
        uses_length: whether ``lam`` (the Janssen length) enters the law.
        uses_exponent: whether ``n`` enters the law.
        infers_tip: whether inference adds the tip pressure ``K_p rho g d^2 z``.
        infers_hardening: whether inference multiplies blow N's friction by ``N^beta``
            (a bed that hardens, or softens, with the blows it has taken).
        description: one line for help texts and reports.
    """

    name: str
    index: int
    shape: Callable
    particular: Callable | None
    friction_only: Callable
    uses_length: bool = False
    uses_exponent: bool = False
    infers_tip: bool = False
    infers_hardening: bool = False
    description: str = ""

    @property
    def closed_form(self) -> bool:
        """Whether the one-blow closed form covers this law."""
        return self.particular is not None


def _lateral_shape(z, lam, n, d):
    return z**2


def _lateral_particular(z, b, a, lam):
    ia = 1.0 / a
    return -b * ia * (z**2 - 2.0 * z * ia + 2.0 * ia**2)


def _lateral_friction_only(start, work, lam, n, d):
    # z^3 = z0^3 + 3 work
    return jnp.cbrt(start**3 + 3.0 * work)


def _janssen_shape(z, lam, n, d):
    return lam**2 * jnp.exp(z / lam)


def _janssen_particular(z, b, a, lam):
    return -b * lam**2 / (a + 1.0 / lam) * jnp.exp(z / lam)


def _janssen_friction_only(start, work, lam, n, d):
    # lam^3 (e^{z/lam} - e^{z0/lam}) = work, written so that e^{z0/lam} never overflows
    return start + lam * jnp.log1p(work / lam**3 * jnp.exp(-start / lam))


def _positive_power(z, n):
    # z^n with a finite derivative in n at z = 0 (z log z there is 0, not NaN)
    positive = z > 0
    return jnp.where(positive, jnp.where(positive, z, 1.0) ** n, 0.0)


def _power_shape(z, lam, n, d):
    return d ** (2.0 - n) * _positive_power(z, n)


def _power_friction_only(start, work, lam, n, d):
    # d^(2-n) (z^(n+1) - z0^(n+1)) / (n+1) = work
    return (_positive_power(start, n + 1.0) + (n + 1.0) * work * d ** (n - 2.0)) ** (
        1.0 / (n + 1.0))


LATERAL = FrictionLaw("lateral", 0, _lateral_shape, _lateral_particular,
                      _lateral_friction_only,
                      description="the paper's unbounded law K_z rho g d z^2")
"""The paper's unbounded law ``K_z rho g d z^2``."""

JANSSEN = FrictionLaw("janssen", 1, _janssen_shape, _janssen_particular,
                      _janssen_friction_only, uses_length=True,
                      description="the paper's confined law K_z rho g d lambda^2 exp(z/lambda)")
"""The paper's confined law ``K_z rho g d lambda^2 exp(z / lambda)`` (walls: ``ln N``)."""

POWER = FrictionLaw("power", 2, _power_shape, None, _power_friction_only,
                    uses_exponent=True,
                    description="K_z rho g d^(3-n) z^n with n inferred (n = 2: lateral)")
"""A generic power law ``K_z rho g d^(3-n) z^n`` (Hill et al. 2005, Brzinski et al.
2013): scaled by ``d^(2-n)`` so that ``K_z`` keeps its meaning and ``n = 2`` is the
paper's law. No closed form with drag: the diffrax integrator solves each blow."""

LATERAL_TIP = FrictionLaw("lateral+tip", 3, _lateral_shape, _lateral_particular,
                          _lateral_friction_only, infers_tip=True,
                          description="lateral z^2 plus a tip pressure K_p rho g d^2 z")
"""The paper's law plus a tip pressure ``K_p rho g d^2 z`` (Seguin et al. 2018)."""

LATERAL_HARDENING = FrictionLaw(
    "lateral+hardening", 4, _lateral_shape, _lateral_particular, _lateral_friction_only,
    infers_hardening=True,
    description="lateral K_z N^beta rho g d z^2: the friction grows as N^beta with the blows")
"""The paper's law with a history term: blow ``N`` meets ``N^beta K_z rho g d z^2``.

Both of the paper's laws make the resistance a function of depth alone; a bed that
compacts (or dilates) under the blows resists more (or less) at the same depth after
more of them. ``beta`` is the exponent that
:func:`~granular_hammer.analysis.phenomenology.resistance_scaling` measures without the
model; ``beta = 0`` is the paper's law. Each blow keeps the closed form (its friction
is constant during the blow)."""

POWER_HARDENING = FrictionLaw(
    "power+hardening", 5, _power_shape, None, _power_friction_only, uses_exponent=True,
    infers_hardening=True,
    description="K_z N^beta rho g d^(3-n) z^n: the power law with the history term")
"""The power law with the history term: blow ``N`` meets ``N^beta K_z rho g
d^(3-n) z^n``, so that depth (``n``) and blows (``beta``) compete for the same
hardening, as in :func:`~granular_hammer.analysis.phenomenology.resistance_scaling`.
No closed form with drag: solved by quadrature or diffrax, like the power law."""

LAWS: tuple[FrictionLaw, ...] = (LATERAL, JANSSEN, POWER, LATERAL_TIP, LATERAL_HARDENING,
                                 POWER_HARDENING)
"""Every law, in index order."""

LAW_NAMES = tuple(law.name for law in LAWS)


def law_index(name: str) -> int:
    """The index of the law called ``name``."""
    for law in LAWS:
        if law.name == name:
            return law.index
    raise ValueError(f"unknown friction law {name!r}; known: " + ", ".join(LAW_NAMES))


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


def uses_exponent(law):
    """Whether the experiment's law uses the exponent n."""
    return select(law, [jnp.asarray(entry.uses_exponent) for entry in LAWS])


def has_closed_form(law):
    """Whether the closed form covers the experiment's law."""
    return select(law, [jnp.asarray(entry.closed_form) for entry in LAWS])


def safe_length(janssen_length, law):
    """The Janssen length where the law uses it, 1 elsewhere. Double-where: a law
    that does not use it must not see ``lambda = inf``, or its gradient becomes
    ``inf * 0 = NaN``."""
    return jnp.where(uses_length(law), janssen_length, 1.0)


def safe_exponent(exponent, law):
    """The exponent where the law uses it, 2 elsewhere."""
    return jnp.where(uses_exponent(law), exponent, 2.0)


def uses_hardening(law):
    """Whether the experiment's law has the history term ``N^beta``."""
    return select(law, [jnp.asarray(entry.infers_hardening) for entry in LAWS])


NEUTRAL = {"tip": 0.0, "exponent": 2.0, "hardening": 0.0}
"""The value of each law parameter at which a law reduces to the paper's lateral law."""


def law_parameters(law, tip=None, exponent=None, hardening=None):
    """Each experiment's K_p, n and beta from population values (``law`` broadcast
    against them): the value where the experiment's law has that parameter, the
    :data:`NEUTRAL` one elsewhere; ``None`` (a fit without it) stays ``None``."""
    flags = {"tip": [entry.infers_tip for entry in LAWS],
             "exponent": [entry.uses_exponent for entry in LAWS],
             "hardening": [entry.infers_hardening for entry in LAWS]}
    given = {"tip": tip, "exponent": exponent, "hardening": hardening}
    return tuple(None if value is None else
                 jnp.where(select(law, [jnp.asarray(f) for f in flags[name]]), value,
                           NEUTRAL[name])
                 for name, value in given.items())


def may_harden(law) -> bool:
    """Whether any law that can occur has the history term (static: from a
    :class:`LawChoice`'s ``used``; a bare index array could be any law). Where none
    does, the chains skip the per-blow factor (6-14 % of a lateral-law filter
    gradient)."""
    _, used = _indices(law)
    return any(LAWS[k].infers_hardening for k in used)


def hardening_factor(blow, hardening, law):
    """``N^beta`` of blow ``blow`` (1 for the first) where the law has the history term,
    exactly 1 elsewhere: the factor on the friction prefactor during that blow."""
    beta = jnp.where(uses_hardening(law), hardening, 0.0)
    return jnp.asarray(blow, dtype=float) ** beta


def at_blow(prefactors: Prefactors, blow, law) -> Prefactors:
    """The prefactors in force during blow ``blow`` (1 for the first): the friction
    times :func:`hardening_factor`; unchanged, bit for bit, for a law without it.
    (Every law with the history term reads it through here or through the filter's
    per-blow coefficient, whatever its shape: lateral+hardening, power+hardening.)"""
    if not may_harden(law):
        return prefactors
    factor = hardening_factor(blow, prefactors.hardening, law)
    return eqx.tree_at(lambda p: p.friction, prefactors, prefactors.friction * factor)


def shape(depth, janssen_length, exponent, impactor_diameter, law):
    """``f(z)`` of the experiment's law [m^2] (the friction per ``K_z rho g d``)."""
    return by_law(law, "shape", depth, safe_length(janssen_length, law),
                  safe_exponent(exponent, law), impactor_diameter)


# Force laws [N] ----------------------------------------------------------------

def inertial_drag(speed_sq, bulk_density, impactor_diameter, inertial_prefactor):
    """Collisional drag ``K_v rho d^2 v^2`` [N], written in ``v^2`` [m^2 s^-2]."""
    return inertial_prefactor * bulk_density * impactor_diameter**2 * speed_sq


def friction(depth, bulk_density, impactor_diameter, friction_prefactor, janssen_length, law,
             exponent=2.0):
    """Lateral friction ``K_z rho g d f(z)`` of the experiment's law [N]."""
    return (friction_prefactor * bulk_density * GRAVITY * impactor_diameter
            * shape(depth, janssen_length, exponent, impactor_diameter, law))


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
                     prefactors.exponent)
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
    "JANSSEN", "LATERAL", "LATERAL_HARDENING", "LATERAL_TIP", "LAWS", "LAW_NAMES", "POWER",
    "POWER_HARDENING", "FrictionLaw",
    "LawChoice", "as_law", "by_law", "law_choice",
    "can_stop", "friction", "friction_confined", "friction_unbounded", "has_closed_form",
    "inertial_drag", "law_index", "net_resistance", "quasi_static_resistance", "safe_exponent",
    "safe_length", "select", "shape", "tip_pressure", "uses_exponent", "uses_length", "weight",
    "at_blow", "hardening_factor", "may_harden", "uses_hardening",
]
