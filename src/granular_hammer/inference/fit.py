"""Fitting a campaign: settings, the Laplace start, NUTS, and ``infer``.

Float64 throughout: :func:`infer` calls :func:`granular_hammer.enable_float64`.
The model is :mod:`granular_hammer.inference.model`; the sampler
:mod:`granular_hammer.inference.sampling`; the conversion of its draws to ArviZ,
the summary and the verdict :mod:`granular_hammer.inference.posterior`.
"""

from __future__ import annotations

import functools
import math
import sys
from dataclasses import dataclass, replace
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from numpyro.infer import init_to_median

from granular_hammer import choices
from granular_hammer.data.schema import Dataset
from granular_hammer.inference import sampling, sites
from granular_hammer.inference.model import Priors, bound_model, campaign_model, splits_friction
from granular_hammer.inference.problem import ModelName, Problem, prepare
from granular_hammer.precision import enable_float64

R_HAT_TARGET = 1.01
"""A converged run has R-hat at most this for every judged variable ..."""
ESS_TARGET = 400
"""... and bulk and tail ESS at least this: the verdict's rule
(:meth:`~granular_hammer.inference.posterior.Diagnostics.ok`), and the rule that
``draws="auto"`` draws until."""


@dataclass
class InferenceSettings:
    """Sampler settings (see ``granular-hammer infer --help``)."""

    chains: int = choices.SAMPLING["infer"].chains
    # 150 warm-up iterations in phases of 30, 50 and 70 (sampling.PHASE_FRACTIONS):
    # measured 2026-12-16 on 10 fits (three regimes, DEM data, replica; seeds 0, 1),
    # 15 % fewer leapfrog steps to converged than 3 x 67 and no divergence (3 x 67
    # had 4 on the DEM data, 3 x 50 5); 300 took 20-40 % more than 200
    warmup: int = choices.SAMPLING["infer"].warmup
    # per chain; "auto": until the targets below hold
    draws: int | Literal["auto"] = choices.SAMPLING["infer"].draws
    max_draws: int = choices.MAX_DRAWS  # per chain, the cap of draws="auto"
    ess_target: int = ESS_TARGET  # draws="auto": bulk and tail ESS of every judged variable
    seed: int = choices.SAMPLING["infer"].seed
    model: ModelName = "auto"  # how the law is chosen per experiment (problem.MODELS)
    hierarchical: bool = True
    # parameterisation of the hierarchy (the same model): auto (data-centred where the
    # series agree within their precision, see choose_parameterisation), data-centred,
    # classic (K_z centred, K_v non-centred)
    hierarchy: Literal["auto", "data-centred", "classic"] = "auto"
    lambda_mode: Literal["janssen", "free"] = "janssen"
    # shared: one population K_z for every experiment (the paper's premise); per-law:
    # the Janssen-law experiments scatter around their own K_z_janssen (model.py)
    friction_population: Literal["shared", "per-law"] = "shared"
    solver: str = "auto"  # auto (closed form where it exists, else quadrature), closed_form,
    # quadrature (the closed form's solution in integral form, every law), diffrax
    law: str = "lateral"  # friction law of the experiments without the Janssen-like law
    dense_mass: bool = True
    adapt_mass: bool = True  # in coordinates whitened by the Laplace covariance
    target_accept: float = choices.TARGET_ACCEPT
    # A fit with divergences at target_accept is sampled once more, from the same start,
    # at this target (smaller steps), and keeps those draws; the notes say so. None, or
    # not above target_accept: never. Measured 2026-12-17 on the DEM campaign's
    # leave-future-out refit (lateral+hardening, 7 series, first half): 101 divergences
    # of 4800 at 0.9 (26.6 leapfrog steps per iteration), 2 of 3336 at 0.95 (46.7), 3
    # of 4192 at 0.99 (94.7, the rest in the far tail of tau_K_z). It is no cure for a
    # funnel: the paper's law's refit, divergent at small tau_K_z, went from 6 of 1000
    # to 14 (2 chains x 500; README)
    retry_target_accept: float | None = choices.RETRY_TARGET_ACCEPT
    progress_bar: bool = True
    chain_method: str = "parallel"  # vectorized where there are fewer devices than chains
    noise: Literal["measurement", "process"] = "process"
    include_weight: bool = False  # add the weight m g of impactor and hammer (physics)


