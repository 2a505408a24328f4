"""NUTS in whitened coordinates, one compiled loop per data shape.

The sampler runs numpyro's functional NUTS kernels (:func:`numpyro.infer.hmc.hmc`)
on ``x = x0 + L z``, where ``x`` is the flat vector of numpyro's unconstrained
parameters. Warm-up starts from the Laplace approximation (``x0`` the posterior
mode, ``L L^T`` the inverse Hessian there) and re-whitens twice from its own draws,
pooled over the chains: the mean and covariance of the second half of a phase,
shrunk towards the current whitening, give the next ``x0`` and ``L``. Each phase
adapts the step size; the metric in ``z`` stays the identity.

Why: the Laplace matrix, computed at the mode, is far too narrow for the spreads
of a hierarchy (on the replica the posterior of ``log tau_K_v`` is about 9 times
wider than the curvature at the mode says), so keeping it fixed made those
parameters mix slowly (bulk ESS 579 in 4 x 1000 draws). numpyro's own windowed
adaptation in the original coordinates either shrank directions known to 0.1 %
towards ``1e-3`` (5x more leapfrog steps) or, unregularised, returned a singular
matrix from its first 25-draw window (47 parameters); in the whitened coordinates
its first windows were still rank-deficient and sent warm-up to the tree-depth
limit. Pooling the chains and shrinking towards the Laplace whitening avoids both.

The data, ``x0`` and ``L`` are arguments of the compiled programs, not closures,
so one compilation serves every phase and every data set of the same shape. The
loop is called about ten times per run with a traced iteration count, with a
progress line in between: no host callback inside the loop (the persistent
compilation cache refuses programs with one), and a log file gets ten readable
lines per run instead of escape codes.
"""

from __future__ import annotations

import logging
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from numpyro.infer.hmc import hmc
from numpyro.infer.util import ParamInfo

from granular_hammer.caches import cached

log = logging.getLogger(__name__)
"""Progress of the sampler (INFO): the command line shows it on stderr, ``--quiet`` hides it."""

SEGMENTS = 10
"""Progress is reported about this many times per run (one compiled loop, called
repeatedly with a dynamic number of iterations)."""
PHASES = 3
"""Warm-up phases: the Laplace whitening, then twice re-whitened from the draws."""


class SamplerConfig(NamedTuple):
    """What the compiled sampler depends on besides the data's shapes (hashable)."""

    warmup: int
    draws: int
    target_accept: float = 0.9
    max_tree_depth: int = 8
    dense_mass: bool = True  # re-whiten with the full covariance (else its diagonal)
    adapt_mass: bool = True  # re-whiten between warm-up phases (else keep the Laplace one)


class Draws(NamedTuple):
    """Post-warm-up draws of every chain, leading axes ``(chain, draw)``."""

    x: np.ndarray  # unconstrained parameters, flat, (chain, draw, dim)
    diverging: np.ndarray
    num_steps: np.ndarray
    accept_prob: np.ndarray
    potential_energy: np.ndarray
    warmup_num_steps: np.ndarray  # leapfrog steps of the warm-up iterations
    step_size: np.ndarray  # adapted, per chain
    seconds: float  # wall clock of the sampling loop, compilation included


PHASE_FRACTIONS = (0.2, 1 / 3)
"""Shares of the warm-up of the first two phases (the third gets the rest): 30, 50
and 70 of 150 iterations. A short first phase in the Laplace whitening (its second
half, 15 iterations x 4 chains, re-whitens; on the replica, whose lambda/D direction
that whitening has off by 14-16, the draws per chain to converged stayed at
295-380), a longer second one in the corrected whitening, and the longest last,
where only the step size adapts: the fewest leapfrog steps to converged, and no
divergence, of the splits tried (the docs' design notes give the measurements)."""


def _phase_lengths(warmup: int) -> tuple[int, ...]:
    """Warm-up iterations per phase (:data:`PHASE_FRACTIONS`); the last one, the
    longest, ends with numpyro's final step-size averaging. Short warm-ups (under
    90) get one phase."""
    if warmup < 30 * PHASES:
        return (warmup,)
    first = round(PHASE_FRACTIONS[0] * warmup)
    second = round(PHASE_FRACTIONS[1] * warmup)
    return (first, second, warmup - first - second)


