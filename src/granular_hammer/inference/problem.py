"""A data set prepared for inference: padded arrays and a friction law per experiment.

:class:`Problem` is the one padded container of the package (experiments x impacts
with a mask). It is a JAX pytree whose static part is only what the compiled
programs read (the number of blows and whether any law uses the Janssen length): the
arrays are leaves, and the labels (experiment ids, model name, notes) are not part
of the tree at all, so compiled samplers and likelihoods are reused for every data
set of the same shape, whatever its ids (SBC, refits, a new campaign with the same
set-ups). Inside a compiled function the labels read ``None``/``()``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from granular_hammer.data.schema import Dataset
from granular_hammer.paper import CONFINED_ABOVE
from granular_hammer.physics.laws import JANSSEN, LATERAL

ModelName = Literal["unbounded", "confined", "auto"]
MODELS = ("unbounded", "confined", "auto")
"""How the friction law is chosen per experiment: ``unbounded`` the lateral z^2 law
everywhere; ``confined`` the Janssen-like law for every experiment in a finite
container (unbounded beds keep z^2); ``auto`` the Janssen-like law where
d/D >= :data:`~granular_hammer.paper.CONFINED_ABOVE`."""


@dataclass
class Problem:
    """A data set as arrays for the numpyro model.

    Attributes:
        experiments: batched :class:`~granular_hammer.physics.parameters.Experiment`.
        depth, mask: measured z_N [m] (0 where missing) and where measured,
            ``(experiments, impacts)``.
        law: friction-law index per experiment (:data:`~granular_hammer.physics.laws.LAWS`).
        container_index: per experiment, index into ``containers`` (-1: none).
        containers: distinct container diameters of Janssen-law experiments [m].
        confinement: d/D per experiment.
        n_impacts: blows to simulate (the largest impact number).
        experiment_ids, model, notes: labels (not part of the pytree).
        any_confined: whether any experiment uses the Janssen length.
    """

    experiments: object
    depth: jnp.ndarray
    mask: jnp.ndarray
    law: np.ndarray
    container_index: np.ndarray
    containers: np.ndarray
    confinement: np.ndarray
    n_impacts: int
    experiment_ids: tuple[str, ...] | None
    model: str | None
    any_confined: bool
    notes: tuple[str, ...] = ()

    @property
    def confined(self):
        """Where the Janssen-like law is used [bool]."""
        return self.law == JANSSEN.index


_LEAVES = ("experiments", "depth", "mask", "law", "container_index", "containers",
           "confinement")


def _flatten(problem: Problem):
    return tuple(getattr(problem, name) for name in _LEAVES), (problem.n_impacts,
                                                               problem.any_confined)


def _unflatten(static, children) -> Problem:
    n_impacts, any_confined = static
    return Problem(*children, n_impacts=n_impacts, experiment_ids=None, model=None,
                   any_confined=any_confined)


jax.tree_util.register_pytree_node(Problem, _flatten, _unflatten)


def law_of(confinement: np.ndarray, model: ModelName) -> np.ndarray:
    """The friction-law index per experiment for a ``model`` choice (see :data:`MODELS`)."""
    confinement = np.asarray(confinement, dtype=float)
    if model == "unbounded":
        janssen = np.zeros(confinement.shape, bool)
    elif model == "confined":
        janssen = confinement > 0
    elif model == "auto":
        janssen = confinement >= CONFINED_ABOVE
    else:
        raise ValueError(f"unknown model {model!r}; use {', '.join(MODELS)}")
    return np.where(janssen, JANSSEN.index, LATERAL.index)


def prepare(dataset: Dataset, model: ModelName = "auto") -> Problem:
    """Choose the friction law per experiment (see :data:`MODELS`) and pad the data."""
    ratio = dataset.confinement()
    law = law_of(ratio, model)
    confined = law == JANSSEN.index
    ids = dataset.experiment_ids
    notes = []
    if model == "confined" and not confined.any():
        raise ValueError("--model confined needs experiments with a container diameter")
    if model == "auto":
        notes.append(
            f"model auto: confined law for {int(confined.sum())} experiment(s) with d/D >= "
            f"{CONFINED_ABOVE} ({', '.join(np.asarray(ids)[confined]) or 'none'}),"
            f" unbounded law for {int((~confined).sum())}")
    experiments = dataset.experiment_batch()
    big_d = np.asarray(experiments.container_diameter, float)
    containers = np.unique(big_d[confined]) if confined.any() else np.zeros(0)
    index = np.full(len(ratio), -1)
    for k, value in enumerate(containers):
        index[confined & (big_d == value)] = k
    depth, mask = dataset.padded()
    return Problem(experiments, jnp.asarray(depth), jnp.asarray(mask), law, index, containers,
                   np.asarray(ratio, dtype=float), depth.shape[1], tuple(ids), model,
                   bool(confined.any()), tuple(notes))


__all__ = ["MODELS", "ModelName", "Problem", "law_of", "prepare"]
