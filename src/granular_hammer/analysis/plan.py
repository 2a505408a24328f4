"""Design questions answered from a posterior: ``granular-hammer plan``.

* How many blows does this impactor need to reach depth X with this hammer and drop
  height?
* Which drop height reaches depth X in N blows?

Each posterior draw is a plausible world: the population prefactors, and for a
hierarchical fit a new bed preparation drawn around them (``log K ~ N(log K_pop,
tau)``), the impact-to-impact scatter of the fit (each blow's increment times
``exp(s eta)``) and, where the bed is confined, ``lambda = (lambda/D) D``. The
answer is simulated in every world (closed form, ``vmap`` over draws), so its
spread is the posterior predictive uncertainty: credible intervals are quantiles
over draws. For the drop height the scatter of each world is held fixed (common
random numbers) while the height is bisected: the depth after N blows then grows
monotonically with the height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from granular_hammer.data.schema import EXPERIMENT_FIELDS
from granular_hammer.inference import sites
from granular_hammer.paper import CONFINED_ABOVE
from granular_hammer.physics.laws import JANSSEN, LAWS, law_index
from granular_hammer.physics.ode import campaign_series
from granular_hammer.physics.parameters import Experiment, Prefactors
from granular_hammer.precision import enable_float64


@dataclass(frozen=True)
class Setup:
    """The planned experiment (SI units); ``container_diameter`` inf when unbounded."""

    impactor_diameter: float
    impactor_mass: float
    hammer_mass: float
    drop_height: float
    bulk_density: float
    container_diameter: float = math.inf
    initial_depth: float = 0.05

    @classmethod
    def from_row(cls, row) -> Setup:
        """The set-up of one row of a validated experiment table (a pandas Series)."""
        values = {field: float(row[column]) for column, field in EXPERIMENT_FIELDS.items()}
        if not math.isfinite(values["container_diameter"]):
            values["container_diameter"] = math.inf
        return cls(**values)

    @property
    def confinement(self) -> float:
        """d / D (0 when unbounded)."""
        return self.impactor_diameter / self.container_diameter

    def experiment(self, n: int, drop_height=None) -> Experiment:
        h = jnp.full(n, self.drop_height) if drop_height is None else jnp.asarray(drop_height)
        return Experiment(jnp.full(n, self.impactor_diameter), jnp.full(n, self.impactor_mass),
                          jnp.full(n, self.hammer_mass), h, jnp.full(n, self.bulk_density),
                          jnp.full(n, self.container_diameter), jnp.full(n, self.initial_depth))


@dataclass
class Worlds:
    """Per-draw prefactors for a new preparation, and the increment scatter."""

    inertial: np.ndarray
    friction: np.ndarray
    janssen_length: np.ndarray
    scatter: np.ndarray
    confined: bool
    include_weight: bool = False  # as in the fit the draws come from
    open_law: str = "lateral"  # the law where the bed is not confined
    # the open law's own parameters per draw, by name (K_p, n, beta, ...: the law table)
    law_parameters: dict = field(default_factory=dict)

    @property
    def law(self) -> int:
        return JANSSEN.index if self.confined else law_index(self.open_law)

    @property
    def n(self) -> int:
        return self.inertial.size


def posterior_worlds(posterior, setup: Setup, n_draws: int = 1000, seed: int = 0,
                     confinement_threshold: float = CONFINED_ABOVE,
                     law: str | None = None) -> Worlds:
    """Draws for a new experiment from an ArviZ posterior group (``idata.posterior``).

    The confined law is used when ``d/D >= confinement_threshold`` (as ``--model
    auto``); it needs ``lambda_over_D`` in the posterior (a fit that had confined
    experiments with ``--lambda janssen``). Elsewhere ``law`` (default: the law the
    fit used in open beds), with its K_p, n or beta from the posterior. A confined
    set-up's K_z is drawn around ``K_z_janssen`` where the fit has that population
    (``--kz-population per-law``), around ``K_z`` otherwise.
    """
    enable_float64()  # the package computes in float64 (granular_hammer.precision)
    law = law or posterior.attrs.get("open_law", "lateral")
    entry = LAWS[law_index(law)]
    rng = np.random.default_rng(seed)

    def flat(name):
        return np.asarray(posterior[name]).reshape(-1)

    total = flat(sites.K_V).size
    pick = rng.choice(total, size=min(n_draws, total), replace=False)
    confined = setup.confinement >= confinement_threshold
    # a fit with --kz-population per-law has the confined experiments' own population
    population_kz = (sites.K_Z_JANSSEN if confined and sites.K_Z_JANSSEN in posterior
                     else sites.K_Z)
    log_kv, log_kz = np.log(flat(sites.K_V)[pick]), np.log(flat(population_kz)[pick])
    if sites.TAU_K_V in posterior:  # a new preparation scatters around the population
        log_kv = log_kv + flat(sites.TAU_K_V)[pick] * rng.standard_normal(pick.size)
        log_kz = log_kz + flat(sites.TAU_K_Z)[pick] * rng.standard_normal(pick.size)
    scatter = flat(sites.SCATTER)[pick] if sites.SCATTER in posterior else np.zeros(pick.size)
    lam = np.ones(pick.size)
    if confined:
        if sites.LAMBDA_OVER_D not in posterior:
            raise ValueError(
                f"d/D = {setup.confinement:.2f} needs the confined law, but the posterior has "
                f"no {sites.LAMBDA_OVER_D} (fit a campaign with confined experiments, "
                "--lambda janssen)")
        lam = flat(sites.LAMBDA_OVER_D)[pick] * setup.container_diameter
    include_weight = bool(posterior.attrs.get("include_weight", 0))
    extra = {}
    for name in () if confined else entry.parameter_names:
        if name not in posterior:
            raise ValueError(f"the {law} law needs {name}, which this posterior does not "
                             f"have (fit with --law {law})")
        extra[name] = flat(name)[pick]
    return Worlds(np.exp(log_kv), np.exp(log_kz), lam, scatter, bool(confined), include_weight,
                  law, extra)


def depth_paths(setup: Setup, worlds: Worlds, n_impacts: int, noise, drop_height=None):
    factors = jnp.exp(jnp.asarray(worlds.scatter)[:, None] * noise)
    closed = LAWS[worlds.law].closed_form
    series = campaign_series(setup.experiment(worlds.n, drop_height),
                             Prefactors(jnp.asarray(worlds.inertial),
                                        jnp.asarray(worlds.friction),
                                        jnp.asarray(worlds.janssen_length),
                                        {name: jnp.broadcast_to(jnp.asarray(value), (worlds.n,))
                                         for name, value in worlds.law_parameters.items()}),
                             n_impacts, jnp.full(worlds.n, worlds.law),
                             method="closed_form" if closed else "quadrature",
                             increment_factors=factors,
                             include_weight=worlds.include_weight)
    return jnp.where(series.valid[:, None], series.depth, jnp.inf)


def impacts_to_reach(setup: Setup, worlds: Worlds, target_depth: float,
                     max_impacts: int = 2000, seed: int = 0) -> np.ndarray:
    """Blows needed to reach ``target_depth`` [m] in each world (``inf`` if more than
    ``max_impacts``)."""
    noise = jax.random.normal(jax.random.PRNGKey(seed), (worlds.n, max_impacts))
    depth = np.asarray(depth_paths(setup, worlds, max_impacts, noise))
    reached = depth >= target_depth
    first = np.argmax(reached, axis=1) + 1.0
    return np.where(reached.any(axis=1), first, np.inf)


def drop_height_for(setup: Setup, worlds: Worlds, target_depth: float, n_impacts: int,
                    bounds=(1e-3, 20.0), iterations: int = 45, seed: int = 0) -> np.ndarray:
    """Drop height [m] that brings each world to ``target_depth`` [m] after ``n_impacts``
    blows (bisection in log h; ``nan`` where even ``bounds[1]`` falls short)."""
    noise = jax.random.normal(jax.random.PRNGKey(seed), (worlds.n, n_impacts))

    @jax.jit
    def final_depth(h):
        return depth_paths(setup, worlds, n_impacts, noise, h)[:, -1]

    lo = np.full(worlds.n, math.log(bounds[0]))
    hi = np.full(worlds.n, math.log(bounds[1]))
    reachable = np.asarray(final_depth(jnp.exp(hi))) >= target_depth
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        deep = np.asarray(final_depth(jnp.exp(mid))) >= target_depth
        hi, lo = np.where(deep, mid, hi), np.where(deep, lo, mid)
    return np.where(reachable, np.exp(0.5 * (lo + hi)), np.nan)


def interval(values: np.ndarray, prob: float = 0.94) -> tuple[float, float, float]:
    """Median and central credible interval (``inf``/``nan`` entries count as beyond)."""
    v = np.where(np.isnan(values), np.inf, values)
    lo, mid, hi = np.quantile(v, [(1 - prob) / 2, 0.5, (1 + prob) / 2])
    return float(mid), float(lo), float(hi)


__all__ = ["Setup", "Worlds", "drop_height_for", "impacts_to_reach", "interval",
           "posterior_worlds"]
