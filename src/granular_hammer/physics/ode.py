"""The multi-impact model integrated with diffrax.

One blow is an ODE for the depth ``z`` in a coordinate of the kinetic energy, with
no time and no event: the rest depth is the value at the end of a fixed interval.
In the normalised energy ``s = v^2 / v_i^2`` (from 1 after the collision to 0 at
rest) it reads ``dz/ds = -m v_i^2 / (2 R(z, v_i^2 s))`` with ``R`` the net
resistance. When inertia dominates the start of a blow (weak friction), ``dz/ds``
behaves like ``1/s`` and fixed steps in ``s`` fail badly. We therefore integrate in
the logarithmic coordinate ``x`` defined by
``s = (F / A) expm1(x r)``, ``r = log1p(A / F)``, with ``A = K_v rho d^2 v_i^2``
and ``F`` the quasi-static resistance at the start depth: ``x`` runs from 1 to 0,
``dz/dx = -r L0 F e^{x r} / R`` is bounded by ``r L0`` (``L0`` the inertial length)
and is exactly constant for a constant friction. It tends to the ``s`` coordinate
when friction dominates.

A time-domain solve with a terminal :class:`diffrax.Event` at ``v = 0`` is provided
as an independent cross-check (:func:`time_domain_rest_depth`).
"""

from __future__ import annotations

from typing import Literal

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from granular_hammer.caches import cached
from granular_hammer.physics.closed_form import closed_form_rest_depth, quadrature_rest_depth
from granular_hammer.physics.impacts import (
    ImpactSeries,
    as_arrays,
    check_series,
    run_campaign,
    run_series,
)
from granular_hammer.physics.laws import (
    inertial_drag,
    net_resistance,
    quasi_static_resistance,
    weight,
)
from granular_hammer.physics.parameters import Experiment, Prefactors
from granular_hammer.physics.solvers import UnrolledERK
from granular_hammer.precision import require_float64


class SolverOptions(eqx.Module):
    """How each blow is integrated.

    Attributes:
        solver: a diffrax solver (default :class:`~granular_hammer.physics.solvers.UnrolledERK`
            with the Tsit5 tableau: 5th order explicit, stages written out; any diffrax
            solver such as ``diffrax.Tsit5()`` gives the same result, slower).
        steps: fixed steps per blow when ``adaptive`` is False; 16 reproduces the
            closed form to better than 1e-9 m over 125 blows at every corner of the
            paper's ranges (tests/test_model.py) and stays accurate down to
            K_z ~ 1e-6 (weak friction) where the energy coordinate itself fails.
        adaptive: use a PID controller with ``rtol``/``atol`` instead of fixed steps.
        rtol, atol: tolerances of the adaptive controller (atol in metres).
        max_steps: step budget per blow of the adaptive controller.
        adjoint: diffrax adjoint; ``RecursiveCheckpointAdjoint`` for reverse mode,
            ``diffrax.ForwardMode()`` for forward mode, ``DirectAdjoint`` for both.
        loop: ``"scan"`` (default) takes the fixed steps with the diffrax solver's own
            ``step`` inside a ``lax.scan`` (faster than ``diffeqsolve``'s loop, small
            to compile, forward and reverse differentiable); ``"diffeqsolve"`` runs
            them through :func:`diffrax.diffeqsolve`. Same arithmetic, same result.
            Adaptive stepping always uses ``diffeqsolve``.

    The weight of impactor and hammer is physics, not a solver option: it is the
    ``include_weight`` argument of :func:`impact_series` and :func:`campaign_series`.
    Where the weight nearly balances the resistance at rest, the first blows go deep
    and fixed steps lose accuracy (1e-7 m with 12 steps in the paper's lightest
    corner): use ``adaptive=True`` there.
    """

    solver: diffrax.AbstractSolver = UnrolledERK()
    steps: int = eqx.field(static=True, default=16)
    adaptive: bool = eqx.field(static=True, default=False)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-13)
    max_steps: int = eqx.field(static=True, default=4096)
    adjoint: diffrax.AbstractAdjoint = diffrax.RecursiveCheckpointAdjoint()
    loop: str = eqx.field(static=True, default="scan")

    def __check_init__(self):
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if self.loop not in ("scan", "diffeqsolve"):
            raise ValueError(f"loop must be 'scan' or 'diffeqsolve', got {self.loop!r}")