def solver_for(settings: InferenceSettings, problem: Problem | None = None) -> str:
    """The one-blow solver of a fit: ``settings.solver``, where ``auto`` is the closed
    form unless some experiment's law has none (the power law: its solution in
    integral form, by quadrature)."""
    if settings.solver != "auto":
        if settings.solver == "closed_form" and problem is not None and not problem.closed_form:
            raise ValueError(f"the {problem.open_law} law has no closed form: use --solver "
                             "quadrature, diffrax or auto")
        return settings.solver
    return "closed_form" if problem is None else problem.solver


def _model_of(settings: InferenceSettings, priors: Priors, problem: Problem | None = None):
    return bound_model(priors, "partial" if settings.hierarchical else "complete",
                       settings.lambda_mode,
                       solver_for(settings, problem), settings.noise, True,
                       settings.include_weight, settings.friction_population)


def _shape_key(problem: Problem):
    """Tree structure (with the static fields) and leaf shapes: what a compilation sees."""
    leaves, treedef = jax.tree.flatten(problem)
    return treedef, tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves)


class _Potential(NamedTuple):
    """Compiled pieces of one model on data of one shape (see :func:`_potential`)."""

    start: object  # problem -> flat unconstrained start (init_to_prior_bulk)
    unravel: object
    energy: object  # (problem, x) -> potential energy (traced by the sampler)
    value_and_grad: object  # (problem, x) -> (potential, gradient)
    constrain: object  # (problem, x) -> constrained sample-site values
    constrain_all: object  # (problem, xs) -> sample sites and deterministics, per draw


_POTENTIALS: dict = {}


def _exact_median(fn):
    """The median of the model's prior distributions where it has a formula (None
    otherwise)."""
    import numpyro.distributions as dist

    if isinstance(fn, dist.ExpandedDistribution):
        inner = _exact_median(fn.base_dist)
        return None if inner is None else jnp.broadcast_to(inner, fn.shape())
    if isinstance(fn, (dist.Normal, dist.MultivariateNormal)):
        return jnp.broadcast_to(fn.loc, fn.shape())
    if isinstance(fn, dist.LogNormal):
        return jnp.broadcast_to(jnp.exp(fn.loc), fn.shape())
    if isinstance(fn, dist.HalfNormal):
        return jnp.broadcast_to(0.6744897501960817 * fn.scale, fn.shape())
    return None


def init_to_prior_bulk(site=None):
    """numpyro init strategy: prior medians, exact where the distribution has a
    formula for its median (normal, log-normal, half-normal, multivariate normal:
    every site of the campaign model but the power law's exponent), numpyro's median
    of 15 prior draws otherwise; except that a signed scale starts at half its prior
    sd instead of its median 0, where its gradient vanishes by symmetry and the mode
    search would never leave it (a spread of exactly zero). Exact medians make the
    start independent of the seed and keep random-number generation out of the
    compiled start (its compilation took 0.7-0.9 s per model)."""
    if site is None:
        return functools.partial(init_to_prior_bulk)  # numpyro expects a partial
    if site["type"] == "sample" and not site["is_observed"]:
        fn = site["fn"]
        if site["name"].endswith("_signed"):
            return jnp.broadcast_to(0.5 * fn.scale, fn.shape())
        median = _exact_median(fn)
        if median is not None:
            return median
    return init_to_median(site)


def _prior_only(model):
    """The campaign model without its likelihood (the same latent sites and
    deterministics, in the same order; the measurement-noise model also lacks its
    ``depth_model``), or None for a model that has no such switch."""
    if isinstance(model, functools.partial) and model.func is campaign_model:
        return functools.partial(model.func, *model.args,
                                 **{**model.keywords, "likelihood": False})
    return None


