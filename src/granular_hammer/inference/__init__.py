"""Inference: problem preparation, priors and the numpyro model, likelihoods, NUTS,
posterior conversion and diagnostics, model comparison.

* :mod:`~granular_hammer.inference.problem`: a data set as padded arrays with a law
  per experiment (:class:`Problem`);
* :mod:`~granular_hammer.inference.model`: priors and the numpyro model;
* :mod:`~granular_hammer.inference.sites`: the names of its sites;
* :mod:`~granular_hammer.inference.kalman`, :mod:`~granular_hammer.inference.likelihood`:
  the Kalman filter and the two campaign likelihoods with their forward-mode gradient;
* :mod:`~granular_hammer.inference.sampling`: NUTS in whitened coordinates;
* :mod:`~granular_hammer.inference.fit`: settings, Laplace start, ``run_mcmc``, ``infer``;
* :mod:`~granular_hammer.inference.posterior`: ArviZ conversion, summary, verdict;
* :mod:`~granular_hammer.inference.compare`: PSIS-LOO and leave-future-out.

Float64 throughout. Names below are loaded on first use (the package's data layer
and ``sites`` stay light).
"""

from __future__ import annotations

import importlib

_PUBLIC = {
    "Problem": "problem", "prepare": "problem", "law_of": "problem",
    "Priors": "model", "campaign_model": "model", "bound_model": "model",
    "InferenceSettings": "fit", "Fit": "fit", "LaplaceStart": "fit", "laplace_start": "fit",
    "run_mcmc": "fit", "infer": "fit", "clear_caches": "fit",
    "effective_chain_method": "fit", "init_to_prior_bulk": "fit",
    "Diagnostics": "posterior", "diagnose": "posterior", "summarize": "posterior",
    "to_inference_data": "posterior",
    "compare_models": "compare",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name):
    if name in _PUBLIC:
        module = importlib.import_module(f"granular_hammer.inference.{_PUBLIC[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'granular_hammer.inference' has no attribute {name!r}")