@cached(maxsize=16)
def _compiled(potential, config: SamplerConfig, buffer: int, chain_method: str):
    """``(init, advance)`` compiled for a potential ``potential(data, x)`` and a
    configuration, batched over chains with ``pmap`` (parallel) or ``vmap``.

    ``advance(state, n, ...)`` runs ``n <= buffer`` iterations (``n`` is traced:
    one compilation for every segment length) and returns the draws in buffers of
    ``buffer`` rows. Every warm-up phase starts the kernel anew with the same
    number of adaptation steps (numpyro's kernel keeps it in a closure)."""
    adapt_steps = _phase_lengths(config.warmup)[-1]

    def potential_fn_gen(data, x0, chol):
        return lambda z: potential(data, x0 + chol @ z)

    init_kernel, sample_kernel = hmc(potential_fn_gen=potential_fn_gen, algo="NUTS")

    def init(key, z0, energy0, grad0, step_size, data, x0, chol):
        # the potential and its gradient at the start come in (ParamInfo): the init
        # program then does not contain the likelihood, which is traced and compiled
        # once, in ``advance`` (it was traced and compiled here a second time)
        return init_kernel(
            ParamInfo(z0, energy0, grad0), adapt_steps, step_size=step_size,
            adapt_step_size=True,
            adapt_mass_matrix=False, dense_mass=False, target_accept_prob=config.target_accept,
            max_tree_depth=config.max_tree_depth, find_heuristic_step_size=False,
            model_args=(data, x0, chol), rng_key=key)

    def advance(state, n, data, x0, chol):
        def fields(state):
            return (state.z, state.diverging, state.num_steps, state.accept_prob,
                    state.potential_energy)

        buffers = tuple(jnp.zeros((buffer,) + jnp.shape(f), jnp.result_type(f))
                        for f in fields(state))

        def body(i, carry):
            state, buffers = carry
            state = sample_kernel(state, model_args=(data, x0, chol))
            return state, tuple(b.at[i].set(f) for b, f in zip(buffers, fields(state),
                                                               strict=True))

        return jax.lax.fori_loop(0, n, body, (state, buffers))

    if chain_method == "parallel":
        return (jax.pmap(init, in_axes=(0, 0, 0, 0, 0, None, None, None)),
                jax.pmap(advance, in_axes=(0, None, None, None, None)))
    return (jax.jit(jax.vmap(init, in_axes=(0, 0, 0, 0, 0, None, None, None))),
            jax.jit(jax.vmap(advance, in_axes=(0, None, None, None, None))))


@cached(maxsize=16)
def _value_and_grad(potential):
    return jax.jit(lambda data, x: jax.value_and_grad(lambda y: potential(data, y))(x))


START_EXCESS_NATS = 1000.0
"""A chain's jittered start may sit at most this far above the centre's potential (a
Gaussian's jitter of 0.5 adds about dim / 8); further out it is pulled in."""


class SamplerStartError(FloatingPointError):
    """The sampler's start has no finite potential: nothing to sample from."""


def _finite_starts(value_and_grad, data, x0, chol, z):
    """The chains' starts ``z`` (rows), each halved towards the centre ``x0`` until
    its potential is finite and within :data:`START_EXCESS_NATS` of the centre's (at
    most 40 halvings). On exact DEM depths (photo error near zero) a start 0.5 away
    in the Laplace whitening had a potential of 1e51 and every iteration diverged.
    Raises :class:`SamplerStartError` if the centre itself is not finite."""
    centre = float(value_and_grad(data, jnp.asarray(x0))[0])
    if not np.isfinite(centre):
        raise SamplerStartError(f"the posterior's potential at the sampler's start is "
                                f"{centre} (not finite): the mode search found no valid point")
    z = np.array(z, dtype=float)
    for row in z:
        for _ in range(40):
            value = float(value_and_grad(data, jnp.asarray(x0 + chol @ row))[0])
            if np.isfinite(value) and value <= centre + START_EXCESS_NATS:
                break
            row *= 0.5
        else:
            row[:] = 0.0
    return z


def _start_energies(value_and_grad, data, z, x0, chol):
    """Potential and its gradient in ``z`` at each chain's ``z`` (rows)."""
    energies, grads = [], []
    for row in np.asarray(z):
        value, grad = value_and_grad(data, jnp.asarray(x0 + chol @ row))
        energies.append(float(value))
        grads.append(chol.T @ np.asarray(grad, dtype=float))  # d/dz of V(x0 + L z)
    return jnp.asarray(energies), jnp.asarray(np.stack(grads))