def _start_function(model, seed: int):
    """``start(data)``: the unconstrained start of every latent sample site
    (:func:`init_to_prior_bulk`), as numpyro's ``initialize_model`` finds it on its
    first try, but compiled: eagerly, ``initialize_model`` ran the model op by op
    (about 170 small compilations, 5-16 s per fit); compiled, the likelihood is dead
    code. A function of the data, not a constant of the cached potential: the
    data-centred prior of ``eps_K`` depends on each data set's centres (a start
    cached from the first data set of a shape sent a later fit's mode search to a
    bad point, and its warm-up to the tree-depth limit)."""
    from numpyro.distributions import biject_to
    from numpyro.handlers import seed as seeded
    from numpyro.handlers import substitute, trace

    model = _prior_only(model) or model

    @jax.jit
    def start(data):
        key = jax.random.split(jax.random.PRNGKey(seed))[1]  # initialize_model's first key
        model_trace = trace(substitute(seeded(model, key), substitute_fn=init_to_prior_bulk())
                            ).get_trace(data)
        return {name: biject_to(site["fn"].support).inv(site["value"])
                for name, site in model_trace.items()
                if site["type"] == "sample" and not site["is_observed"]
                and not site["fn"].support.is_discrete}

    return start


def unconstrained_start(model, problem: Problem, seed: int) -> dict:
    """The start of every latent site on ``problem`` (see :func:`_start_function`)."""
    return _start_function(model, seed)(problem)


def _potential(model, problem: Problem, seed: int) -> _Potential:
    from jax.flatten_util import ravel_pytree
    from numpyro.infer.util import constrain_fn, potential_energy

    key = (model, seed, _shape_key(problem))
    if key in _POTENTIALS:
        return _POTENTIALS[key]
    start_values = _start_function(model, seed)
    values = start_values(problem)
    _, unravel = ravel_pytree(values)
    names = tuple(values)

    def start(data):
        return ravel_pytree(start_values(data))[0]

    def energy(data, x):
        return potential_energy(model, (data,), {}, unravel(x))

    @jax.jit
    def value_and_grad(data, x):
        return jax.value_and_grad(lambda y: energy(data, y))(x)

    @jax.jit
    def constrain(data, x):
        values = constrain_fn(model, (data,), {}, unravel(x))
        return {k: v for k, v in values.items() if k in names}

    # With process noise every deterministic comes before the likelihood: the prior
    # alone gives them without tracing the filter (measurement noise needs the depths).
    prior = _prior_only(model)
    deterministic_model = (prior if prior is not None
                           and model.keywords.get("noise") == "process" else model)

    @jax.jit
    def constrain_all(data, xs):
        return jax.lax.map(lambda x: constrain_fn(deterministic_model, (data,), {},
                                                  unravel(x), return_deterministic=True),
                           xs, batch_size=256)

    if len(_POTENTIALS) > 16:
        _POTENTIALS.clear()
    _POTENTIALS[key] = _Potential(start, unravel, energy, value_and_grad, constrain,
                                  constrain_all)
    return _POTENTIALS[key]


def clear_caches() -> None:
    """Forget every compiled potential and sampler (benchmarks time cold starts)."""

    _POTENTIALS.clear()
    sampling.clear_caches()


class LaplaceStart(NamedTuple):
    """Posterior mode in the unconstrained space and the inverse Hessian there."""

    x: jnp.ndarray
    covariance: jnp.ndarray
    converged: bool


def laplace_start(problem: Problem, settings: InferenceSettings,
                  priors: Priors = Priors(), separate: dict | None = None) -> LaplaceStart:
    """Posterior mode (:func:`_mode_and_hessian`, unconstrained space) and the inverse
    Hessian there: NUTS samples in coordinates whitened by it.

    With ``separate`` (the no-pooling fit's unconstrained values, see
    :func:`_no_pooling`) the search starts at the point that fit gives
    (:func:`_start_from_separate`), and from the prior's bulk only if that does not
    converge; without, from the prior's bulk. The prior's bulk alone was not safe:
    its medians were then estimated from 15 prior draws, and with ``seed=1`` on 12 clean
    series x 100 blows the search from there ended at a wrong point (potential -7287
    against -7974 at the mode, per-experiment K_v from 0.0003 to 29 for a true 4.5),
    where warm-up went to the tree-depth limit and R-hat was 23 (2026-12-16). Of the
    points tried the first converged one is kept, else the lowest.

    Directions of non-positive or tiny curvature (a hierarchical funnel near
    tau -> 0) get unit variance, the prior's scale, so the matrix is always positive
    definite. Compiled once per model and data shape.
    """
    pot = _potential(_model_of(settings, priors, problem), problem, settings.seed)
    starts = [] if separate is None else [_start_from_separate(pot, problem, separate)]
    starts.append(None)
    tried = []
    for start in starts:
        x, hessian, converged = _mode_and_hessian(pot, problem, start)
        value = float(pot.value_and_grad(problem, x)[0])  # compiled; energy runs eagerly
        tried.append((converged, value if np.isfinite(value) else math.inf, x, hessian))
        if converged:
            break
    converged, _, x, hessian = min(tried, key=lambda t: (not t[0], t[1]))
    eigenvalues, vectors = jnp.linalg.eigh(hessian)
    covariance = (vectors / jnp.maximum(eigenvalues, 1.0)) @ vectors.T
    return LaplaceStart(x, covariance, converged)


