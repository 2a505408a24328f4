"""The compiled pieces of one model on data of one shape (start, potential and its
gradient, the constraining maps), cached, and the constrained draws.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from granular_hammer.caches import register
from granular_hammer.compile_cache import identity, stored_jit
from granular_hammer.devices import AXIS, batch_mesh
from granular_hammer.inference.problem import Problem
from granular_hammer.inference.start import prior_only, start_function


def shape_key(problem: Problem):
    """Tree structure (with the static fields) and leaf shapes: what a compilation sees."""
    leaves, treedef = jax.tree.flatten(problem)
    return treedef, tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves)


class Layout(NamedTuple):
    """Where each sample site lies in the flat unconstrained vector, for host code:
    :meth:`unravel` and :meth:`ravel` in NumPy (JAX's ``ravel_pytree`` and its
    unravel, run eagerly, compiled a small program per reshape, split and
    concatenation; with the rest of the host code in NumPy an empty-cache fit compiled
    55 small programs instead of 115)."""

    names: tuple  # in the flat vector's order (the pytree's, sorted keys)
    shapes: tuple

    @property
    def size(self) -> int:
        return sum(math.prod(shape) for shape in self.shapes)

    def unravel(self, flat) -> dict:
        flat = np.asarray(flat)
        sizes = [math.prod(shape) for shape in self.shapes]
        pieces = np.split(flat, np.cumsum(sizes)[:-1], axis=-1)
        return {name: piece.reshape(flat.shape[:-1] + shape)
                for name, shape, piece in zip(self.names, self.shapes, pieces, strict=True)}

    def ravel(self, values: dict) -> np.ndarray:
        return np.concatenate([np.ravel(np.asarray(values[name], dtype=float))
                               for name in self.names])


class Potential(NamedTuple):
    """Compiled pieces of one model on data of one shape (see :func:`potential`)."""

    start: object  # problem -> flat unconstrained start (init_to_prior_bulk)
    unravel: object  # traced code's (JAX); host code uses layout
    layout: Layout
    energy: object  # (problem, x) -> potential energy (traced by the sampler)
    value_and_grad: object  # (problem, x) -> (potential, gradient)
    constrain: object  # (problem, x) -> constrained sample-site values
    constrain_all: object  # (problem, xs) -> sample sites and deterministics, per draw
    energies: object  # (problem, xs) -> potential energy of every row (importance sampling;
    # rows a multiple of the local devices, which share them)


_POTENTIALS: dict = {}
register(_POTENTIALS.clear)


def potential(model, problem: Problem) -> Potential:
    """The compiled pieces of ``model`` on data of ``problem``'s shape, cached on both:
    not on the sampler's seed, which reaches the sampler and the importance draws
    only (a new seed recompiled all five programs, about 5 s of a 9 s fit)."""
    from jax.flatten_util import ravel_pytree
    from numpyro.infer.util import constrain_fn, potential_energy

    key = (model, shape_key(problem))
    if key in _POTENTIALS:
        return _POTENTIALS[key]
    start_values = start_function(model)
    values = start_values(problem)
    # JAX's unravel depends on the shapes alone: take it from ravel_pytree traced
    # (eval_shape), not run op by op
    unravels = []

    def flat(v):
        ravelled, unravel_fn = ravel_pytree(v)
        unravels.append(unravel_fn)
        return ravelled

    jax.eval_shape(flat, values)
    unravel = unravels[0]
    names = tuple(values)
    layout = Layout(tuple(sorted(values)),  # a dict's leaves in JAX's order: sorted keys
                    tuple(np.shape(values[name]) for name in sorted(values)))

    def start(data):
        return ravel_pytree(start_values(data))[0]

    def energy(data, x):
        return potential_energy(model, (data,), {}, unravel(x))

    # each program on disk under the model's identity (the data's shapes and the
    # start's sites, hence unravel, follow from it and the arguments' shapes)
    origin = identity(model)

    def stored(fn):
        return stored_jit(fn, fn.__name__, origin)

    @stored
    def value_and_grad(data, x):
        return jax.value_and_grad(lambda y: energy(data, y))(x)

    @stored
    def constrain(data, x):
        values = constrain_fn(model, (data,), {}, unravel(x))
        return {k: v for k, v in values.items() if k in names}

    # With process noise every deterministic comes before the likelihood: the prior
    # alone gives them without tracing the filter (measurement noise needs the depths).
    prior = prior_only(model)
    deterministic_model = (prior if prior is not None
                           and model.keywords.get("noise") == "process" else model)

    @stored
    def constrain_all(data, xs):
        return jax.lax.map(lambda x: constrain_fn(deterministic_model, (data,), {},
                                                  unravel(x), return_deterministic=True),
                           xs, batch_size=256)

    def energies_here(data, xs):
        return jax.lax.map(lambda x: energy(data, x), xs, batch_size=100)

    # the rows split over the local devices (one per parallel chain: the cores on
    # CPU), each device its share on its own, as the predictive draws are
    mesh = batch_mesh()
    if mesh.devices.size > 1:
        from jax.sharding import PartitionSpec

        rows = PartitionSpec(AXIS)
        energies = stored_jit(jax.shard_map(energies_here, mesh=mesh,
                                            in_specs=(PartitionSpec(), rows), out_specs=rows,
                                            check_vma=False),
                              "energies", origin, mesh=mesh)
    else:
        energies = stored(energies_here)

    if len(_POTENTIALS) > 16:
        _POTENTIALS.clear()
    _POTENTIALS[key] = Potential(start, unravel, layout, energy, value_and_grad, constrain,
                                  constrain_all, energies)
    return _POTENTIALS[key]


CONSTRAIN_BLOCK = 2048
"""Rows per call of the compiled constraining map (padded): one compilation for every
number of draws (``draws="auto"`` otherwise recompiled it at every round)."""


def constrained(pot: Potential, problem: Problem, xs) -> dict:
    """Sample sites and deterministics of unconstrained draws ``xs`` (rows)."""
    xs = np.asarray(xs, dtype=float)
    pieces = []
    for begin in range(0, xs.shape[0], CONSTRAIN_BLOCK):
        block = xs[begin:begin + CONSTRAIN_BLOCK]
        rows = block.shape[0]
        padded = np.concatenate([block, np.repeat(block[-1:], CONSTRAIN_BLOCK - rows, axis=0)])
        out = pot.constrain_all(problem, jnp.asarray(padded))
        pieces.append({k: np.asarray(v)[:rows] for k, v in out.items()})
    return {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}


__all__ = ["CONSTRAIN_BLOCK", "Layout", "Potential", "constrained", "potential", "shape_key"]
