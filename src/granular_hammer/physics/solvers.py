"""A diffrax solver for small ODEs: explicit Runge-Kutta with the stages written out.

diffrax's Runge-Kutta solvers run their stages in a loop (``eqxi.while_loop``) so
that any tableau, implicit stages and reverse-mode checkpointing fit one code
path. For a scalar ODE solved millions of times (one blow = a few steps) that
loop costs more than the arithmetic: every stage is a separate loop iteration
with its own small kernels. :class:`UnrolledERK` takes the Butcher tableau of
any diffrax explicit RK solver (Tsit5 by default) and writes the stages out as
straight-line code, which XLA fuses. Same tableau, same arithmetic: the result
agrees with the wrapped diffrax solver to rounding (tests/test_model.py), and it
is a :class:`diffrax.AbstractSolver`, so ``diffeqsolve`` (constant or adaptive
steps, any adjoint) accepts it as well.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import numpy as np


def _weighted_sum(weights, stages):
    """``sum_i w_i k_i`` over the non-zero weights (Python floats, unrolled)."""
    total = None
    for w, k in zip(np.asarray(weights, dtype=float), stages, strict=True):
        if w != 0.0:
            total = float(w) * k if total is None else total + float(w) * k
    return 0.0 if total is None else total


class UnrolledERK(diffrax.AbstractSolver):
    """Explicit Runge-Kutta from ``base``'s tableau, stages unrolled (ODE terms only).

    Attributes:
        base: a diffrax explicit Runge-Kutta solver whose tableau is used
            (``diffrax.Tsit5()``, ``diffrax.Dopri5()``, ``diffrax.Dopri8()``, ...).

    Dense output is linear between steps (the model only needs the end point).
    """

    base: diffrax.AbstractERK = eqx.field(default_factory=diffrax.Tsit5)
    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.LocalLinearInterpolation

    def __check_init__(self):
        tableau = getattr(self.base, "tableau", None)
        if not isinstance(tableau, diffrax.ButcherTableau) or tableau.implicit:
            raise ValueError(f"UnrolledERK needs an explicit Runge-Kutta solver, got {self.base!r}")

    def order(self, terms):
        return self.base.order(terms)

    def init(self, terms, t0, t1, y0, args):
        # The stage at t0, reused across steps when the tableau is FSAL.
        return terms.vf(t0, y0, args)

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        tableau = self.base.tableau
        # Stages as increments, the vector field times the term's own control:
        # diffeqsolve wraps the term when it integrates backwards in time, so the
        # vector field alone is not dy/dt there.
        control = terms.contr(t0, t1)
        h = t1 - t0
        if made_jump is False:
            f = solver_state
        elif made_jump is True:
            f = terms.vf(t0, y0, args)
        else:
            f = jax.lax.cond(made_jump, lambda: terms.vf(t0, y0, args), lambda: solver_state)
        stages = [terms.prod(f, control)]
        y_stage = y0
        for c, a in zip(np.asarray(tableau.c, dtype=float), tableau.a_lower, strict=True):
            y_stage = y0 + _weighted_sum(a, stages)
            f = terms.vf(t0 + float(c) * h, y_stage, args)
            stages.append(terms.prod(f, control))
        if tableau.ssal:  # the last stage is evaluated at the solution itself
            y1 = y_stage
        else:
            y1 = y0 + _weighted_sum(tableau.b_sol, stages)
        f1 = f if tableau.fsal else terms.vf(t1, y1, args)  # FSAL: last stage is at y1
        y_error = _weighted_sum(tableau.b_error, stages)
        return y1, y_error, dict(y0=y0, y1=y1), f1, diffrax.RESULTS.successful


__all__ = ["UnrolledERK"]