def whitening_factor(covariance, cholesky=np.linalg.cholesky) -> np.ndarray:
    """``L`` with ``L L^T = covariance``: its Cholesky factor, or, where rounding makes
    that fail (a covariance spanning more than 1/eps, as the Laplace one does when a
    scale's curvature is huge, e.g. a photo error near zero on exact DEM depths:
    Cholesky gave NaN and the sampler ran every iteration on NaN), the eigenvector
    square root with every eigenvalue at least 1e-12 of the largest (a floor at
    1e-300 left a factor so ill-conditioned that re-expressing a chain's position in
    the next phase's coordinates threw it to a potential of 1e37). NUTS with an identity
    metric in ``z = L^-1 (x - x0)`` is the same for any such ``L`` (they differ by
    a rotation of ``z``). ``cholesky``: NumPy's (raises where it fails) or JAX's
    (NaN where it fails)."""
    try:
        chol = np.asarray(cholesky(covariance))
    except np.linalg.LinAlgError:
        chol = None
    if chol is not None and np.all(np.isfinite(chol)):
        return chol
    covariance = np.asarray(covariance, dtype=float)
    eigenvalues, vectors = np.linalg.eigh(np.where(np.isfinite(covariance), covariance, 0.0))
    floor = 1e-12 * max(float(np.max(np.abs(eigenvalues))), 1e-300)
    return vectors * np.sqrt(np.maximum(eigenvalues, floor))


def rewhiten(z, x0, chol, dense: bool = True):
    """New ``(x0, L)`` from draws ``z`` (n x dim, pooled over chains) in the current
    whitened coordinates: their mean and covariance, shrunk towards the current
    whitening (the identity in ``z``) with weight ``dim / (n + dim)``.

    Always, not only where a direction is far off: skipping it left the replica's
    lambda/D direction unwhitened (three times the draws) and gained nothing on clean
    data (the docs' design notes)."""
    z = np.asarray(z)
    n, dim = z.shape
    mean = z.mean(axis=0)
    cov = np.cov(z, rowvar=False).reshape(dim, dim) if n > 1 else np.eye(dim)
    if not dense:
        cov = np.diag(np.diag(cov))
    cov = (n * cov + dim * np.eye(dim)) / (n + dim)
    chol = np.asarray(chol)
    return np.asarray(x0) + chol @ mean, chol @ whitening_factor(cov)


class _Progress:
    def __init__(self, total: int, warmup: int, chains: int, method: str, show: bool):
        self.total, self.warmup, self.chains, self.method, self.show = (
            total, warmup, chains, method, show)
        self.done, self.shown = 0, 0
        self.started = time.perf_counter()

    def advance(self, n: int) -> None:
        self.done += n
        mark = self.done * SEGMENTS // self.total
        if self.show and mark > self.shown:
            self.shown = mark
            phase = "warm-up" if self.done <= self.warmup else "sampling"
            log.info(f"  NUTS {self.chains} chain(s) {self.method}: {self.done}/{self.total} "
                     f"iterations ({phase}), {time.perf_counter() - self.started:.0f} s")