def _start_from_separate(pot: _Potential, problem: Problem, separate: dict):
    """A start for the hierarchy from the no-pooling fit's values ``separate``
    (unconstrained): its noise, scatter, lambda and the other shared sites as they
    are, the population log K at the mean of the series' own (per law where the
    Janssen-law experiments have their own population), each experiment at its
    own (the data-centred ``eps_K`` at 0, the conditional posterior's centre for a
    series that its normal approximation describes; classic: its log K_z, eps_K_v
    0); the spreads at the prior's bulk."""
    from jax.flatten_util import ravel_pytree

    values = dict(pot.unravel(pot.start(problem)))
    for name, value in separate.items():
        if name in values and np.shape(values[name]) == np.shape(value):
            values[name] = jnp.asarray(value)
    own_v = np.asarray(separate[sites.LOG_K_V_EXPERIMENT])
    own_z = np.asarray(separate[sites.LOG_K_Z_EXPERIMENT])
    values[sites.LOG_K_V] = jnp.asarray(np.mean(own_v))
    values[sites.LOG_K_Z] = jnp.asarray(np.mean(own_z))
    if sites.LOG_K_Z_JANSSEN in values:  # per-law: each population at its own series' mean
        confined = np.asarray(problem.confined)
        values[sites.LOG_K_Z] = jnp.asarray(np.mean(own_z[~confined]))
        values[sites.LOG_K_Z_JANSSEN] = jnp.asarray(np.mean(own_z[confined]))
    if sites.EPS_K in values:
        values[sites.EPS_K] = jnp.zeros_like(values[sites.EPS_K])
    if sites.EPS_K_V in values:
        values[sites.EPS_K_V] = jnp.zeros_like(values[sites.EPS_K_V])
    return ravel_pytree(values)[0]  # the sites of the start, nothing added: its layout


NEWTON_DECREMENT = 1e-6
"""The mode search has converged when half the Newton decrement ``g^T H^-1 g / 2`` (the
potential's predicted drop to the mode, in nats) is below this, at a positive-definite
Hessian: a statement about the point, not an optimiser's stopping flag."""


def _hessian(grad, x, step: float = 1e-5):
    """Central differences of the exact gradient, symmetrised."""
    eye = jnp.eye(x.size)
    hessian = jnp.stack([(grad(x + step * e) - grad(x - step * e)) / (2 * step) for e in eye])
    return np.asarray(0.5 * (hessian + hessian.T), dtype=float)


def _saddle_free(hessian, floor: float = 1.0, power: float = 1.0):
    """``|H|^power`` (eigenvalues by absolute value, at least ``floor``): positive
    definite, the curvature's scale in every direction, and the right sign where H
    has none; ``power=-1`` gives its inverse (exactly symmetric)."""
    eigenvalues, vectors = np.linalg.eigh(hessian)
    product = (vectors * np.maximum(np.abs(eigenvalues), floor) ** power) @ vectors.T
    # A + A.T is symmetric to the bit; the two products V S V^T and (V S V^T)^T
    # computed apart are not (BLAS sums them in other orders), and SciPy's BFGS
    # refuses a hess_inv0 that is not exactly symmetric (scipy.linalg.issymmetric).
    return 0.5 * (product + product.T)