def forward_mode_options(options: SolverOptions) -> SolverOptions:
    """The same solve, set up for forward-mode autodiff: diffrax's Runge-Kutta stage
    loop as a plain ``lax`` loop (its default checkpointed loop is reverse-only) and
    the ``ForwardMode`` adjoint for ``diffeqsolve``."""
    solver = options.solver
    if hasattr(solver, "scan_kind"):
        solver = eqx.tree_at(lambda s: s.scan_kind, solver, "lax",
                             is_leaf=lambda x: x is None)
    return eqx.tree_at(lambda o: (o.solver, o.adjoint), options,
                       (solver, diffrax.ForwardMode()))


def _log_energy_coordinate(start_depth, experiment, prefactors, law, weight_factor):
    """Scales of the coordinate ``x``: drag at impact ``A`` [N], reference ``F`` [N], span ``r``."""
    drag = inertial_drag(experiment.impact_velocity**2, experiment.bulk_density,
                         experiment.impactor_diameter, prefactors.inertial)
    net_weight = weight_factor * weight(experiment.total_mass)
    at_start = quasi_static_resistance(start_depth, experiment, prefactors, law) - net_weight
    # At z0 = 0 the unbounded friction vanishes: take the reference a little deeper.
    offset = 0.1 * jnp.minimum(experiment.inertial_length(prefactors.inertial),
                               experiment.impactor_diameter)
    nearby = quasi_static_resistance(start_depth + offset, experiment, prefactors,
                                     law) - net_weight
    reference = jnp.where(at_start > 1e-3 * nearby, at_start, nearby)
    return drag, reference, jnp.log1p(drag / reference)


def _depth_rate(x, depth, args):
    # In x the energy is s = (F / A) expm1(x r), so the drag is A s = F expm1(x r) and
    # dz/dx = -(m v_i^2 / 2) (ds/dx) / R = -c e^{x r} / (F (e^{x r} - 1) + F_qs(z) - W)
    # with c = m v_i^2 F r / (2 A): one exponential per evaluation (e - 1 instead of
    # expm1 costs at most F * 1e-16 in a resistance of at least F).
    experiment, prefactors, law, net_weight, reference, span, scale = args
    growth = jnp.exp(x * span)
    resistance = (reference * (growth - 1.0)
                  + quasi_static_resistance(depth, experiment, prefactors, law) - net_weight)
    return -scale * growth / resistance


def _rate_args(start_depth, experiment, prefactors, law, weight_factor):
    """Everything the rate needs that is constant during one blow, computed once."""
    drag, reference, span = _log_energy_coordinate(start_depth, experiment, prefactors,
                                                   law, weight_factor)
    scale = 0.5 * experiment.total_mass * experiment.impact_velocity**2 * reference * span / drag
    net_weight = weight_factor * weight(experiment.total_mass)
    return experiment, prefactors, law, net_weight, reference, span, scale


_TERM = diffrax.ODETerm(_depth_rate)