def run_nuts(potential, data, x0, chol, config: SamplerConfig, chains: int, seed: int,
             chain_method: str = "vectorized", progress: bool = True,
             jitter: float = 0.5, more=None, max_draws: int | None = None,
             value_and_grad=None) -> Draws:
    """Sample ``exp(-potential(data, x))`` with NUTS in ``z = L^-1 (x - x0)``.

    Warm-up runs in phases (:func:`_phase_lengths`): the first in the given
    whitening, each next one re-whitened from the second half of the previous
    phase's draws, pooled over the chains run together (:func:`rewhiten`); each
    adapts the step size, and the draws use the median of the chains' step sizes.
    ``potential`` must be a hashable function (the compiled loop is cached on it).
    Chains start at ``z ~ N(0, jitter^2)`` around ``x0``, so that R-hat compares
    chains that did not start at one point.

    ``more``, if given, is called with the :class:`Draws` so far after the first
    ``config.draws`` per chain and after every extension; it returns how many more
    draws per chain to run (0: done). ``max_draws`` caps the draws per chain.
    ``value_and_grad(data, x)``: the potential and its gradient, compiled (default:
    ``jax.jit`` of ``potential``'s), for each chain's start of a phase.
    """
    if value_and_grad is None:
        value_and_grad = _value_and_grad(potential)
    total = config.warmup + config.draws
    buffer = math.ceil(total / SEGMENTS)
    key = jax.random.PRNGKey(seed)
    k_init, k_start = jax.random.split(key)
    x0, chol = np.asarray(x0, dtype=float), np.asarray(chol, dtype=float)
    dim = x0.size
    z_start = _finite_starts(value_and_grad, data, x0, chol,
                             jitter * np.asarray(jax.random.normal(k_start, (chains, dim))))
    keys = jax.random.split(k_init, chains * PHASES).reshape(PHASES, chains, -1)
    groups = ([slice(c, c + 1) for c in range(chains)] if chain_method == "sequential"
              else [slice(0, chains)])
    method = "vectorized" if chain_method == "sequential" else chain_method
    init, advance = _compiled(potential, config, buffer, method)
    phases = _phase_lengths(config.warmup)
    bar = _Progress(total, config.warmup, chains, chain_method, progress)

    def run(state, n, x0, chol):
        pieces = []
        while n > 0:
            m = min(n, buffer)
            state, out = jax.block_until_ready(advance(state, m, data, jnp.asarray(x0),
                                                       jnp.asarray(chol)))
            pieces.append([np.asarray(o)[:, :m] for o in out])
            bar.advance(m)
            n -= m
        return state, [np.concatenate([p[i] for p in pieces], axis=1) for i in range(5)]

    runs = []  # per group: [state, x0, chol, collected draws, warm-up steps]
    for group in groups:
        g_x0, g_chol = x0, chol
        z = z_start[group]
        width = z.shape[0]
        step = np.ones(width)
        warm_steps = []
        for k, length in enumerate(phases):
            energy0, grad0 = _start_energies(value_and_grad, data, z, g_x0, g_chol)
            state = init(keys[k][group], jnp.asarray(z), energy0, grad0, jnp.asarray(step),
                         data, jnp.asarray(g_x0), jnp.asarray(g_chol))
            state, out = run(state, length, g_x0, g_chol)
            warm_steps.append(out[2])
            step = np.asarray(state.adapt_state.step_size)
            if k < len(phases) - 1:
                x_now = g_x0 + np.asarray(state.z) @ g_chol.T
                if config.adapt_mass:
                    tail = out[0][:, length // 2:].reshape(-1, dim)
                    g_x0, g_chol = rewhiten(tail, g_x0, g_chol, config.dense_mass)
                z = np.linalg.solve(g_chol, (x_now - g_x0).T).T
        # One step size for the chains run together, the median of those adapted: a
        # chain's dual averaging is noisy, and the smallest cost steps for nothing
        # (the docs' design notes).
        common = np.full(width, np.median(np.asarray(state.adapt_state.step_size)))
        state = state._replace(adapt_state=state.adapt_state._replace(
            step_size=jnp.asarray(common)))
        state, out = run(state, config.draws, g_x0, g_chol)
        runs.append([state, g_x0, g_chol, [[g_x0 + out[0] @ g_chol.T, *out[1:]]],
                     np.concatenate(warm_steps, axis=1)])

    def draws_so_far() -> Draws:
        merged = [[np.concatenate([piece[i] for piece in r[3]], axis=1) for i in range(5)]
                  for r in runs]
        x, diverging, num_steps, accept, energy = (
            np.concatenate([m[i] for m in merged]) for i in range(5))
        warm = np.concatenate([r[4] for r in runs])
        step_size = np.concatenate([np.atleast_1d(np.asarray(r[0].adapt_state.step_size))
                                    for r in runs])
        return Draws(x, diverging, num_steps, accept, energy, warm, step_size,
                     time.perf_counter() - bar.started)

    done = config.draws
    while more is not None:
        extra = int(more(draws_so_far()))
        if max_draws is not None:
            extra = min(extra, max_draws - done)
        if extra <= 0:
            break
        bar.total += extra
        for r in runs:
            r[0], out = run(r[0], extra, r[1], r[2])
            r[3].append([r[1] + out[0] @ r[2].T, *out[1:]])
        done += extra
    return draws_so_far()


__all__ = ["Draws", "PHASES", "PHASE_FRACTIONS", "SEGMENTS", "START_EXCESS_NATS",
           "SamplerConfig", "SamplerStartError", "rewhiten", "run_nuts",
           "whitening_factor"]