def _mode_and_hessian(pot: _Potential, problem: Problem, start=None, newton_steps: int = 30):
    """The posterior mode from ``start`` (default ``pot.start(problem)``, the prior's
    bulk) and the Hessian there (central
    differences of the exact gradient): ``(x, hessian, converged)``.

    BFGS, its inverse Hessian started from the saddle-free curvature at the start
    (from the identity it left for a far basin on clean data), then Newton steps with
    the finite-difference Hessian and a backtracking line search until the Newton
    decrement says the mode is reached (:data:`NEWTON_DECREMENT`). L-BFGS-B, used
    before, reported success after 4 iterations at a gradient of 1e3 on 12 clean
    series x 100 blows, and the centres and precisions built on that point were
    wrong (7 of 12 series without a positive-definite block)."""
    from scipy.optimize import minimize

    def grad(x):
        return pot.value_and_grad(problem, x)[1]

    def objective(x):
        value, gradient = pot.value_and_grad(problem, jnp.asarray(x))
        return float(value), np.asarray(gradient, dtype=float)

    x = np.asarray(pot.start(problem) if start is None else start, dtype=float)
    value, gradient = objective(x)
    if not np.isfinite(value):
        return jnp.asarray(x), _hessian(grad, jnp.asarray(x)), False
    inverse = _saddle_free(_hessian(grad, jnp.asarray(x)), power=-1.0)
    result = minimize(objective, x, jac=True, method="BFGS",
                      options={"maxiter": 1000, "gtol": 1e-8,
                               "hess_inv0": inverse})
    if np.isfinite(result.fun) and result.fun <= value:
        x, (value, gradient) = result.x, objective(result.x)
    converged = False
    for _ in range(newton_steps):
        hessian = _hessian(grad, jnp.asarray(x))
        eigenvalues = np.linalg.eigvalsh(hessian)
        definite = bool(np.all(eigenvalues > 0))
        direction = np.linalg.solve(hessian if definite else _saddle_free(hessian), gradient)
        decrement = float(gradient @ direction)
        if definite and 0.5 * decrement < NEWTON_DECREMENT:
            converged = True
            break
        step = 1.0
        while step > 1e-10:  # backtracking (Armijo) along the Newton direction
            trial = x - step * direction
            trial_value, trial_gradient = objective(trial)
            if np.isfinite(trial_value) and trial_value <= value - 1e-4 * step * decrement:
                break
            step *= 0.5
        else:
            break  # no descent along the direction: not converged
        x, value, gradient = trial, trial_value, trial_gradient
    else:
        hessian = _hessian(grad, jnp.asarray(x))
    return jnp.asarray(x), jnp.asarray(hessian), converged


def series_centres(problem: Problem, settings: InferenceSettings,
                   priors: Priors = Priors()) -> Problem:
    """``problem`` with the centring constants of the hierarchy (see :func:`_no_pooling`)."""
    return _no_pooling(problem, settings, priors)[0]


def _no_pooling(problem: Problem, settings: InferenceSettings,
                priors: Priors = Priors()) -> tuple[Problem, dict]:
    """``problem`` with the centring constants of the hierarchy: where each series on
    its own (no pooling, the population priors) puts log (K_v, K_z), and the
    precision of its likelihood alone there (the 2 x 2 curvature block of that
    experiment, less the prior's). They are constants of a change of variables
    (:func:`~granular_hammer.inference.model._data_centred`): the posterior is the
    same whatever they are, only the sampler's geometry depends on them. An
    experiment whose block is not positive definite, or a no-pooling fit that fails,
    gets zero precision (the plain non-centred form). Also returns the fit's
    unconstrained values (the hierarchy's mode search starts from them)."""
    n_exp = problem.depth.shape[0]
    plain = replace(problem, centre=None, centre_precision=None)
    model = bound_model(priors, "none", settings.lambda_mode,
                        solver_for(settings, plain), settings.noise, True,
                        settings.include_weight)
    pot = _potential(model, plain, settings.seed)
    x, hessian, converged = _mode_and_hessian(pot, plain)
    values = pot.unravel(x)
    index = pot.unravel(jnp.arange(x.size, dtype=float))
    rows = np.stack([np.asarray(index[sites.LOG_K_V_EXPERIMENT], dtype=int),
                     np.asarray(index[sites.LOG_K_Z_EXPERIMENT], dtype=int)], axis=1)
    hessian = np.asarray(hessian)
    precision = hessian[rows[:, :, None], rows[:, None, :]]  # (n_exp, 2, 2)
    precision = precision - np.diag([1.0 / priors.log_inertial[1] ** 2,
                                     1.0 / priors.log_friction[1] ** 2])
    centre = np.stack([np.asarray(values[sites.LOG_K_V_EXPERIMENT]),
                       np.asarray(values[sites.LOG_K_Z_EXPERIMENT])], axis=1)
    ok = np.full(n_exp, converged) & np.all(np.isfinite(precision), axis=(1, 2))
    ok &= np.all(np.linalg.eigvalsh(np.where(ok[:, None, None], precision, 1.0)) > 0, axis=1)
    precision = np.where(ok[:, None, None], precision, 0.0)
    centre = np.where(ok[:, None], centre, 0.0)
    return replace(problem, centre=centre, centre_precision=precision), values