def _stepped_rest_depth(options: SolverOptions):
    """Fixed steps of the diffrax solver in a ``lax.scan``, without ``diffeqsolve``'s loop
    machinery. (Unrolling the steps in Python compiled 4x slower for the same speed.)"""
    steps = options.steps
    solver = options.solver
    # The RK stage loop is checkpointed (reverse mode only) by default; an adjoint
    # other than RecursiveCheckpointAdjoint asks for forward mode too.
    if (not isinstance(options.adjoint, diffrax.RecursiveCheckpointAdjoint)
            and getattr(solver, "scan_kind", "") is None):
        solver = eqx.tree_at(lambda s: s.scan_kind, solver, "bounded",
                             is_leaf=lambda x: x is None)

    def one_impact(start_depth, experiment, prefactors, law, weight_factor):
        args = _rate_args(start_depth, experiment, prefactors, law, weight_factor)
        state = solver.init(_TERM, 1.0, 1.0 - 1.0 / steps, start_depth, args)

        def _step(carry, k):
            depth, state = carry
            t0, t1 = 1.0 - k / steps, 1.0 - (k + 1.0) / steps
            depth, _, _, state, _ = solver.step(_TERM, t0, t1, depth, args, state,
                                                made_jump=False)
            return (depth, state), None

        (depth, _), _ = jax.lax.scan(_step, (start_depth, state),
                                     jnp.arange(steps, dtype=float))
        return depth, jnp.array(True)

    return one_impact


@cached(maxsize=64)
def _diffrax_rest_depth(options: SolverOptions):
    """One-impact solver for ``options`` (cached: the function is a compilation key)."""
    if options.loop == "scan" and not options.adaptive:
        return _stepped_rest_depth(options)
    if options.adaptive:
        controller = diffrax.PIDController(rtol=options.rtol, atol=options.atol)
        dt0, max_steps = None, options.max_steps
    else:
        controller = diffrax.ConstantStepSize()
        dt0, max_steps = -1.0 / options.steps, options.steps

    def one_impact(start_depth, experiment, prefactors, law, weight_factor):
        solution = diffrax.diffeqsolve(
            _TERM, options.solver, t0=1.0, t1=0.0, dt0=dt0, y0=start_depth,
            args=_rate_args(start_depth, experiment, prefactors, law, weight_factor),
            stepsize_controller=controller, adjoint=options.adjoint, max_steps=max_steps,
            saveat=diffrax.SaveAt(t1=True), throw=False)
        ok = solution.result == diffrax.RESULTS.successful
        return solution.ys[-1], ok

    return one_impact


Method = Literal["diffrax", "closed_form", "quadrature"]
METHODS = ("diffrax", "closed_form", "quadrature")
"""One-blow solvers: the ODE integrated with diffrax (the integrator of record), the
closed form (laws with a particular solution), the same solution in integral form
with Gauss-Legendre quadrature (every law)."""


def one_impact_solver(method: Method, options: SolverOptions):
    """The one-blow function of a solver (``diffrax``, ``closed_form`` or ``quadrature``):
    ``(start_depth, experiment, prefactors, law, weight_factor) -> (depth, ok)``, a
    stable object (cached), as :func:`~granular_hammer.physics.impacts.run_series`
    needs for its compilation key."""
    if method == "diffrax":
        return _diffrax_rest_depth(options)
    if method == "closed_form":
        return closed_form_rest_depth
    if method == "quadrature":
        return quadrature_rest_depth
    raise ValueError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")


def rest_depth(start_depth, experiment: Experiment, prefactors: Prefactors, law=0,
               options: SolverOptions = SolverOptions(), include_weight: bool = False):
    """Rest depth z_N [m] after one blow that starts at ``start_depth`` [m] (diffrax).

    Returns ``(depth, solver_succeeded)``. Does not check that the impactor can stop;
    :func:`impact_series` does.
    """
    require_float64("rest_depth")
    weight_factor = 1.0 if include_weight else 0.0
    return _jit_call(_diffrax_rest_depth(options), jnp.asarray(start_depth, dtype=float),
                     as_arrays(experiment), as_arrays(prefactors),
                     jnp.asarray(law, dtype=int), jnp.asarray(weight_factor))


@eqx.filter_jit
def _jit_call(function, *args):
    return function(*args)


