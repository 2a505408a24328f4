"""Facts taken from the paper, each defined once (no JAX: the data layer uses them).

* the gravitational acceleration used throughout;
* the confinement above which the walls change the law (its Fig. 4);
* the published estimates (A, B from its Fig. 3 fits, K_v/K_z = 0.4 +- 0.2, ...);
* the identification of the scaling amplitudes with the model's prefactors,
  ``A = sqrt(3 K_v / K_z)`` (``z_c / d = A v_i / sqrt(g d)``) and
  ``B = 2 sqrt(3) sqrt(K_v^3 / K_z)`` (``N_c = B rho v_i d^(5/2) / (m sqrt g)``),
  and its inverse ``K_v = B / (2 A)``, ``K_z = 3 K_v / A^2``.

The functions are plain arithmetic: they take floats, numpy or JAX arrays alike.
"""

from __future__ import annotations

GRAVITY = 9.81
"""Gravitational acceleration g [m s^-2]."""

CONFINED_ABOVE = 0.3
"""d/D from which the walls change the law (the paper's Fig. 4): the Janssen-like
friction is used from here on by ``--law auto``, ``plan`` and the phenomenology."""

RATIO = (0.4, 0.2)
"""The paper's K_v/K_z and its uncertainty."""

ESTIMATES = {"A": 1.1, "B": 15.0, "K_v/K_z": RATIO, "sqrt(K_v^3/K_z)": (4.0, 3.0),
             "K_v": 6.0, "K_z": 15.0}
"""The paper's estimates, for comparison (A, B from its Fig. 3 fits)."""

SQRT3 = 3.0 ** 0.5


def scaling_amplitudes(inertial, friction):
    """``(A, B)`` implied by the prefactors ``K_v``, ``K_z``."""
    return (3.0 * inertial / friction) ** 0.5, 2.0 * SQRT3 * (inertial**3 / friction) ** 0.5


def prefactors_from_amplitudes(a, b):
    """``(K_v, K_z)`` from the scaling amplitudes: ``K_v = B/(2A)``, ``K_z = 3 K_v/A^2``."""
    inertial = b / (2.0 * a)
    return inertial, 3.0 * inertial / a**2


__all__ = ["CONFINED_ABOVE", "ESTIMATES", "GRAVITY", "RATIO", "prefactors_from_amplitudes",
           "scaling_amplitudes"]