def choose_parameterisation(centred: Problem, hierarchy: str = "auto",
                            groups: np.ndarray | None = None) -> tuple[str, str]:
    """Which parameterisation of the hierarchy to sample, and why (one line).

    ``auto``: the data-centred one wherever every series' no-pooling fit converged to
    a positive-definite block (its centring constants are then meaningful), the
    classic one (K_z centred, K_v non-centred) otherwise. Measured with converged
    centres (2026-12-16): data-centred 14-15 leapfrog steps per iteration on 12 x 100
    blows at 0, 3 and 15 % scatter and on the shipped replica (322 draws per chain,
    115 s), the classic form 28.1 on the replica (282 draws, 196 s); on clean data
    the classic form's funnel at tau -> 0 ran into the tree-depth limit. The
    line gives the no-pooling spread of log K_z beyond the series' own errors (the
    method of moments) against a series' own sd: how much the preparations differ
    (around each group's mean where ``groups`` labels the populations: the per-law K_z).
    """
    if hierarchy == "data-centred":
        return "data-centred", "requested"
    if hierarchy == "classic":
        return "classic", "requested"
    precision = np.asarray(centred.centre_precision)
    usable = np.any(precision != 0, axis=(1, 2))
    if not np.all(usable):
        return "classic", (f"the no-pooling fit gave no usable estimate for {int(np.sum(~usable))}"
                           f" of {usable.size} series")
    covariance = np.linalg.inv(precision)
    own = float(np.mean(covariance[:, 1, 1]))
    labels = np.zeros(usable.size, int) if groups is None else np.asarray(groups, int)
    log_kz = np.asarray(centred.centre[:, 1])
    residual = log_kz - np.array([log_kz[labels == g].mean() for g in labels])
    dof = usable.size - np.unique(labels).size
    between = float(np.sum(residual**2) / dof) if dof > 0 else 0.0
    spread = math.sqrt(max(between - own, 0.0))
    return "data-centred", (f"every series' no-pooling fit converged; log K_z spread beyond "
                            f"their own error {spread:.3g} against a per-series sd of "
                            f"{math.sqrt(own):.3g}")


def effective_chain_method(settings: InferenceSettings) -> str:
    """``settings.chain_method``, except that "parallel" needs a device per chain and
    becomes "vectorized" without them (on CPU, ``numpyro.set_host_device_count(n)``
    before JAX starts gives n; :func:`granular_hammer.devices.use_host_devices` does
    it for the command line)."""
    if settings.chain_method == "parallel" and jax.local_device_count() < settings.chains:
        return "vectorized"
    return settings.chain_method


class Fit(NamedTuple):
    """A finished NUTS run: what :func:`to_inference_data` converts.

    ``samples``: every sample site and deterministic, leading axes ``(chain, draw)``;
    ``stats``: ``diverging``, ``num_steps``, ``accept_prob``, ``potential_energy``.
    """

    samples: dict
    stats: dict
    noise: str
    chain_method: str
    seconds: float
    warmup_num_steps: np.ndarray
    include_weight: bool
    notes: tuple  # what the run chose on the data's behalf (printed by infer)
    target_accept: float  # of the run whose draws these are
    divergences_before_retry: int  # of a first run that diverged (0: one run)


