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

from granular_hammer import choices
from granular_hammer.data.schema import Dataset
from granular_hammer.paper import CONFINED_ABOVE
from granular_hammer.physics.laws import (
    JANSSEN,
    LATERAL,
    LAWS,
    PARAMETERS,
    LawChoice,
    law_choice,
    law_index,
)

ModelName = Literal["unbounded", "confined", "auto"]
MODELS = choices.MODELS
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
        law_parameters: names of the parameters that the laws in use own (each one
            population-level site: :data:`granular_hammer.law_table.PARAMETERS`).
        open_law: name of the law of the experiments without the Janssen-like law.
        laws_used: names of the laws some experiment uses.
        centre, centre_precision: per experiment, where one series on its own puts log
            (K_v, K_z) ``(experiments, 2)`` and the precision of that ``(experiments, 2,
            2)``; they shape the hierarchy's
            parameterisation, not the model (``None``: non-centred);
            ``centre_slope`` ``(experiments, 2)``: how the centre moves with log lambda/D
            (the no-pooling fit's conditional, so that the centres follow the shared
            Janssen ratio: ``None`` where no experiment is confined) and
            ``centre_log_ratio`` the log lambda/D at which ``centre`` holds. Set by
            :func:`~granular_hammer.inference.fit.run_mcmc`.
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
    law_parameters: tuple[str, ...] = ()
    open_law: str = LATERAL.name
    laws_used: tuple[str, ...] = (LATERAL.name,)
    centre: np.ndarray | None = None
    centre_precision: np.ndarray | None = None
    centre_slope: np.ndarray | None = None
    centre_log_ratio: np.ndarray | None = None

    @property
    def confined(self):
        """Where the Janssen-like law is used [bool]."""
        return self.law == JANSSEN.index

    @property
    def any_open(self) -> bool:
        """Whether some experiment uses an open-bed law (not the Janssen-like one)."""
        return any(name != JANSSEN.name for name in self.laws_used)

    @property
    def law_choice(self) -> LawChoice:
        """The law indices with the laws that occur (static): the likelihoods then
        evaluate only those laws (:class:`~granular_hammer.physics.laws.LawChoice`)."""
        return law_choice(self.law, [law_index(name) for name in self.laws_used])

    @property
    def closed_form(self) -> bool:
        """Whether the closed form covers every experiment's law (else diffrax solves)."""
        return all(entry.closed_form for entry in LAWS if entry.name in self.laws_used)

    @property
    def solver(self) -> str:
        """The one-blow solver that covers every experiment's law: the closed form,
        else its integral form by quadrature (the power law)."""
        return "closed_form" if self.closed_form else "quadrature"


_LEAVES = ("experiments", "depth", "mask", "law", "container_index", "containers",
           "confinement", "centre", "centre_precision", "centre_slope", "centre_log_ratio")


def _flatten(problem: Problem):
    static = (problem.n_impacts, problem.any_confined, problem.law_parameters,
              problem.open_law, problem.laws_used)
    return tuple(getattr(problem, name) for name in _LEAVES), static


def _unflatten(static, children) -> Problem:
    n_impacts, any_confined, law_parameters, open_law, laws_used = static
    *arrays, centre, centre_precision, centre_slope, centre_log_ratio = children
    return Problem(*arrays, n_impacts=n_impacts, experiment_ids=None, model=None,
                   any_confined=any_confined, law_parameters=law_parameters,
                   open_law=open_law, laws_used=laws_used, centre=centre,
                   centre_precision=centre_precision, centre_slope=centre_slope,
                   centre_log_ratio=centre_log_ratio)


jax.tree_util.register_pytree_node(Problem, _flatten, _unflatten)


def law_of(confinement: np.ndarray, model: ModelName, open_law: str = LATERAL.name
           ) -> np.ndarray:
    """The friction-law index per experiment for a ``model`` choice (see :data:`MODELS`):
    the Janssen-like law where ``model`` puts it, ``open_law`` elsewhere."""
    if open_law == JANSSEN.name:
        raise ValueError("the law of open beds cannot be the Janssen-like law (it needs a "
                         "container): use --model confined for that")
    open_index = law_index(open_law)
    confinement = np.asarray(confinement, dtype=float)
    if model == "unbounded":
        janssen = np.zeros(confinement.shape, bool)
    elif model == "confined":
        janssen = confinement > 0
    elif model == "auto":
        janssen = confinement >= CONFINED_ABOVE
    else:
        raise ValueError(f"unknown model {model!r}; use {', '.join(MODELS)}")
    return np.where(janssen, JANSSEN.index, open_index)


def prepare(dataset: Dataset, model: ModelName = "auto", law: str = LATERAL.name) -> Problem:
    """Choose the friction law per experiment (see :data:`MODELS`; ``law`` for the
    experiments that do not get the Janssen-like law) and pad the data."""
    open_law = law
    ratio = dataset.confinement()
    law = law_of(ratio, model, open_law)
    confined = law == JANSSEN.index
    ids = dataset.experiment_ids
    notes = []
    if model == "confined" and not confined.any():
        raise ValueError("--model confined needs experiments with a container diameter")
    if model == "auto":
        notes.append(
            f"model auto: confined law for {int(confined.sum())} experiment(s) with d/D >= "
            f"{CONFINED_ABOVE} ({', '.join(np.asarray(ids)[confined]) or 'none'}),"
            f" {open_law} law for {int((~confined).sum())}")
    experiments = dataset.experiment_batch()
    big_d = np.asarray(experiments.container_diameter, float)
    containers = np.unique(big_d[confined]) if confined.any() else np.zeros(0)
    index = np.full(len(ratio), -1)
    for k, value in enumerate(containers):
        index[confined & (big_d == value)] = k
    depth, mask = dataset.padded()
    used = [LAWS[k] for k in np.unique(law)]
    return Problem(experiments, jnp.asarray(depth), jnp.asarray(mask), law, index, containers,
                   np.asarray(ratio, dtype=float), depth.shape[1], tuple(ids), model,
                   bool(confined.any()), tuple(notes),
                   law_parameters=owned_parameters(used), open_law=open_law,
                   laws_used=tuple(entry.name for entry in used))


def owned_parameters(laws) -> tuple[str, ...]:
    """The names of the parameters that ``laws`` (table entries) own, in the table's
    order."""
    owned = {p.name for entry in laws for p in entry.parameters}
    return tuple(name for name in PARAMETERS if name in owned)


__all__ = ["MODELS", "ModelName", "Problem", "law_of", "owned_parameters", "prepare"]
