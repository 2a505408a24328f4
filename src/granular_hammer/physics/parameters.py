"""Typed containers for one experiment's set-up and for the drag prefactors.

Conventions: SI units throughout, depth ``z`` positive downwards and measured
from the free surface to the tip of the impactor.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from granular_hammer.law_table import PARAMETERS
from granular_hammer.paper import CONFINED_ABOVE, GRAVITY
from granular_hammer.physics.array_types import Array, ScalarLike


class ImpactorCannotStopError(RuntimeError):
    """The resistance of the bed cannot bring the impactor to rest."""


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_positive(name: str, value, allow_inf: bool = False) -> None:
    if not _concrete(value):
        return
    arr = np.asarray(value, dtype=float)
    bad = ~(arr > 0) if allow_inf else ~((arr > 0) & np.isfinite(arr))
    if bool(np.any(bad)):
        raise ValueError(f"{name} must be {'> 0' if allow_inf else 'finite and > 0'}, got {value}")


class Experiment(eqx.Module):
    """Set-up of one hammering experiment (or a batch, with array fields).

    Attributes:
        impactor_diameter: outer diameter d of the cylinder [m].
        impactor_mass: mass m0 of the cylinder without the hammer [kg].
        hammer_mass: mass m_i of the dropped hammer [kg].
        drop_height: fall height h of the hammer [m].
        bulk_density: rho = phi rho_g of the bed [kg m^-3].
        container_diameter: D [m]; ``inf`` for an unbounded bed.
        initial_depth: tip depth z0 before the first blow [m].
    """

    impactor_diameter: Array
    impactor_mass: Array
    hammer_mass: Array
    drop_height: Array
    bulk_density: Array
    container_diameter: Array = eqx.field(default=math.inf)
    initial_depth: Array = eqx.field(default=0.05)

    def __check_init__(self):
        for name in ("impactor_diameter", "impactor_mass", "hammer_mass", "drop_height",
                     "bulk_density"):
            _check_positive(name, getattr(self, name))
        _check_positive("container_diameter", self.container_diameter, allow_inf=True)
        z0 = self.initial_depth
        if _concrete(z0) and bool(np.any(~(np.asarray(z0) >= 0) | ~np.isfinite(z0))):
            raise ValueError(f"initial_depth must be finite and >= 0, got {z0}")

    # Derived quantities -------------------------------------------------
    @property
    def total_mass(self) -> Array:
        """m = m0 + m_i, the mass set in motion by a blow [kg]."""
        return self.impactor_mass + self.hammer_mass

    @property
    def impact_energy(self) -> Array:
        """E = m_i g h [J]."""
        return self.hammer_mass * GRAVITY * self.drop_height

    @property
    def impact_velocity(self) -> Array:
        """v_i = sqrt(2 g h) m_i / m after a perfectly inelastic collision [m s^-1]."""
        return jnp.sqrt(2.0 * GRAVITY * self.drop_height) * self.hammer_mass / self.total_mass

    @property
    def confinement(self) -> Array:
        """d / D, zero for an unbounded bed [-]."""
        return self.impactor_diameter / self.container_diameter

    def inertial_length(self, inertial_prefactor: ScalarLike) -> Array:
        """L0 = m / (2 K_v rho d^2) [m]."""
        return self.total_mass / (2.0 * inertial_prefactor * self.bulk_density
                                  * self.impactor_diameter**2)

    def friction_time(self, inertial_prefactor: ScalarLike,
                      friction_prefactor: ScalarLike) -> Array:
        """T0 = sqrt(K_v d / (K_z g)) [s]."""
        return jnp.sqrt(inertial_prefactor * self.impactor_diameter
                        / (friction_prefactor * GRAVITY))

    def crossover_depth(self, inertial_prefactor: ScalarLike,
                        friction_prefactor: ScalarLike) -> Array:
        """z_c = sqrt(3) v_i T0, depth scale of the linear-to-N^(1/3) crossover [m]."""
        return math.sqrt(3.0) * self.impact_velocity * self.friction_time(
            inertial_prefactor, friction_prefactor)

    def crossover_impacts(self, inertial_prefactor: ScalarLike,
                          friction_prefactor: ScalarLike) -> Array:
        """N_c = sqrt(3) T0 v_i / L0, impact number of the crossover [-]."""
        return self.crossover_depth(inertial_prefactor, friction_prefactor) / self.inertial_length(
            inertial_prefactor)

    def bagnold_number(self, depth: ScalarLike, speed: ScalarLike) -> Array:
        """Ba = (d / z) v^2 / (g z), inertial over quasi-static resistance [-]."""
        return (self.impactor_diameter / depth) * speed**2 / (GRAVITY * depth)


class Prefactors(eqx.Module):
    """Dimensionless prefactors of the granular resistance (and the Janssen length).

    Attributes:
        inertial: K_v, inertial drag ``K_v rho d^2 v^2`` [-].
        friction: K_z, quasi-static friction ``K_z rho g d f(z)`` of the law [-]
            (``z^2`` unbounded, ``lambda^2 exp(z / lambda)`` confined).
        janssen_length: lambda, e-folding depth of the confined law [m]; only
            used where the confined law is selected.
        law_parameters: the law parameters by name (:data:`granular_hammer.law_table.
            PARAMETERS`: ``K_p`` of the tip pressure, ``n`` of the power law, ``beta`` of
            the history term, and any a registered law adds); one absent is at its
            neutral value, and a law reads only its own (and the tip, read by every law).

    Law parameters may also be given by name: ``Prefactors(6.0, 15.0, n=2.5)``.
    """

    inertial: Array
    friction: Array
    janssen_length: Array
    law_parameters: dict

    def __init__(self, inertial, friction, janssen_length=math.inf, law_parameters=None,
                 **named):
        values = dict(law_parameters or {})
        overlap = set(values) & set(named)
        if overlap:
            raise ValueError(f"law parameter(s) {sorted(overlap)} given twice")
        values.update(named)
        unknown = sorted(set(values) - set(PARAMETERS))
        if unknown:
            raise ValueError(f"unknown law parameter(s) {unknown}; known: "
                             + ", ".join(PARAMETERS))
        self.inertial, self.friction, self.janssen_length = inertial, friction, janssen_length
        self.law_parameters = values

    def __check_init__(self):
        _check_positive("inertial (K_v)", self.inertial)
        if _concrete(self.friction) and bool(np.any(~(np.asarray(self.friction) >= 0))):
            raise ValueError(f"friction (K_z) must be >= 0, got {self.friction}")
        _check_positive("janssen_length (lambda)", self.janssen_length, allow_inf=True)
        for name, value in self.law_parameters.items():
            if not _concrete(value):
                continue
            parameter = PARAMETERS[name]
            if not all(parameter.accepts(float(v)) for v in np.ravel(np.asarray(value, float))):
                raise ValueError(f"{name} ({parameter.description}) must be "
                                 f"{parameter.bounds_text()}, got {value}")

    def parameter(self, name: str):
        """The law parameter ``name``: its value, or its neutral value where absent."""
        value = self.law_parameters.get(name)
        return PARAMETERS[name].neutral if value is None else value

    @property
    def ratio(self) -> Array:
        """K_v / K_z [-]."""
        return self.inertial / self.friction


def _as_float_array(x) -> Array:
    return jnp.asarray(x, dtype=float)


def _stack(*values) -> Array:
    if all(_concrete(x) for x in values):  # one host array, not one device array per value
        return jnp.asarray(np.stack([np.asarray(x, dtype=float) for x in values]))
    return jnp.stack([_as_float_array(x) for x in values])


def stack_experiments(experiments: list[Experiment]) -> Experiment:
    """Stack single experiments into one batched :class:`Experiment` (leading axis)."""
    return jax.tree.map(_stack, *experiments)


__all__ = ["CONFINED_ABOVE", "GRAVITY", "Experiment", "ImpactorCannotStopError", "Prefactors",
           "stack_experiments"]