def run_mcmc(problem: Problem, settings: InferenceSettings, priors: Priors = Priors()) -> Fit:
    """NUTS from the Laplace start, in coordinates whitened by the Laplace covariance
    (:mod:`granular_hammer.inference.sampling`), and the constrained draws.

    Repeated fits of data of the same shape with the same settings reuse every
    compiled program (only the first pays for compilation)."""
    from granular_hammer.inference.sampling import SamplerConfig, run_nuts

    notes, separate = (), None
    if settings.hierarchical:
        # the model samples the data-centred form exactly when the problem carries
        # centring constants: set them (or drop them) here, and say which
        if settings.hierarchy == "classic":
            problem = replace(problem, centre=None, centre_precision=None)
            use, why = "classic", "requested"
        elif problem.centre is not None:
            use, why = "data-centred", "centring constants given"
        else:
            centred, separate = _no_pooling(problem, settings, priors)
            split = splits_friction(problem, settings.friction_population)
            use, why = choose_parameterisation(centred, settings.hierarchy,
                                               np.asarray(problem.confined) if split else None)
            if use == "data-centred":
                problem = centred
        notes = (f"hierarchy: {use} parameterisation ({why})",)
    model = _model_of(settings, priors, problem)
    pot = _potential(model, problem, settings.seed)
    start = laplace_start(problem, settings, priors, separate)
    if not start.converged:
        notes += ("the mode search did not converge (warm-up starts from the lowest point "
                  "found; check the verdict)",)
    chain_method = effective_chain_method(settings)
    auto = settings.draws == "auto"
    first = _first_auto_draws(settings) if auto else int(settings.draws)
    chol = sampling.whitening_factor(start.covariance, jnp.linalg.cholesky)

    def sample(target_accept):
        config = SamplerConfig(settings.warmup, first, target_accept,
                               dense_mass=settings.dense_mass, adapt_mass=settings.adapt_mass)
        more = _until_converged(pot, problem, settings) if auto else None
        return run_nuts(pot.energy, problem, start.x, chol, config, settings.chains,
                        settings.seed, chain_method, progress=settings.progress_bar, more=more,
                        max_draws=settings.max_draws, value_and_grad=pot.value_and_grad)

    draws = sample(settings.target_accept)
    seconds, target_accept, before = draws.seconds, settings.target_accept, 0
    retry = settings.retry_target_accept
    divergent = int(np.sum(draws.diverging))
    if divergent and retry is not None and retry > settings.target_accept:
        if settings.progress_bar:
            print(f"  {divergent} divergences at target_accept {settings.target_accept:g}: "
                  f"sampling again at {retry:g}", file=sys.stderr, flush=True)
        first_try = (f"{divergent} of {draws.diverging.size} draws divergent at "
                     f"target_accept {settings.target_accept:g}")
        draws = sample(retry)
        seconds, target_accept, before = seconds + draws.seconds, retry, divergent
        notes += (f"{first_try}: sampled again from the same start at target_accept "
                  f"{retry:g}, {int(np.sum(draws.diverging))} of {draws.diverging.size} "
                  "divergent; the fit is the second run",)
    values = constrained(pot, problem, draws.x.reshape((-1, draws.x.shape[-1])))
    samples = {k: np.asarray(v).reshape(draws.x.shape[:2] + np.shape(v)[1:])
               for k, v in values.items()}
    stats = {"diverging": draws.diverging, "num_steps": draws.num_steps,
             "accept_prob": draws.accept_prob, "potential_energy": draws.potential_energy}
    return Fit(samples, stats, settings.noise, chain_method, seconds,
               draws.warmup_num_steps, settings.include_weight, notes, target_accept, before)


def _first_auto_draws(settings: InferenceSettings) -> int:
    """Draws per chain before the first convergence check of ``draws="auto"``: the
    ESS target over the chains at an efficiency of 2/3 (well-mixed NUTS draws of
    these posteriors reach 0.3-1 effective draws per draw)."""
    return max(50, math.ceil(1.5 * settings.ess_target / settings.chains))


JUDGED_PER_EXPERIMENT = (sites.K_V_EXPERIMENT, sites.K_Z_EXPERIMENT)
"""Per-experiment variables that the verdict judges besides the population ones
(:func:`~granular_hammer.inference.posterior.diagnose`); ``draws="auto"`` judges the same."""