def impact_series(experiment: Experiment, prefactors: Prefactors, n_impacts: int,
                  law=0, options: SolverOptions = SolverOptions(),
                  method: Method = "diffrax", check: bool = True,
                  include_weight: bool = False) -> ImpactSeries:
    """Rest depths z_1..z_n of one experiment, a ``lax.scan`` over blows.

    Args:
        experiment: the set-up (scalars).
        prefactors: K_v, K_z, lambda, K_p.
        n_impacts: number of blows (static).
        law: index of the friction law (:data:`~granular_hammer.physics.laws.LAWS`;
            ``True`` reads as the Janssen-like law).
        options: integration options (diffrax method).
        method: ``"diffrax"`` (integrator of record) or ``"closed_form"``.
        check: in eager use, raise :class:`ImpactorCannotStopError` (or RuntimeError
            for a solver failure) instead of returning flagged results.
        include_weight: add the weight ``m g`` of impactor and hammer.

    Returns:
        :class:`ImpactSeries` with depths [m] and validity flags.
    """
    series = run_series(one_impact_solver(method, options), experiment, prefactors, n_impacts,
                        law, include_weight)
    return check_series(series) if check else series


def campaign_series(experiments: Experiment, prefactors: Prefactors, n_impacts: int,
                    law=0, options: SolverOptions = SolverOptions(),
                    method: Method = "diffrax", increment_factors=None,
                    include_weight: bool = False) -> ImpactSeries:
    """Series for a batch of experiments (``vmap``; prefactors shared or per experiment).

    Depth has shape ``(n_experiments, n_impacts)``; shorter measured series are
    masked by the caller. ``increment_factors`` ``(n_experiments, n_impacts)``
    multiplies each blow's increment (impact-to-impact scatter). Never raises:
    inspect ``ImpactSeries.valid``.
    """
    return run_campaign(one_impact_solver(method, options), experiments, prefactors,
                        n_impacts, law, include_weight, increment_factors)


def time_domain_rest_depth(start_depth, experiment: Experiment, prefactors: Prefactors,
                           law=0, include_weight: bool = False, rtol: float = 1e-12,
                           atol: float = 1e-14, max_steps: int = 100_000):
    """Rest depth [m] from ``m dv/dt = -R(z, v^2)`` in time, stopped by an event at v = 0.

    An independent cross-check of the energy-domain solve (Dopri8, adaptive), not
    meant for speed. Returns ``(depth, stop_time)``.
    """
    require_float64("time_domain_rest_depth")
    return _time_domain(jnp.asarray(start_depth, dtype=float), as_arrays(experiment),
                        as_arrays(prefactors), jnp.asarray(law, dtype=int),
                        include_weight, rtol, atol, max_steps)


@eqx.filter_jit
def _time_domain(start_depth, experiment, prefactors, law, include_weight, rtol, atol,
                 max_steps):
    weight_factor = 1.0 if include_weight else 0.0
    m, v_i = experiment.total_mass, experiment.impact_velocity

    def vector_field(t, y, args):
        z, v = y
        force = net_resistance(z, v**2, experiment, prefactors, law) - (
            weight_factor * weight(m))
        return jnp.stack([v, -force / m])

    def velocity(t, y, args, **kwargs):
        return y[1]

    scale = experiment.friction_time(prefactors.inertial, prefactors.friction) + (
        experiment.inertial_length(prefactors.inertial) / v_i)
    event = diffrax.Event(velocity, root_finder=optx.Newton(rtol=1e-12, atol=1e-14))
    solution = diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field), diffrax.Dopri8(), t0=0.0, t1=100.0 * scale,
        dt0=None, y0=jnp.stack([start_depth, v_i]),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        event=event, max_steps=max_steps)
    return solution.ys[-1, 0], solution.ts[-1]


__all__ = ["ImpactSeries", "SolverOptions", "campaign_series", "forward_mode_options",
           "impact_series", "rest_depth",
           "time_domain_rest_depth"]
