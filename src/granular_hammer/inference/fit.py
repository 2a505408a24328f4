"""Fitting a campaign: settings, the Laplace start, NUTS, and ``infer``.

Float64 throughout (importing :mod:`granular_hammer.physics` enables ``jax_enable_x64``).
The model is :mod:`granular_hammer.inference.model`; the sampler
:mod:`granular_hammer.inference.sampling`; the conversion of its draws to ArviZ,
the summary and the verdict :mod:`granular_hammer.inference.posterior`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from numpyro.infer import init_to_median

from granular_hammer.data.schema import Dataset
from granular_hammer.inference import sampling, sites
from granular_hammer.inference.model import Priors, bound_model
from granular_hammer.inference.problem import ModelName, Problem, prepare


@dataclass
class InferenceSettings:
    """Sampler settings (see ``granular-hammer infer --help``)."""

    chains: int = 4
    warmup: int = 1000
    draws: int | Literal["auto"] = 1000  # per chain; "auto": until the targets below hold
    max_draws: int = 5000  # per chain, the cap of draws="auto"
    ess_target: int = 400  # draws="auto": bulk and tail ESS of every population parameter
    seed: int = 0
    model: ModelName = "auto"  # how the law is chosen per experiment (problem.MODELS)
    hierarchical: bool = True
    # parameterisation of the hierarchy (the same model): auto (data-centred where the
    # series agree within their precision, see choose_parameterisation), data-centred,
    # classic (K_z centred, K_v non-centred)
    hierarchy: Literal["auto", "data-centred", "classic"] = "auto"
    lambda_mode: Literal["janssen", "free"] = "janssen"
    solver: str = "auto"  # auto (closed form where it exists, else quadrature), closed_form,
    # quadrature (the closed form's solution in integral form, every law), diffrax
    law: str = "lateral"  # friction law of the experiments without the Janssen-like law
    dense_mass: bool = True
    adapt_mass: bool = True  # in coordinates whitened by the Laplace covariance
    target_accept: float = 0.9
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
    return bound_model(priors, settings.hierarchical, settings.lambda_mode,
                       solver_for(settings, problem), settings.noise, True,
                       settings.include_weight)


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
    pot = _potential(_model_of(settings, priors, problem), problem, settings.seed)
    x, hessian, converged = _mode_and_hessian(pot, problem)
    eigenvalues, vectors = jnp.linalg.eigh(hessian)
    covariance = (vectors / jnp.maximum(eigenvalues, 1.0)) @ vectors.T
    return LaplaceStart(x, covariance, converged)


def _mode_and_hessian(pot: _Potential, problem: Problem):
    """L-BFGS from ``pot.start`` and the Hessian there (central differences of the
    exact gradient): ``(x, hessian, converged)``."""
    from scipy.optimize import minimize

    def grad(x):
        return pot.value_and_grad(problem, x)[1]

    def objective(x):
        value, gradient = pot.value_and_grad(problem, jnp.asarray(x))
        return float(value), np.asarray(gradient, dtype=float)

    result = minimize(objective, np.asarray(pot.start, dtype=float), jac=True,
                      method="L-BFGS-B", options={"maxiter": 500})
    converged = bool(result.success and np.isfinite(result.fun))
    x = jnp.asarray(result.x) if np.isfinite(result.fun) else pot.start
    step = 1e-5
    eye = jnp.eye(x.size)
    hessian = jnp.stack([(grad(x + step * e) - grad(x - step * e)) / (2 * step) for e in eye])
    return x, 0.5 * (hessian + hessian.T), converged


def series_centres(problem: Problem, settings: InferenceSettings,
                   priors: Priors = Priors()) -> Problem:
    """``problem`` with the centring constants of the hierarchy: where each series on
    its own (no pooling, the population priors) puts log (K_v, K_z), and the
    precision of its likelihood alone there (the 2 x 2 curvature block of that
    experiment, less the prior's). They are constants of a change of variables
    (:func:`~granular_hammer.inference.model._data_centred`): the posterior is the
    same whatever they are, only the sampler's geometry depends on them. An
    experiment whose block is not positive definite, or a no-pooling fit that fails,
    gets zero precision (the plain non-centred form)."""
    n_exp = problem.depth.shape[0]
    plain = replace(problem, centre=None, centre_precision=None)
    model = bound_model(priors, "separate", settings.lambda_mode,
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
    return replace(problem, centre=centre, centre_precision=precision)


UNRESOLVED_SPREAD = 2.0
"""``auto`` picks the data-centred parameterisation when the series' K_z spread less
than this many per-series sds beyond what their own precision explains."""


def choose_parameterisation(centred: Problem, hierarchy: str = "auto") -> tuple[str, str]:
    """Which parameterisation of the hierarchy to sample, and why (one line).

    ``auto``: the classic one (K_z centred) is efficient when the preparations differ
    by more than one series pins K_z down, and a funnel when they do not (clean data:
    the spread's posterior piles up at 0); the data-centred one removes that funnel
    but, where the series' likelihoods are far from Gaussian in (log K_v, log K_z),
    costs more (on the shipped replica, tau_K_z ~ 0.19, over 3x the classic one's
    time). The method-of-moments spread of the no-pooling log K_z (their variance
    less the mean of their own marginal variances) against the per-series sd decides.
    """
    if hierarchy == "data-centred":
        return "data-centred", "requested"
    if hierarchy == "classic":
        return "classic", "requested"
    covariance = np.linalg.inv(np.asarray(centred.centre_precision)
                               + 1e-12 * np.eye(2)) if np.any(centred.centre_precision) \
        else None
    if covariance is None or centred.centre.shape[0] < 2:
        return "classic", "no per-series estimates"
    own = float(np.mean(covariance[:, 1, 1]))
    between = float(np.var(centred.centre[:, 1], ddof=1))
    spread = math.sqrt(max(between - own, 0.0))
    per_series = math.sqrt(own)
    why = (f"no-pooling log K_z spread beyond their own error {spread:.3g} against a "
           f"per-series sd of {per_series:.3g}")
    if spread < UNRESOLVED_SPREAD * per_series:
        return "data-centred", why + ": the preparations agree within what a series resolves"
    return "classic", why + ": the preparations differ"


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
    include_weight: bool = False
    notes: tuple = ()  # what the run chose on the data's behalf (printed by infer)


def run_mcmc(problem: Problem, settings: InferenceSettings, priors: Priors = Priors()) -> Fit:
    """NUTS from the Laplace start, in coordinates whitened by the Laplace covariance
    (:mod:`granular_hammer.inference.sampling`), and the constrained draws.

    Repeated fits of data of the same shape with the same settings reuse every
    compiled program (only the first pays for compilation)."""
    from granular_hammer.inference.sampling import SamplerConfig, run_nuts

    notes = ()
    if settings.hierarchical:
        # the model samples the data-centred form exactly when the problem carries
        # centring constants: set them (or drop them) here, and say which
        if settings.hierarchy == "classic":
            problem = replace(problem, centre=None, centre_precision=None)
            use, why = "classic", "requested"
        elif problem.centre is not None:
            use, why = "data-centred", "centring constants given"
        else:
            centred = series_centres(problem, settings, priors)
            use, why = choose_parameterisation(centred, settings.hierarchy)
            if use == "data-centred":
                problem = centred
        notes = (f"hierarchy: {use} parameterisation ({why})",)
    model = _model_of(settings, priors, problem)
    pot = _potential(model, problem, settings.seed)
    start = laplace_start(problem, settings, priors)
    chain_method = effective_chain_method(settings)
    auto = settings.draws == "auto"
    first = _first_auto_draws(settings) if auto else int(settings.draws)
    config = SamplerConfig(settings.warmup, first, settings.target_accept,
                           dense_mass=settings.dense_mass, adapt_mass=settings.adapt_mass)
    chol = jnp.linalg.cholesky(start.covariance)
    more = _until_converged(pot, problem, settings) if auto else None
    draws = run_nuts(pot.energy, problem, start.x, chol, config, settings.chains,
                     settings.seed, chain_method, progress=settings.progress_bar, more=more,
                     max_draws=settings.max_draws)
    flat = draws.x.reshape((-1, draws.x.shape[-1]))
    values = pot.constrain_all(problem, jnp.asarray(flat))
    samples = {k: np.asarray(v).reshape(draws.x.shape[:2] + np.shape(v)[1:])
               for k, v in values.items()}
    stats = {"diverging": draws.diverging, "num_steps": draws.num_steps,
             "accept_prob": draws.accept_prob, "potential_energy": draws.potential_energy}
    return Fit(samples, stats, settings.noise, chain_method, draws.seconds,
               draws.warmup_num_steps, settings.include_weight, notes)


R_HAT_TARGET = 1.01


def _first_auto_draws(settings: InferenceSettings) -> int:
    """Draws per chain before the first convergence check of ``draws="auto"``: the
    ESS target over the chains at an efficiency of 2/3 (well-mixed NUTS draws of
    these posteriors reach 0.3-1 effective draws per draw)."""
    return max(50, math.ceil(1.5 * settings.ess_target / settings.chains))


def population_draws(values: dict, chains: int) -> dict:
    """The population-level parameters (:data:`~granular_hammer.inference.sites.SUMMARY_HEAD`)
    of constrained draws ``(chain * draw, ...)``, as ``(chain, draw)`` arrays, one per
    scalar (a vector parameter such as one lambda per container gives one per entry)."""
    out = {}
    for name in sites.SUMMARY_HEAD:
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


def convergence(population: dict) -> tuple[float, float, float]:
    """``(max R-hat, min bulk ESS, min tail ESS)`` over the population draws."""
    import arviz as az

    r_hat, bulk, tail = [], [], []
    for v in population.values():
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
    ``draws="auto"``: done when every population-level parameter has R-hat <= 1.01
    and bulk and tail ESS >= the target; otherwise as many more draws as the ESS
    so far says are missing (+20 %), at least a quarter of those drawn."""

    def more(draws) -> int:
        n = draws.x.shape[1]
        values = pot.constrain_all(problem, jnp.asarray(draws.x.reshape(-1, draws.x.shape[-1])))
        r_hat, bulk, tail = convergence(population_draws(values, settings.chains))
        if r_hat <= R_HAT_TARGET and min(bulk, tail) >= settings.ess_target:
            return 0
        ratio = settings.ess_target / max(min(bulk, tail), 1.0)
        return max(math.ceil(n * (1.2 * ratio - 1.0)), math.ceil(n / 4))

    return more


def infer(dataset: Dataset, settings: InferenceSettings = InferenceSettings(),
          priors: Priors = Priors()):
    """Fit a data set: returns ``(idata, summary_table, diagnostics, problem)``."""
    from granular_hammer.inference.posterior import diagnose, summarize, to_inference_data

    problem = prepare(dataset, settings.model, settings.law)
    fit = run_mcmc(problem, settings, priors)
    problem = replace(problem, notes=tuple(problem.notes) + tuple(fit.notes))
    idata = to_inference_data(fit, problem, settings.seed)
    table = summarize(idata)
    return idata, table, diagnose(idata, table), problem


__all__ = ["Fit", "InferenceSettings", "LaplaceStart", "clear_caches", "effective_chain_method",
           "infer", "init_to_prior_bulk", "laplace_start", "run_mcmc", "series_centres"]
