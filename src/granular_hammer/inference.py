"""Bayesian inference of the drag prefactors with numpyro, stored with ArviZ.

Float64 throughout (the package enables ``jax_enable_x64`` on import).

Model (hierarchical by default): population prefactors ``K_v``, ``K_z`` with
log-normal priors; each experiment (a separate bed preparation) has its own
``log K = log K_pop + tau eps`` with ``eps ~ N(0, 1)`` (non-centred) and an inferred
spread ``tau`` (K_z centred, K_v non-centred); where the confined law applies, ``lambda = (lambda/D) * D`` with one
inferred ratio (Janssen-like length proportional to the container diameter), or one
free ``lambda`` per container. Measured depths are the model's plus independent
Gaussian photo error of inferred sd ``sigma``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from numpyro.infer import init_to_median

from granular_hammer.data import Dataset
from granular_hammer.likelihood import campaign_depths
from granular_hammer.model import SolverOptions
from granular_hammer.params import CONFINED_ABOVE

ModelName = Literal["unbounded", "confined", "auto"]
AUTO_CONFINEMENT = CONFINED_ABOVE
"""``--model auto`` uses the confined law where d/D >= this (walls matter above it)."""


@dataclass(frozen=True)
class Priors:
    """Weakly informative priors, in log space, and why.

    Granular drag prefactors are O(1-100) for slender bodies (the paper finds
    K_v ~ 6, K_z ~ 15 by eye); the priors below are wide enough that the data,
    not the prior, decide (a factor e = 2.7 per sd, centred away from the paper's
    numbers on purpose).
    """

    log_inertial: tuple[float, float] = (math.log(4.0), 1.0)  # K_v: median 4, 95% in [0.6, 28]
    log_friction: tuple[float, float] = (math.log(10.0), 1.0)  # K_z: median 10, 95% [1.4, 71]
    spread: float = 0.3  # half-normal scale of the between-preparation log-sd
    log_noise: tuple[float, float] = (math.log(0.5e-3), 1.0)  # sigma [m]: median 0.5 mm
    log_janssen_ratio: tuple[float, float] = (math.log(0.4), 0.75)  # lambda/D: median 0.4
    increment_scatter: float = 0.2  # half-normal scale of the log-sd of each blow's increment


@dataclass
class Problem:
    """A data set prepared for the numpyro model (arrays padded with a mask).

    A JAX pytree whose static part is only what the compiled programs read (the
    number of blows and whether any law is confined): the arrays are leaves, and the
    labels (experiment ids, model name, notes) are not part of the tree at all, so
    compiled samplers and likelihoods are reused for every data set of the same
    shape, whatever its ids (SBC, refits, a new campaign with the same set-ups).
    Inside a compiled function the labels read ``None``/``()``.
    """

    experiments: object
    depth: jnp.ndarray
    mask: jnp.ndarray
    confined: np.ndarray
    container_index: np.ndarray  # per experiment, index into containers (-1: none)
    containers: np.ndarray  # distinct container diameters of confined experiments [m]
    confinement: np.ndarray
    n_impacts: int
    experiment_ids: tuple[str, ...] | None
    model: str | None
    any_confined: bool
    notes: tuple[str, ...] = ()


_PROBLEM_LEAVES = ("experiments", "depth", "mask", "confined", "container_index", "containers",
                   "confinement")


def _flatten_problem(problem: Problem):
    children = tuple(getattr(problem, name) for name in _PROBLEM_LEAVES)
    return children, (problem.n_impacts, problem.any_confined)


def _unflatten_problem(static, children) -> Problem:
    n_impacts, any_confined = static
    return Problem(*children, n_impacts=n_impacts, experiment_ids=None, model=None,
                   any_confined=any_confined)


jax.tree_util.register_pytree_node(Problem, _flatten_problem, _unflatten_problem)


def prepare(dataset: Dataset, model: ModelName = "auto") -> Problem:
    """Choose the friction law per experiment and pad the data.

    ``unbounded``: the z^2 law everywhere; ``confined``: the Janssen-like law for
    every experiment in a finite container (unbounded beds keep z^2); ``auto``: the
    confined law where d/D >= 0.3.
    """
    arrays = dataset.to_arrays()
    ratio = dataset.confinement()
    has_walls = ratio > 0
    if model == "unbounded":
        confined = np.zeros(len(ratio), bool)
    elif model == "confined":
        confined = has_walls
    elif model == "auto":
        confined = ratio >= AUTO_CONFINEMENT
    else:
        raise ValueError(f"unknown model {model!r}; use unbounded, confined or auto")
    notes = []
    if model == "confined" and not confined.any():
        raise ValueError("--model confined needs experiments with a container diameter")
    if model == "auto":
        notes.append(
            f"model auto: confined law for {int(confined.sum())} experiment(s) with d/D >= "
            f"{AUTO_CONFINEMENT} ({', '.join(np.asarray(arrays.experiment_ids)[confined]) or 'none'}),"
            f" unbounded law for {int((~confined).sum())}")
    big_d = np.asarray(arrays.experiments.container_diameter, float)
    containers = np.unique(big_d[confined]) if confined.any() else np.zeros(0)
    index = np.full(len(ratio), -1)
    for k, value in enumerate(containers):
        index[confined & (big_d == value)] = k
    return Problem(arrays.experiments, jnp.asarray(arrays.depth), jnp.asarray(arrays.mask),
                   confined, index, containers, np.asarray(ratio, dtype=float), arrays.n_impacts,
                   tuple(arrays.experiment_ids), model, bool(confined.any()), tuple(notes))


def campaign_model(problem: Problem, priors: Priors = Priors(), hierarchical: bool = True,
                   lambda_mode: Literal["janssen", "free"] = "janssen",
                   method: str = "closed_form", options: SolverOptions = SolverOptions(),
                   observed: bool = True, noise: Literal["measurement", "process"] = "measurement"):
    """numpyro model of a campaign; see the module docstring.

    ``noise="process"`` adds impact-to-impact scatter (log-sd ``increment_scatter``
    of each blow's increment) and marginalises the latent depths with an extended
    Kalman filter (:mod:`granular_hammer.process_noise`).
    """
    n_exp = problem.depth.shape[0]
    log_kv = numpyro.sample("log_K_v", dist.Normal(*priors.log_inertial))
    log_kz = numpyro.sample("log_K_z", dist.Normal(*priors.log_friction))
    kv = numpyro.deterministic("K_v", jnp.exp(log_kv))
    kz = numpyro.deterministic("K_z", jnp.exp(log_kz))
    numpyro.deterministic("K_v_over_K_z", kv / kz)
    numpyro.deterministic("A", jnp.sqrt(3.0 * kv / kz))
    numpyro.deterministic("B", 2.0 * jnp.sqrt(3.0) * jnp.sqrt(kv**3 / kz))
    sigma = numpyro.sample("sigma_m", dist.LogNormal(*priors.log_noise))
    if hierarchical:
        # The spread of K_v is sampled as a signed scale, tau_K_v = |t| with
        # t ~ Normal(0, spread), the same prior as HalfNormal(spread) on tau_K_v: the
        # density is smooth through t = 0, where a log-transformed tau has a long left
        # tail that mixed slowly (replica: bulk ESS 773 of 4000 for tau_K_v in log
        # space). kv_e uses t itself ((t, eps) and (-t, -eps) are the same model).
        tau_v = numpyro.sample("tau_K_v_signed", dist.Normal(0.0, priors.spread))
        numpyro.deterministic("tau_K_v", jnp.abs(tau_v))
        tau_z = numpyro.sample("tau_K_z", dist.HalfNormal(priors.spread))
        # K_z is pinned by each series (~80 precise depths): centred. K_v is weakly
        # identified per series, its spread can go to zero, and a centred K_v then
        # becomes a funnel: on the replica (1 chain, 40 + 40) centred K_v took 114
        # leapfrog steps per iteration with tau_K_v collapsing to 7e-5, non-centred 69
        # with tau_K_v = 0.11 +- 0.08 (truth 0.15).
        with numpyro.plate("experiment", n_exp):
            eps_v = numpyro.sample("eps_K_v", dist.Normal(0.0, 1.0))
            kz_e = jnp.exp(numpyro.sample("log_K_z_experiment", dist.Normal(log_kz, tau_z)))
        kv_e = jnp.exp(log_kv + tau_v * eps_v)
    else:
        kv_e = jnp.full(n_exp, kv)
        kz_e = jnp.full(n_exp, kz)
    numpyro.deterministic("K_v_experiment", kv_e)
    numpyro.deterministic("K_z_experiment", kz_e)
    lam_e = jnp.ones(n_exp)
    if problem.any_confined:
        big_d = jnp.asarray(problem.containers)
        if lambda_mode == "janssen":
            ratio = numpyro.sample("lambda_over_D", dist.LogNormal(*priors.log_janssen_ratio))
            lam_c = numpyro.deterministic("lambda_m", ratio * big_d)
        elif lambda_mode == "free":
            with numpyro.plate("container", len(problem.containers)):
                lam_c = numpyro.sample("lambda_m", dist.LogNormal(
                    jnp.log(math.exp(priors.log_janssen_ratio[0]) * big_d),
                    priors.log_janssen_ratio[1]))
        else:
            raise ValueError(f"unknown lambda_mode {lambda_mode!r}; use janssen or free")
        lam_e = jnp.where(problem.confined, lam_c[jnp.maximum(problem.container_index, 0)], 1.0)
    experiments = problem.experiments
    numpyro.deterministic("z_c_m", experiments.crossover_depth(kv_e, kz_e))
    numpyro.deterministic("N_c", experiments.crossover_impacts(kv_e, kz_e))
    numpyro.deterministic("lambda_experiment_m", lam_e)
    if noise == "process":
        from granular_hammer.process_noise import campaign_log_likelihood

        # Signed, like tau_K_v: the filter depends on scatter**2 only, so the density
        # is smooth through 0, where clean data put it (a log transform is not).
        signed = numpyro.sample("increment_scatter_signed",
                                dist.Normal(0.0, priors.increment_scatter))
        scatter = numpyro.deterministic("increment_scatter", jnp.abs(signed))
        theta = jnp.stack([kv_e, kz_e, lam_e, jnp.full(n_exp, sigma), jnp.full(n_exp, scatter)],
                          axis=1)
        log_lik = campaign_log_likelihood(theta, experiments, problem.depth, problem.mask,
                                          jnp.asarray(problem.confined), method, options)
        numpyro.factor("depth", jnp.sum(log_lik))
        return
    if noise != "measurement":
        raise ValueError(f"unknown noise model {noise!r}; use measurement or process")
    local = jnp.stack([kv_e, kz_e, lam_e], axis=1)
    depth = campaign_depths(local, experiments, problem.n_impacts,
                            jnp.asarray(problem.confined), method, options)
    valid = jax.lax.stop_gradient(jnp.all(jnp.isfinite(depth), axis=1))
    ok = jnp.all(valid)
    # Double-where: never let a non-stopping impactor's inf depth reach the density.
    mean = jnp.where(valid[:, None] & problem.mask, depth, problem.depth)
    numpyro.deterministic("depth_model", mean)
    numpyro.factor("impactor_stops", jnp.where(ok, 0.0, -jnp.inf))
    with numpyro.handlers.mask(mask=problem.mask):
        numpyro.sample("depth", dist.Normal(mean, sigma),
                       obs=problem.depth if observed else None)


@dataclass
class InferenceSettings:
    """Sampler settings (see ``granular-hammer infer --help``)."""

    chains: int = 4
    warmup: int = 1000
    draws: int = 1000
    seed: int = 0
    model: ModelName = "auto"
    hierarchical: bool = True
    lambda_mode: Literal["janssen", "free"] = "janssen"
    method: str = "closed_form"
    dense_mass: bool = True
    adapt_mass: bool = True  # in coordinates whitened by the Laplace covariance
    target_accept: float = 0.9
    progress_bar: bool = True
    chain_method: str = "parallel"  # vectorized where there are fewer devices than chains
    noise: Literal["measurement", "process"] = "process"


@functools.lru_cache(maxsize=32)
def bound_model(priors: Priors = Priors(), hierarchical: bool = True,
                lambda_mode: str = "janssen", method: str = "closed_form",
                noise: str = "process", observed: bool = True):
    """:func:`campaign_model` with everything but the data bound: ``model(problem)``.

    Cached, so that one configuration is one function object: compiled samplers
    and potentials (keyed on the function and the data's shapes) are reused.
    """
    return functools.partial(campaign_model, priors=priors, hierarchical=hierarchical,
                             lambda_mode=lambda_mode, method=method, options=SolverOptions(),
                             observed=observed, noise=noise)


def _model_of(settings: InferenceSettings, priors: Priors):
    return bound_model(priors, settings.hierarchical, settings.lambda_mode, settings.method,
                       settings.noise)


def _shape_key(problem: Problem):
    """Tree structure (with the static fields) and leaf shapes: what a compilation sees."""
    leaves, treedef = jax.tree.flatten(problem)
    return treedef, tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves)


class _Potential(NamedTuple):
    """Compiled pieces of one model on data of one shape (see :func:`_potential`)."""

    start: jnp.ndarray  # flat unconstrained start (prior medians; data-independent)
    unravel: object
    energy: object  # (problem, x) -> potential energy (traced by the sampler)
    value_and_grad: object  # (problem, x) -> (potential, gradient)
    constrain: object  # (problem, x) -> constrained sample-site values
    constrain_all: object  # (problem, xs) -> sample sites and deterministics, per draw


_POTENTIALS: dict = {}


def init_to_prior_bulk(site=None):
    """numpyro init strategy: prior medians, except that a signed scale starts at
    half its prior sd instead of its median 0, where its gradient vanishes by
    symmetry and the mode search would never leave it (a spread of exactly zero)."""
    if site is None:
        return functools.partial(init_to_prior_bulk)  # numpyro expects a partial
    if (site["type"] == "sample" and not site["is_observed"]
            and site["name"].endswith("_signed")):
        fn = site["fn"]
        return jnp.broadcast_to(0.5 * fn.scale, fn.shape())
    return init_to_median(site)


def _potential(model, problem: Problem, seed: int) -> _Potential:
    from jax.flatten_util import ravel_pytree
    from numpyro.infer.util import constrain_fn, initialize_model, potential_energy

    key = (model, seed, _shape_key(problem))
    if key in _POTENTIALS:
        return _POTENTIALS[key]
    info = initialize_model(jax.random.PRNGKey(seed), model, model_args=(problem,),
                            init_strategy=init_to_prior_bulk())
    flat, unravel = ravel_pytree(info.param_info.z)
    names = tuple(info.param_info.z)

    def energy(data, x):
        return potential_energy(model, (data,), {}, unravel(x))

    @jax.jit
    def value_and_grad(data, x):
        return jax.value_and_grad(lambda y: energy(data, y))(x)

    @jax.jit
    def constrain(data, x):
        values = constrain_fn(model, (data,), {}, unravel(x))
        return {k: v for k, v in values.items() if k in names}

    @jax.jit
    def constrain_all(data, xs):
        return jax.lax.map(lambda x: constrain_fn(model, (data,), {}, unravel(x),
                                                  return_deterministic=True),
                           xs, batch_size=256)

    if len(_POTENTIALS) > 16:
        _POTENTIALS.clear()
    _POTENTIALS[key] = _Potential(flat, unravel, energy, value_and_grad, constrain,
                                  constrain_all)
    return _POTENTIALS[key]


def clear_caches() -> None:
    """Forget every compiled potential and sampler (benchmarks time cold starts)."""
    from granular_hammer import sampling

    _POTENTIALS.clear()
    sampling.clear_caches()


class LaplaceStart(NamedTuple):
    """Posterior mode in the unconstrained space and the inverse Hessian there."""

    x: jnp.ndarray
    covariance: jnp.ndarray
    converged: bool


def laplace_start(problem: Problem, settings: InferenceSettings,
                  priors: Priors = Priors()) -> LaplaceStart:
    """Posterior mode (L-BFGS from the prior median, unconstrained space) and the
    inverse Hessian there: NUTS samples in coordinates whitened by it.

    Directions of non-positive or tiny curvature (a hierarchical funnel near
    tau -> 0) get unit variance, the prior's scale, so the matrix is always positive
    definite. Compiled once per model and data shape.
    """
    from scipy.optimize import minimize

    pot = _potential(_model_of(settings, priors), problem, settings.seed)

    def grad(x):
        return pot.value_and_grad(problem, x)[1]

    def objective(x):
        value, gradient = pot.value_and_grad(problem, jnp.asarray(x))
        return float(value), np.asarray(gradient, dtype=float)

    result = minimize(objective, np.asarray(pot.start, dtype=float), jac=True,
                      method="L-BFGS-B", options={"maxiter": 500})
    converged = bool(result.success and np.isfinite(result.fun))
    x = jnp.asarray(result.x) if np.isfinite(result.fun) else pot.start
    # Hessian by central differences of the (exact) gradient.
    step = 1e-5
    eye = jnp.eye(x.size)
    hessian = jnp.stack([(grad(x + step * e) - grad(x - step * e)) / (2 * step) for e in eye])
    hessian = 0.5 * (hessian + hessian.T)
    eigenvalues, vectors = jnp.linalg.eigh(hessian)
    covariance = (vectors / jnp.maximum(eigenvalues, 1.0)) @ vectors.T
    return LaplaceStart(x, covariance, converged)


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


def run_mcmc(problem: Problem, settings: InferenceSettings, priors: Priors = Priors()) -> Fit:
    """NUTS from the Laplace start, in coordinates whitened by the Laplace covariance
    (:mod:`granular_hammer.sampling`), and the constrained draws.

    Repeated fits of data of the same shape with the same settings reuse every
    compiled program (only the first pays for compilation)."""
    from granular_hammer.sampling import SamplerConfig, run_nuts

    model = _model_of(settings, priors)
    pot = _potential(model, problem, settings.seed)
    start = laplace_start(problem, settings, priors)
    chain_method = effective_chain_method(settings)
    config = SamplerConfig(settings.warmup, settings.draws, settings.target_accept,
                           dense_mass=settings.dense_mass, adapt_mass=settings.adapt_mass)
    chol = jnp.linalg.cholesky(start.covariance)
    draws = run_nuts(pot.energy, problem, start.x, chol, config, settings.chains,
                     settings.seed, chain_method, progress=settings.progress_bar)
    flat = draws.x.reshape((-1, draws.x.shape[-1]))
    values = pot.constrain_all(problem, jnp.asarray(flat))
    samples = {k: np.asarray(v).reshape(draws.x.shape[:2] + np.shape(v)[1:])
               for k, v in values.items()}
    stats = {"diverging": draws.diverging, "num_steps": draws.num_steps,
             "accept_prob": draws.accept_prob, "potential_energy": draws.potential_energy}
    return Fit(samples, stats, settings.noise, chain_method, draws.seconds,
               draws.warmup_num_steps)


EXPERIMENT_SITES = frozenset({"K_v_experiment", "K_z_experiment", "eps_K_v",
                              "log_K_z_experiment", "z_c_m", "N_c", "lambda_experiment_m"})


def to_inference_data(fit: Fit, problem: Problem, seed: int = 0):
    """ArviZ InferenceData with posterior, sample_stats, posterior_predictive,
    log_likelihood and observed_data; observations along one ``observation``
    dimension with ``experiment`` and ``impact`` coordinates. ``fit`` is not
    modified (a second conversion gives the same result)."""
    import arviz as az

    samples = dict(fit.samples)
    stats = fit.stats
    mask = np.asarray(problem.mask)
    rows, cols = np.nonzero(mask)
    sigma = np.asarray(samples["sigma_m"])[..., None]
    observed = np.asarray(problem.depth)[rows, cols]
    rng = np.random.default_rng(seed)
    if fit.noise == "measurement":
        mean = np.asarray(samples.pop("depth_model"))[..., rows, cols]
        predictive = mean + sigma * rng.standard_normal(mean.shape)
        log_lik = (-0.5 * ((observed - mean) / sigma) ** 2 - np.log(sigma)
                   - 0.5 * math.log(2 * math.pi))
    elif fit.noise == "process":
        predictive, log_lik = _process_noise_draws(samples, problem, rng)
        predictive, log_lik = predictive[..., rows, cols], log_lik[..., rows, cols]
    else:
        raise ValueError(f"unknown noise model {fit.noise!r}")
    posterior, dims = {}, {}
    for name, value in samples.items():
        value = np.asarray(value)
        posterior[name] = value
        if name in EXPERIMENT_SITES:
            dims[name] = ["experiment"]
        elif value.ndim == 3:
            dims[name] = ["container"]
    obs_coords = {"observation": np.arange(len(rows))}
    coords = {"experiment": list(problem.experiment_ids), **obs_coords}
    if problem.any_confined:
        coords["container"] = [f"D={d * 1e3:.1f}mm" for d in problem.containers]
    idata = az.from_dict(
        posterior=posterior,
        sample_stats={
            "diverging": np.asarray(stats["diverging"]),
            "n_steps": np.asarray(stats["num_steps"]),
            "acceptance_rate": np.asarray(stats["accept_prob"]),
            "lp": -np.asarray(stats["potential_energy"]),
        },
        posterior_predictive={"depth": predictive},
        log_likelihood={"depth": log_lik},
        observed_data={"depth": observed},
        coords=coords,
        dims={**dims, "depth": ["observation"]},
    )
    experiment_of_obs = np.asarray(problem.experiment_ids)[rows]
    for group in ("posterior_predictive", "log_likelihood", "observed_data"):
        ds = idata[group].assign_coords(experiment_id=("observation", experiment_of_obs),
                                        impact=("observation", cols + 1))
        setattr(idata, group, ds)
    idata.posterior.attrs.update({
        "model": problem.model, "noise": fit.noise, "chain_method": fit.chain_method,
        "confined_experiments": ",".join(np.asarray(problem.experiment_ids)[problem.confined]),
        "units": "K_v, K_z, A, B, N_c dimensionless; lambda_m, z_c_m, sigma_m in metres",
        "float64": 1,
    })
    return idata


def _one_predictive_draw(problem: Problem, kv, kz, lam, sigma, scatter, factors, errors):
    from granular_hammer.model import campaign_series
    from granular_hammer.params import Prefactors
    from granular_hammer.process_noise import innovation_log_densities

    n_exp = problem.depth.shape[0]
    confined = jnp.asarray(problem.confined)
    series = campaign_series(problem.experiments, Prefactors(kv, kz, lam), problem.n_impacts,
                             confined, method="closed_form",
                             increment_factors=jnp.exp(scatter * factors))
    theta = jnp.stack([kv, kz, lam, jnp.full(n_exp, sigma), jnp.full(n_exp, scatter)], axis=1)
    log_lik = jax.vmap(innovation_log_densities)(theta, problem.experiments, problem.depth,
                                                 problem.mask, confined)
    return series.depth + sigma * errors, log_lik


_vmapped_draws = jax.vmap(_one_predictive_draw, in_axes=(None,) + (0,) * 7)


@functools.lru_cache(maxsize=4)
def _predictive_chunk(mesh):
    """Draws in chunks, the data an argument: compiled once per data shape. Each
    chunk is split along the draws over ``mesh`` (the local devices: one per chain
    with parallel chains on CPU) with ``shard_map``, so that every device runs its
    part on its own, Newton loops included, without cross-device traffic."""
    from jax.sharding import PartitionSpec

    draws = PartitionSpec("draw")
    return jax.jit(jax.shard_map(_vmapped_draws, mesh=mesh,
                                 in_specs=(PartitionSpec(),) + (draws,) * 7,
                                 out_specs=(draws, draws), check_vma=False))


def _process_noise_draws(samples, problem: Problem, rng, chunk: int = 64):
    """Posterior predictive series (simulated with increment scatter and photo error)
    and per-observation one-step-ahead log densities, for every draw."""
    shape = np.shape(samples["sigma_m"])
    flat = {k: np.reshape(np.asarray(samples[k]), (-1,) + np.shape(samples[k])[2:])
            for k in ("K_v_experiment", "K_z_experiment", "lambda_experiment_m", "sigma_m",
                      "increment_scatter")}
    n_draws, n_exp, n = flat["sigma_m"].shape[0], problem.depth.shape[0], problem.n_impacts
    predictive = np.empty((n_draws, n_exp, n))
    log_lik = np.empty((n_draws, n_exp, n))
    from jax.sharding import Mesh

    mesh = Mesh(np.array(jax.local_devices()), ("draw",))
    n_dev = mesh.devices.size
    chunk = n_dev * -(-min(chunk, n_draws) // n_dev)
    pending = []
    for start in range(0, n_draws, chunk):
        # Every call has the same shape (the last chunk is padded): one compilation.
        index = np.minimum(np.arange(start, start + chunk), n_draws - 1)
        args = [jnp.asarray(flat[name][index]) for name in (
            "K_v_experiment", "K_z_experiment", "lambda_experiment_m", "sigma_m",
            "increment_scatter")]
        args += [jnp.asarray(rng.standard_normal((chunk, n_exp, n))) for _ in range(2)]
        # Dispatch is asynchronous: results are read once everything is queued.
        pending.append((start, _predictive_chunk(mesh)(problem, *args)))
    for start, (pred, ll) in pending:
        m = min(start + chunk, n_draws) - start
        predictive[start:start + m] = np.asarray(pred)[:m]
        log_lik[start:start + m] = np.asarray(ll)[:m]
    return (predictive.reshape(shape + (n_exp, n)), log_lik.reshape(shape + (n_exp, n)))


SUMMARY_HEAD = ["K_v", "K_z", "K_v_over_K_z", "A", "B", "sigma_m", "increment_scatter",
                "tau_K_v", "tau_K_z", "lambda_over_D", "lambda_m"]
DISPLAY_NAMES = {"K_v_over_K_z": "K_v/K_z", "lambda_over_D": "lambda/D"}
"""Summary rows use the physicist's names; netCDF forbids '/' in variable names."""


def summarize(idata):
    """``az.summary`` (mean, sd, hdi_3%, hdi_97%, r_hat, ess_bulk, ess_tail, ...) with
    the key rows first, then per-experiment K_v, K_z, z_c and N_c."""
    import arviz as az

    names = [n for n in SUMMARY_HEAD if n in idata.posterior]
    names += ["K_v_experiment", "K_z_experiment", "z_c_m", "N_c"]
    names = [n for n in names if n in idata.posterior]
    table = az.summary(idata, var_names=names, hdi_prob=0.94, round_to="none")
    return table.rename(index=DISPLAY_NAMES)


@dataclass
class Diagnostics:
    max_r_hat: float
    min_ess_bulk: float
    min_ess_tail: float
    divergences: int
    n_samples: int

    @property
    def ok(self) -> bool:
        return (self.max_r_hat <= 1.01 and self.min_ess_bulk >= 400 and self.min_ess_tail >= 400
                and self.divergences == 0)

    def verdict(self) -> str:
        lines = [
            f"diagnostics: max R-hat {self.max_r_hat:.3f} (want <= 1.01), min bulk ESS "
            f"{self.min_ess_bulk:.0f}, min tail ESS {self.min_ess_tail:.0f} (want >= 400), "
            f"divergences {self.divergences} of {self.n_samples}"]
        if self.ok:
            lines.append("verdict: OK - chains agree and the posterior is well explored")
            return "\n".join(lines)
        lines.append("verdict: CHECK -")
        if math.isnan(self.max_r_hat):
            lines.append("  R-hat undefined: it compares chains, and this run has one; run "
                         "--chains 2 or more")
        elif self.max_r_hat > 1.01:
            lines.append("  R-hat > 1.01: chains disagree; run longer (--warmup, --draws) or "
                         "check for multimodality in the pair plot")
        if min(self.min_ess_bulk, self.min_ess_tail) < 400:
            lines.append("  ESS < 400: too few effective draws for stable intervals; raise "
                         "--draws or --chains")
        if self.divergences:
            lines.append("  divergences: the sampler met curvature it could not follow; raise "
                         "--target-accept (e.g. 0.95) or try --no-hierarchical")
        return "\n".join(lines)


def diagnose(idata, table) -> Diagnostics:
    key = table.loc[[n for n in table.index if not n.startswith(("z_c_m", "N_c"))]]
    divergences = int(np.asarray(idata.sample_stats["diverging"]).sum())
    n = int(np.prod(np.asarray(idata.sample_stats["diverging"]).shape))
    return Diagnostics(float(key["r_hat"].max()), float(key["ess_bulk"].min()),
                       float(key["ess_tail"].min()), divergences, n)


def infer(dataset: Dataset, settings: InferenceSettings = InferenceSettings(),
          priors: Priors = Priors()):
    """Fit a data set: returns ``(idata, summary_table, diagnostics, problem)``."""
    problem = prepare(dataset, settings.model)
    fit = run_mcmc(problem, settings, priors)
    idata = to_inference_data(fit, problem, settings.seed)
    table = summarize(idata)
    return idata, table, diagnose(idata, table), problem


__all__ = ["Diagnostics", "Fit", "InferenceSettings", "LaplaceStart", "clear_caches", "Priors", "Problem", "campaign_model", "diagnose",
           "infer", "prepare", "run_mcmc", "summarize", "to_inference_data"]
