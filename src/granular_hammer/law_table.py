"""The friction laws and the parameters they own, in one table, readable without JAX.

A law is one :class:`FrictionLaw`: its shape ``f(z)`` (the friction per ``K_z rho g
d``), the pieces its closed form needs, the friction-only depth that brackets a blow's
root, whether it uses the Janssen length, and the :class:`LawParameter` entries it
owns (name, prior, neutral value, bounds, the ``simulate`` option). Everything else is
derived from the table: the command line's law choices and ``simulate`` options, the
numpyro sites and priors (:mod:`granular_hammer.inference.model`), the neutral value
a law without the parameter sees, the fields of :class:`~granular_hammer.physics.
parameters.Prefactors` and of the inference's per-series parameters, the plan's worlds,
``design`` and ``compare``. A new law is one :func:`register_law` call (see the docs'
model page and ``tests/test_new_law.py``, which defines one outside the package).

The table is read by the command line without importing JAX: the law functions reach
``jax.numpy`` through :data:`jnp`, which imports it on first use.

Every law function takes the law parameters as one mapping ``p`` from name to value,
holding every registered parameter (a law reads its own; the others are at their
neutral values).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple


class _LazyJaxNumpy:
    """``jax.numpy``, imported when a law function first runs (not when the table is read)."""

    def __getattr__(self, name):
        import jax.numpy

        return getattr(jax.numpy, name)


jnp = _LazyJaxNumpy()

PRIOR_KINDS = {"half-normal": 1, "normal": 2, "truncated-normal": 4}
"""Prior families of a law parameter and the numbers each takes: ``("half-normal",
scale)`` (sampled as ``|t|``, ``t ~ Normal(0, scale)``: smooth through the neutral 0),
``("normal", loc, scale)``, ``("truncated-normal", loc, scale, low, high)``."""


class LawParameter(NamedTuple):
    """One parameter that a law owns.

    Attributes:
        name: the key in a prefactors' ``law_parameters`` and the posterior's site
            (``K_p``, ``n``, ``beta``); a Python identifier.
        neutral: the value at which the law is the paper's (and what every experiment
            whose law lacks the parameter sees).
        prior: see :data:`PRIOR_KINDS`.
        bounds: ``(low, high)``, the values the physics accepts (``low`` excluded where
            ``low_open``).
        low_open: whether ``low`` itself is refused (an exponent must be > 0).
        option: the ``simulate`` option that sets it (``--kp`` for ``kp``).
        every_law: the physics reads it under every law, not only under those that own
            it (the tip pressure is a term of every resistance, 0 by default); inference
            still infers it only for the laws that own it.
        description: one line for help texts.
    """

    name: str
    neutral: float
    prior: tuple
    bounds: tuple[float, float] = (-math.inf, math.inf)
    low_open: bool = False
    option: str = ""
    every_law: bool = False
    description: str = ""

    def accepts(self, value: float) -> bool:
        """Whether the physics accepts ``value`` (a float)."""
        low, high = self.bounds
        above = value > low if self.low_open else value >= low
        return bool(above and value <= high and not math.isnan(value))

    def bounds_text(self) -> str:
        """``'>= 0 and <= inf'``: what :meth:`accepts`, in words."""
        low, high = self.bounds
        return f"{'>' if self.low_open else '>='} {low:g} and <= {high:g}"


class FrictionLaw(NamedTuple):
    """One quasi-static lateral friction law ``F(z) = K_z rho g d f(z)``.

    Attributes:
        name: the name used on the command line and in data files.
        shape: ``f(z, lam, p, d)`` [m^2]: the force per ``K_z rho g d`` (``lam`` the
            Janssen length, ``p`` the law parameters, ``d`` the impactor diameter).
        particular: the friction part of the particular solution of ``du/dz = -a u -
            b f(z)``, ``(z, b, a, lam, p, d) -> u_p`` [m^2 s^-2], for the closed form;
            ``None`` where the law has none (then quadrature or diffrax solve a blow).
        friction_only: depth reached from ``start`` when friction alone absorbs the
            kinetic energy, ``(start, work, lam, p, d) -> z`` with ``work = u / b``
            [m^3]: the closed form's bracket and the friction-only oracle.
        uses_length: whether ``lam`` (the Janssen length) enters the law.
        parameters: the parameters the law owns (inferred with it).
        description: one line for help texts and reports.
        index: its position in :data:`LAWS` (what an experiment's ``law`` holds), set
            by :func:`register_law`.
    """

    name: str
    shape: Callable
    particular: Callable | None
    friction_only: Callable
    uses_length: bool = False
    parameters: tuple[LawParameter, ...] = ()
    description: str = ""
    index: int = -1

    @property
    def closed_form(self) -> bool:
        """Whether the one-blow closed form covers this law."""
        return self.particular is not None

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    def owns(self, name: str) -> bool:
        """Whether the law owns (and inference infers) the parameter ``name``."""
        return name in self.parameter_names


# The parameters -----------------------------------------------------------------

TIP = LawParameter(
    "K_p", 0.0, ("half-normal", 5.0), bounds=(0.0, math.inf), option="kp", every_law=True,
    description="tip prefactor K_p of the tip pressure K_p rho g d^2 z")
"""The tip pressure's prefactor. Half-normal (0 allowed: the paper's law), scale 5: the
tip may carry the whole quasi-static resistance at a campaign's depths (tip/lateral =
K_p d / (K_z z), z ~ 2-5 d, K_z ~ 10)."""

EXPONENT = LawParameter(
    "n", 2.0, ("truncated-normal", 2.0, 0.5, 1.0, 8.0), bounds=(0.0, math.inf), low_open=True,
    option="exponent", description="exponent n of the power law (2: the paper's)")
"""The power law's exponent: normal around the paper's 2 (sd 0.5) on [1, 8]. 1 is a
pressure-like linear law (Katsuragi & Durian's spheres), the slender-body literature
finds 1-2.5 (Hill et al. 2005; Brzinski et al. 2013); the upper bound only keeps ``n``
finite and must not bind (the docs' design notes: one at 4 did, on the DEM campaign)."""

HARDENING = LawParameter(
    "beta", 0.0, ("normal", 0.0, 1.0), bounds=(-10.0, 10.0), option="hardening",
    description="history exponent beta: blow N meets N^beta times the friction")
"""The history term's exponent: normal around the paper's 0 (depth alone), sd 1 (over 30
blows beta = 1 is a friction 30 times larger at the same depth); a softening bed
(beta < 0) is allowed. Read by the chains as the per-blow factor ``N^beta``."""


# The laws' functions ---------------------------------------------------------------

def _lateral_shape(z, lam, p, d):
    return z**2


def _lateral_particular(z, b, a, lam, p, d):
    ia = 1.0 / a
    return -b * ia * (z**2 - 2.0 * z * ia + 2.0 * ia**2)


def _lateral_friction_only(start, work, lam, p, d):
    # z^3 = z0^3 + 3 work
    return jnp.cbrt(start**3 + 3.0 * work)


def _janssen_shape(z, lam, p, d):
    return lam**2 * jnp.exp(z / lam)


def _janssen_particular(z, b, a, lam, p, d):
    return -b * lam**2 / (a + 1.0 / lam) * jnp.exp(z / lam)


def _janssen_friction_only(start, work, lam, p, d):
    # lam^3 (e^{z/lam} - e^{z0/lam}) = work, written so that e^{z0/lam} never overflows
    return start + lam * jnp.log1p(work / lam**3 * jnp.exp(-start / lam))


def positive_power(z, n):
    """``z^n`` for ``z >= 0`` with a finite derivative in ``n`` at ``z = 0`` (``z log z``
    there is 0, not NaN)."""
    positive = z > 0
    return jnp.where(positive, jnp.where(positive, z, 1.0) ** n, 0.0)


def _power_shape(z, lam, p, d):
    n = p[EXPONENT.name]
    return d ** (2.0 - n) * positive_power(z, n)


def _power_friction_only(start, work, lam, p, d):
    # d^(2-n) (z^(n+1) - z0^(n+1)) / (n+1) = work
    n = p[EXPONENT.name]
    return (positive_power(start, n + 1.0) + (n + 1.0) * work * d ** (n - 2.0)) ** (
        1.0 / (n + 1.0))


# The table ---------------------------------------------------------------------------

LAWS: list[FrictionLaw] = []
"""Every registered law, in index order (the package's six, then any a user registers)."""

PARAMETERS: dict[str, LawParameter] = {}
"""Every registered law's parameters by name, in the order first registered."""


def register_law(law: FrictionLaw) -> FrictionLaw:
    """Add ``law`` to the table; returns it with its ``index``. A parameter may be owned
    by several laws (the same :class:`LawParameter`); two different parameters may not
    share a name, nor two laws a name."""
    if any(entry.name == law.name for entry in LAWS):
        raise ValueError(f"a friction law called {law.name!r} is already registered")
    for parameter in law.parameters:
        if not parameter.name.isidentifier():
            raise ValueError(f"law parameter name {parameter.name!r} is not an identifier")
        if parameter.prior[0] not in PRIOR_KINDS or (
                len(parameter.prior) != 1 + PRIOR_KINDS[parameter.prior[0]]):
            raise ValueError(f"law parameter {parameter.name!r}: prior {parameter.prior!r} is "
                             f"none of {', '.join(PRIOR_KINDS)} with its numbers")
        if not parameter.accepts(parameter.neutral):
            raise ValueError(f"law parameter {parameter.name!r}: neutral value outside its "
                             "bounds")
        known = PARAMETERS.get(parameter.name)
        if known is not None and known != parameter:
            raise ValueError(f"another law parameter is already called {parameter.name!r}")
    law = law._replace(index=len(LAWS))
    LAWS.append(law)
    for parameter in law.parameters:
        PARAMETERS.setdefault(parameter.name, parameter)
    return law


def unregister_law(name: str) -> None:
    """Remove a law that :func:`register_law` added after the package's own (a test's,
    or a session's trial law); the laws after it move up one index."""
    position = next((k for k, entry in enumerate(LAWS) if entry.name == name), None)
    if position is None:
        raise ValueError(f"no friction law called {name!r}")
    if position < len(BUILT_IN):
        raise ValueError(f"{name!r} is one of the package's laws and stays")
    del LAWS[position]
    LAWS[position:] = [entry._replace(index=k) for k, entry in
                       enumerate(LAWS[position:], start=position)]
    owned = {p.name for entry in LAWS for p in entry.parameters}
    for key in [key for key in PARAMETERS if key not in owned]:
        del PARAMETERS[key]


LATERAL = register_law(FrictionLaw(
    "lateral", _lateral_shape, _lateral_particular, _lateral_friction_only,
    description="the paper's unbounded law K_z rho g d z^2"))
"""The paper's unbounded law ``K_z rho g d z^2``."""

JANSSEN = register_law(FrictionLaw(
    "janssen", _janssen_shape, _janssen_particular, _janssen_friction_only, uses_length=True,
    description="the paper's confined law K_z rho g d lambda^2 exp(z/lambda)"))
"""The paper's confined law ``K_z rho g d lambda^2 exp(z / lambda)`` (walls: ``ln N``)."""

POWER = register_law(FrictionLaw(
    "power", _power_shape, None, _power_friction_only, parameters=(EXPONENT,),
    description="K_z rho g d^(3-n) z^n with n inferred (n = 2: lateral)"))
"""A generic power law ``K_z rho g d^(3-n) z^n`` (Hill et al. 2005, Brzinski et al.
2013): scaled by ``d^(2-n)`` so that ``K_z`` keeps its meaning and ``n = 2`` is the
paper's law. No closed form with drag: quadrature or diffrax solve each blow."""

LATERAL_TIP = register_law(FrictionLaw(
    "lateral+tip", _lateral_shape, _lateral_particular, _lateral_friction_only,
    parameters=(TIP,), description="lateral z^2 plus a tip pressure K_p rho g d^2 z"))
"""The paper's law plus a tip pressure ``K_p rho g d^2 z`` (Seguin et al. 2018)."""

LATERAL_HARDENING = register_law(FrictionLaw(
    "lateral+hardening", _lateral_shape, _lateral_particular, _lateral_friction_only,
    parameters=(HARDENING,),
    description="lateral K_z N^beta rho g d z^2: the friction grows as N^beta with the blows"))
"""The paper's law with a history term: blow ``N`` meets ``N^beta K_z rho g d z^2``.

Both of the paper's laws make the resistance a function of depth alone; a bed that
compacts (or dilates) under the blows resists more (or less) at the same depth after
more of them. ``beta`` is the exponent that
:func:`~granular_hammer.analysis.resistance.resistance_scaling` measures without the
model; ``beta = 0`` is the paper's law. Each blow keeps the closed form (its friction
is constant during the blow)."""

POWER_HARDENING = register_law(FrictionLaw(
    "power+hardening", _power_shape, None, _power_friction_only,
    parameters=(EXPONENT, HARDENING),
    description="K_z N^beta rho g d^(3-n) z^n: the power law with the history term"))
"""The power law with the history term: blow ``N`` meets ``N^beta K_z rho g
d^(3-n) z^n``, so that depth (``n``) and blows (``beta``) compete for the same
hardening. No closed form with drag: quadrature or diffrax, like the power law."""

BUILT_IN = tuple(LAWS)
"""The package's own laws."""


def law_names() -> tuple[str, ...]:
    """Every registered law's name, in index order."""
    return tuple(entry.name for entry in LAWS)


def open_law_names() -> tuple[str, ...]:
    """The laws of open beds: every law but those that use the Janssen length (which
    ``--model`` places)."""
    return tuple(entry.name for entry in LAWS if not entry.uses_length)


def law_named(name: str) -> FrictionLaw:
    """The registered law called ``name``."""
    for entry in LAWS:
        if entry.name == name:
            return entry
    raise ValueError(f"unknown friction law {name!r}; known: " + ", ".join(law_names()))


def law_index(name: str) -> int:
    """The index of the law called ``name``."""
    return law_named(name).index


def neutral_values() -> dict[str, float]:
    """Every registered parameter at its neutral value."""
    return {name: parameter.neutral for name, parameter in PARAMETERS.items()}


__all__ = ["BUILT_IN", "EXPONENT", "HARDENING", "JANSSEN", "LATERAL", "LATERAL_HARDENING",
           "LATERAL_TIP", "LAWS", "PARAMETERS", "POWER", "POWER_HARDENING", "PRIOR_KINDS",
           "TIP", "FrictionLaw", "LawParameter", "jnp", "law_index",
           "law_named", "law_names", "neutral_values", "open_law_names", "positive_power",
           "register_law", "unregister_law"]