def judged_draws(values: dict, chains: int) -> dict:
    """The variables that the verdict judges, from constrained draws ``(chain *
    draw, ...)``: the population-level ones
    (:data:`~granular_hammer.inference.sites.SUMMARY_HEAD`) and each experiment's K_v
    and K_z, as ``(chain, draw)`` arrays, one per scalar."""
    out = {}
    for name in [*sites.SUMMARY_HEAD, *JUDGED_PER_EXPERIMENT]:
        if name not in values:
            continue
        v = np.asarray(values[name])
        v = v.reshape((chains, -1) + v.shape[1:])
        if v.ndim == 2:
            out[name] = v
        else:
            for k in np.ndindex(v.shape[2:]):
                out[f"{name}{list(k)}"] = v[(slice(None), slice(None)) + k]
    return out


def convergence(judged: dict) -> tuple[float, float, float]:
    """``(max R-hat, min bulk ESS, min tail ESS)`` over the judged draws."""
    import arviz as az

    r_hat, bulk, tail = [], [], []
    for v in judged.values():
        if np.ptp(v) == 0:  # a constant (a parameter pinned by the model): no information
            continue
        r_hat.append(float(az.rhat(v)))
        bulk.append(float(az.ess(v, method="bulk")))
        tail.append(float(az.ess(v, method="tail")))
    if not bulk:
        return 1.0, math.inf, math.inf
    return max(r_hat), min(bulk), min(tail)


def _until_converged(pot: _Potential, problem: Problem, settings: InferenceSettings):
    """The ``more`` rule of :func:`~granular_hammer.inference.sampling.run_nuts` for
    ``draws="auto"``: done when every variable that the verdict judges has R-hat <=
    :data:`~granular_hammer.inference.posterior.R_HAT_TARGET` and bulk and tail ESS >=
    the target; otherwise as many more draws as the ESS so far says are missing
    (+20 %), at least a quarter of those drawn and at most as many again. Prints each
    round's numbers."""
    def more(draws) -> int:
        n = draws.x.shape[1]
        values = constrained(pot, problem, draws.x.reshape(-1, draws.x.shape[-1]))
        r_hat, bulk, tail = convergence(judged_draws(values, settings.chains))
        done = r_hat <= R_HAT_TARGET and min(bulk, tail) >= settings.ess_target
        ratio = settings.ess_target / max(min(bulk, tail), 1.0)
        # at least a quarter of the draws so far, at most as many again: a round whose
        # ESS is still poor (an early check, a chain that has not mixed yet) does not
        # commit the run to the cap at once
        extra = 0 if done else min(max(math.ceil(n * (1.2 * ratio - 1.0)), math.ceil(n / 4)),
                                   n)
        if settings.progress_bar:
            print(f"  draws auto: {n}/chain, max R-hat {r_hat:.3f}, min ESS bulk {bulk:.0f} "
                  f"tail {tail:.0f}" + ("" if done else f": {extra} more per chain"),
                  file=sys.stderr, flush=True)
        return extra

    return more


CONSTRAIN_BLOCK = 2048
"""Rows per call of the compiled constraining map (padded): one compilation for every
number of draws (``draws="auto"`` otherwise recompiled it at every round)."""


def constrained(pot: _Potential, problem: Problem, xs) -> dict:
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


def infer(dataset: Dataset, settings: InferenceSettings = InferenceSettings(),
          priors: Priors = Priors()):
    """Fit a data set: returns ``(idata, summary_table, diagnostics, problem)``."""
    enable_float64()  # the package computes in float64 (granular_hammer.precision)
    from granular_hammer.inference.posterior import diagnose, summarize, to_inference_data

    problem = prepare(dataset, settings.model, settings.law)
    fit = run_mcmc(problem, settings, priors)
    problem = replace(problem, notes=tuple(problem.notes) + tuple(fit.notes))
    idata = to_inference_data(fit, problem, settings.seed)
    table = summarize(idata)
    return idata, table, diagnose(idata, table, priors.hard_bounds()), problem


__all__ = ["ESS_TARGET", "R_HAT_TARGET", "Fit", "InferenceSettings", "LaplaceStart",
           "clear_caches", "constrained", "effective_chain_method", "infer", "init_to_prior_bulk",
           "laplace_start", "run_mcmc", "series_centres", "unconstrained_start"]
