"""Which experiment next? Expected information from the posterior (``granular-hammer design``).

For each candidate set-up (drop height, impactor, container, number of blows) the
question is how much one more series of it would shrink the posterior of the
population parameters ``theta = (log K_v, log K_z[, log lambda/D])``.

Method (a Gaussian, Fisher-information approximation, computed for every candidate
and posterior draw at once with ``jax.jacfwd`` and ``vmap``):

1. For a posterior draw, the new series' mean depths ``mu(theta)`` are the model's
   (closed form, or diffrax for a law without one), and its covariance is the one of
   the process-noise model: photo error ``sigma^2 I`` plus the increment scatter
   accumulating along the series, ``s^2 sum_{k <= min(i, j)} Delta_k^2`` (the
   Kalman filter's linear-Gaussian limit). The Fisher information of the series is
   ``F_e = J^T C^{-1} J`` with ``J = d mu / d theta``.
2. A new series is a new bed preparation: it measures its own ``K_e``, which scatters
   around the population with the fitted spreads ``tau`` (hierarchical fits). What it
   tells about the population is ``F = (F_e^{-1} + T)^{-1} = F_e (I + T F_e)^{-1}``
   with ``T = diag(tau_v^2, tau_z^2, 0)``: no series, however long, tells more
   about the population than one preparation's worth.
3. ``F`` is averaged over posterior draws (the expected Fisher information) and
   combined with the current posterior covariance ``S`` of ``theta`` (from the
   draws): the predicted covariance after the series is ``(S^{-1} + F)^{-1}`` and the
   expected information gain about the targets is
   ``0.5 log(det S_TT / det S'_TT)`` nats (exact for a Gaussian posterior and a
   linear-Gaussian model).

Why this rather than nested Monte Carlo: the posteriors of the campaigns here are
close to Gaussian in the log prefactors (the Laplace start whitens them), one series
is linear over the posterior's width in theta, and the Fisher route costs one
forward-mode pass per candidate and draw, where nested Monte Carlo would need a
likelihood evaluation per inner and outer sample. Where the approximation is
doubtful (a posterior far from Gaussian, a candidate that could leave the model's
range) :func:`check_by_refit` measures the realised shrinkage.

A law's own parameter (``K_p``, ``n``, the history exponent ``beta``) is held at
each posterior draw's value, not part of ``theta``: the gain is about the prefactors
given the law, and a candidate is not ranked by what it would tell about the law.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from granular_hammer.data.schema import (
    EXPERIMENT_COLUMNS,
    MAX_IMPACT,
    DataError,
    experiment_fields,
    validate_experiments,
)
from granular_hammer.inference import sites
from granular_hammer.paper import CONFINED_ABOVE
from granular_hammer.physics.laws import JANSSEN, LAWS, law_index, law_named, owned_values
from granular_hammer.physics.ode import campaign_series
from granular_hammer.physics.parameters import Experiment, Prefactors
from granular_hammer.precision import enable_float64

TARGETS = {"K_v,K_z": (sites.K_V, sites.K_Z), "K_v/K_z": "ratio", "K_v": (sites.K_V,),
           "K_z": (sites.K_Z,), "lambda/D": (sites.LAMBDA_OVER_D,),
           "K_z_janssen": (sites.K_Z_JANSSEN,)}
"""Quantities a design can aim at (the names of theta's entries, or the log ratio)."""

IMPACTS_COLUMN = "impacts"


def _flat(posterior, name):
    return np.asarray(posterior[name]).reshape(-1)


def posterior_theta(posterior) -> tuple[np.ndarray, list[str]]:
    """Draws of theta = (log K_v, log K_z[, log lambda/D[, log K_z_janssen]]) and their
    names (``K_z_janssen``: the confined experiments' own population, a fit with
    ``--kz-population per-law``)."""
    names = [sites.K_V, sites.K_Z]
    columns = [np.log(_flat(posterior, sites.K_V)), np.log(_flat(posterior, sites.K_Z))]
    if sites.LAMBDA_OVER_D in posterior:
        names.append(sites.LAMBDA_OVER_D)
        columns.append(np.log(_flat(posterior, sites.LAMBDA_OVER_D)))
        if sites.K_Z_JANSSEN in posterior:
            names.append(sites.K_Z_JANSSEN)
            columns.append(np.log(_flat(posterior, sites.K_Z_JANSSEN)))
    return np.stack(columns, axis=1), names


def default_candidates(dataset, n_impacts: int | None = None, points: int = 10,
                       confined: bool = True) -> pd.DataFrame:
    """A grid around a campaign's set-ups: ``points`` drop heights (log-spaced from
    half the smallest to twice the largest), ``points`` impactor diameters (from 0.7
    of the smallest to 1.3 times the largest), and the container: unbounded and, if
    ``confined``, d/D from 0.1 to 0.45; masses, density and initial depth at the
    campaign's medians, ``n_impacts`` blows (default: the campaign's median)."""
    e = dataset.experiments
    if n_impacts is None:
        n_impacts = int(dataset.impacts.groupby("experiment_id")["impact"].max().median())
    heights = np.geomspace(0.5 * e["drop_height_m"].min(), 2.0 * e["drop_height_m"].max(),
                           points)
    diameters = np.linspace(0.7 * e["impactor_diameter_m"].min(),
                            1.3 * e["impactor_diameter_m"].max(), points)
    ratios = [0.0] + (list(np.linspace(0.1, 0.45, points - 1)) if confined else [])
    rows = []
    for d in diameters:
        for h in heights:
            for r in ratios:
                rows.append({
                    "experiment_id": (f"d{d * 1e3:.1f}_h{h * 1e2:.1f}"
                                      + (f"_dD{r:.2f}" if r else "")),
                    "impactor_diameter_m": d,
                    "impactor_mass_kg": float(e["impactor_mass_kg"].median()),
                    "hammer_mass_kg": float(e["hammer_mass_kg"].median()),
                    "drop_height_m": h,
                    "bulk_density_kg_m3": float(e["bulk_density_kg_m3"].median()),
                    "container_diameter_m": d / r if r else math.nan,
                    "initial_depth_m": float(e["initial_depth_m"].median()),
                    IMPACTS_COLUMN: n_impacts})
    return pd.DataFrame(rows)


def load_candidates(path) -> pd.DataFrame:
    """A candidate table: the ``experiments.csv`` columns plus ``impacts`` (blows)."""
    from granular_hammer.data.schema import file_line, numeric_column, read_csv_file

    path = Path(path)
    frame = read_csv_file(path, EXPERIMENT_COLUMNS + [IMPACTS_COLUMN])
    impacts = numeric_column(frame, path, IMPACTS_COLUMN)
    for i, value in enumerate(impacts):
        if value != int(value) or not 1 <= value <= MAX_IMPACT:
            raise DataError(path, file_line(i), IMPACTS_COLUMN,
                            f"must be a whole number of blows from 1 to {MAX_IMPACT}, "
                            f"got {frame[IMPACTS_COLUMN].iloc[i]!r}")
    table = validate_experiments(frame.drop(columns=[IMPACTS_COLUMN]), path)
    table[IMPACTS_COLUMN] = impacts.astype(int).to_numpy()
    return table


def _kz_column(names: tuple[str, ...], law):
    """theta's column of the K_z that a candidate's preparation draws from: the confined
    experiments' own population where the fit has one, the shared K_z elsewhere."""
    shared = names.index(sites.K_Z)
    if sites.K_Z_JANSSEN not in names:
        return shared
    return jnp.where(law == JANSSEN.index, names.index(sites.K_Z_JANSSEN), shared)


def _series_fisher(theta, draw, candidate, names: tuple[str, ...], n_impacts: int,
                   method: str, include_weight: bool):
    """Population Fisher information (P x P) of one candidate series at one draw;
    ``theta``'s entries are the logs of ``names``; ``draw``: the noise, scatter,
    spreads (``tau_K_v``, ``tau_K_z``) and law parameters (by name) of the draw."""
    fields, law, n_valid = candidate
    big_d = fields["container_diameter"]
    p = theta.shape[0]
    kz_column = _kz_column(names, law)
    law_parameters = {name: jnp.atleast_1d(value)
                      for name, value in owned_values(law, draw["law_parameters"]).items()}

    def mean_depths(t):
        lam = (jnp.where(law == JANSSEN.index,
                         jnp.exp(t[names.index(sites.LAMBDA_OVER_D)]) * big_d, 1.0)
               if sites.LAMBDA_OVER_D in names else jnp.ones(()))
        kz = jnp.exp(t[kz_column])
        prefactors = Prefactors(jnp.exp(t[names.index(sites.K_V)])[None], kz[None],
                                jnp.atleast_1d(lam), law_parameters)
        experiment = Experiment(**{k: jnp.atleast_1d(v) for k, v in fields.items()})
        series = campaign_series(experiment, prefactors, n_impacts, jnp.atleast_1d(law),
                                 method=method, include_weight=include_weight)
        return series.depth[0]

    mu = mean_depths(theta)
    jac = jax.jacfwd(mean_depths)(theta)  # (n, P)
    blows = jnp.arange(n_impacts)
    valid = (blows < n_valid) & jnp.isfinite(mu)
    jac = jnp.where(valid[:, None], jac, 0.0)
    increments = jnp.diff(jnp.concatenate([jnp.atleast_1d(fields["initial_depth"]),
                                           jnp.where(valid, mu, 0.0)]))
    walk = jnp.cumsum(jnp.where(valid, increments**2, 0.0))
    cov = (draw["scatter"]**2 * jnp.minimum(walk[:, None], walk[None, :])
           + draw["noise"]**2 * jnp.eye(n_impacts))
    cov = jnp.where(valid[:, None] & valid[None, :], cov, jnp.eye(n_impacts))
    fisher_e = jac.T @ jnp.linalg.solve(cov, jac)
    # one new preparation: (F_e^-1 + T)^-1 = F_e (I + T F_e)^-1, defined for singular F_e
    spread = jnp.where(jnp.arange(p) == kz_column, draw[sites.TAU_K_Z], 0.0).at[
        names.index(sites.K_V)].set(draw[sites.TAU_K_V])
    t = jnp.diag(spread**2)
    return fisher_e @ jnp.linalg.inv(jnp.eye(p) + t @ fisher_e)


@functools.partial(jax.jit, static_argnames=("names", "n_impacts", "method", "include_weight"))
def _expected_fisher(theta, draws, candidates, names, n_impacts, method, include_weight):
    """Fisher information per candidate (leading axis of every leaf of ``candidates``:
    ``(fields, law, n_valid)``), averaged over the posterior draws (leading axis of
    ``theta`` and of every leaf of ``draws``): one compiled program per shape."""
    def one(theta_s, draw_s, candidate):
        return _series_fisher(theta_s, draw_s, candidate, names, n_impacts, method,
                              include_weight)

    over_draws = jax.vmap(one, in_axes=(0, 0, None))
    per_candidate = jax.vmap(lambda c: over_draws(theta, draws, c).mean(axis=0))
    return per_candidate(candidates)


def expected_information(posterior, candidates: pd.DataFrame, targets: str = "K_v,K_z",
                         n_draws: int = 16, seed: int = 0, chunk: int = 128) -> pd.DataFrame:
    """Rank ``candidates`` (experiment columns plus ``impacts``) by the expected
    information gain about ``targets`` (a key of :data:`TARGETS`) of one more series.

    Returns the candidates with ``eig_nats`` (about the targets), ``eig_all_nats``
    (about all of theta), the predicted posterior sd of K_v, K_z and K_v/K_z after
    the series (``sd_after_*``, delta method from the log scale) and ``rank``.
    """
    enable_float64()  # the package computes in float64 (granular_hammer.precision)
    if targets not in TARGETS:
        raise ValueError(f"unknown target {targets!r}; use one of {', '.join(TARGETS)}")
    rng = np.random.default_rng(seed)
    theta_all, names = posterior_theta(posterior)
    p = theta_all.shape[1]
    cov_post = np.cov(theta_all, rowvar=False)
    pick = rng.choice(theta_all.shape[0], size=min(n_draws, theta_all.shape[0]), replace=False)
    theta = theta_all[pick]
    noise = _flat(posterior, sites.NOISE)[pick]
    scatter = (_flat(posterior, sites.SCATTER)[pick] if sites.SCATTER in posterior
               else np.zeros(pick.size))
    spreads = {name: _flat(posterior, name)[pick] if name in posterior else np.zeros(pick.size)
               for name in (sites.TAU_K_V, sites.TAU_K_Z)}
    open_law = posterior.attrs.get("open_law", "lateral")
    law_parameters = {name: _flat(posterior, name)[pick]
                      for name in law_named(open_law).parameter_names if name in posterior}
    include_weight = bool(posterior.attrs.get("include_weight", 0))

    table = candidates.reset_index(drop=True).copy()
    fields = {k: np.asarray(v, dtype=float) for k, v in experiment_fields(table).items()}
    ratio = fields["impactor_diameter"] / fields["container_diameter"]
    confined = ratio >= CONFINED_ABOVE
    if confined.any() and sites.LAMBDA_OVER_D not in names:
        raise ValueError(f"{int(confined.sum())} candidate(s) have d/D >= {CONFINED_ABOVE}: "
                         "the confined law needs lambda/D, which this posterior lacks (fit "
                         "confined experiments, or leave confined candidates out)")
    law = np.where(confined, JANSSEN.index, law_index(open_law))
    method = "closed_form" if all(LAWS[k].closed_form for k in np.unique(law)) else "quadrature"
    n_valid = table[IMPACTS_COLUMN].to_numpy(int)
    n_impacts = int(n_valid.max())

    draws = jax.tree.map(jnp.asarray, {"noise": noise, "scatter": scatter, **spreads,
                                       "law_parameters": law_parameters})
    fisher = np.empty((len(table), p, p))
    for start in range(0, len(table), chunk):
        index = np.minimum(np.arange(start, start + chunk), len(table) - 1)
        f = {k: jnp.asarray(v[index]) for k, v in fields.items()}
        out = _expected_fisher(jnp.asarray(theta), draws,
                               (f, jnp.asarray(law[index]), jnp.asarray(n_valid[index])),
                               tuple(names), n_impacts, method, include_weight)
        m = min(start + chunk, len(table)) - start
        fisher[start:start + m] = np.asarray(out)[:m]

    precision = np.linalg.inv(cov_post)
    cov_new = np.linalg.inv(precision[None] + fisher)
    selector = TARGETS[targets]

    kv_col, kz_col = names.index(sites.K_V), names.index(sites.K_Z)

    def gain(wanted):
        if wanted == "ratio":
            a = np.zeros(p)
            a[kv_col], a[kz_col] = 1.0, -1.0
            return 0.5 * np.log((a @ cov_post @ a) / np.einsum("i,nij,j->n", a, cov_new, a))
        missing = [name for name in wanted if name not in names]
        if missing:
            raise ValueError(f"target {targets!r} needs {', '.join(missing)} in the "
                             "posterior")
        sub = [names.index(name) for name in wanted]
        before = np.linalg.slogdet(cov_post[np.ix_(sub, sub)])[1]
        after = np.linalg.slogdet(cov_new[:, sub][:, :, sub])[1]
        return 0.5 * (before - after)

    # The sd after the series: the posterior's own sd, shrunk by the predicted ratio of
    # the variances on the log scale (exact for a log-normal posterior).
    kv, kz = np.exp(theta_all[:, kv_col]), np.exp(theta_all[:, kz_col])
    before = {"K_v": float(kv.std(ddof=1)), "K_z": float(kz.std(ddof=1)),
              "K_v/K_z": float((kv / kz).std(ddof=1))}
    ratio_var_post = (cov_post[kv_col, kv_col] + cov_post[kz_col, kz_col]
                      - 2 * cov_post[kv_col, kz_col])
    ratio_var = (cov_new[:, kv_col, kv_col] + cov_new[:, kz_col, kz_col]
                 - 2 * cov_new[:, kv_col, kz_col])
    table["eig_nats"] = gain(selector)
    table["eig_all_nats"] = gain(tuple(names))
    table["sd_after_K_v"] = before["K_v"] * np.sqrt(cov_new[:, kv_col, kv_col]
                                                    / cov_post[kv_col, kv_col])
    table["sd_after_K_z"] = before["K_z"] * np.sqrt(cov_new[:, kz_col, kz_col]
                                                    / cov_post[kz_col, kz_col])
    table["sd_after_K_v_over_K_z"] = before["K_v/K_z"] * np.sqrt(ratio_var / ratio_var_post)
    table["law"] = [LAWS[k].name for k in law]
    table["rank"] = table["eig_nats"].rank(ascending=False, method="first").astype(int)
    table.attrs["sd_before"] = before
    table.attrs["draws"] = int(pick.size)
    return table.sort_values("rank").reset_index(drop=True)


def check_by_refit(dataset, settings, posterior, candidates: pd.DataFrame,
                   replications: int = 3, seed: int = 0, say=None) -> pd.DataFrame:
    """Realised against predicted shrinkage, by simulation: for each candidate row
    (of :func:`expected_information`'s table) and replication, draw a world from the
    posterior (population prefactors, a new preparation from the fitted spreads, the
    fitted increment scatter and photo error), simulate that series, add it to
    ``dataset``, refit with ``settings`` and record the posterior sd of K_v/K_z.
    Returns one row per candidate and replication with ``predicted_sd`` and
    ``realised_sd`` of K_v/K_z."""
    enable_float64()  # the package computes in float64 (granular_hammer.precision)
    from dataclasses import replace

    from granular_hammer.data.schema import Dataset
    from granular_hammer.data.synthetic import simulate_dataset
    from granular_hammer.inference.fit import infer

    rng = np.random.default_rng(seed)
    theta, names = posterior_theta(posterior)
    column = {name: k for k, name in enumerate(names)}
    noise, scatter = _flat(posterior, sites.NOISE), (
        _flat(posterior, sites.SCATTER) if sites.SCATTER in posterior
        else np.zeros(theta.shape[0]))
    tau = [(_flat(posterior, n) if n in posterior else np.zeros(theta.shape[0]))
           for n in (sites.TAU_K_V, sites.TAU_K_Z)]
    rows = []
    for _, candidate in candidates.iterrows():
        cells = {column: ("" if isinstance(candidate[column], float)
                          and math.isnan(candidate[column]) else str(candidate[column]))
                 for column in EXPERIMENT_COLUMNS}
        cells["experiment_id"] = f"design_{candidate['experiment_id']}"
        setup = validate_experiments(pd.DataFrame([cells]), "candidate")
        for r in range(replications):
            s = int(rng.integers(theta.shape[0]))
            confined = sites.LAMBDA_OVER_D in column and candidate[
                "impactor_diameter_m"] / candidate["container_diameter_m"] >= CONFINED_ABOVE
            kz_name = (sites.K_Z_JANSSEN if confined and sites.K_Z_JANSSEN in column
                       else sites.K_Z)
            kv = math.exp(theta[s, column[sites.K_V]] + tau[0][s] * rng.standard_normal())
            kz = math.exp(theta[s, column[kz_name]] + tau[1][s] * rng.standard_normal())
            lam = None
            if confined:
                lam = (math.exp(theta[s, column[sites.LAMBDA_OVER_D]])
                       * float(candidate["container_diameter_m"]))
            new = simulate_dataset(setup, kv, kz, janssen_length=lam,
                                   n_impacts=int(candidate[IMPACTS_COLUMN]), noise_m=noise[s],
                                   increment_scatter=scatter[s], seed=seed * 1000 + r,
                                   solver="closed_form")
            combined = Dataset(pd.concat([dataset.experiments, new.experiments],
                                         ignore_index=True),
                               pd.concat([dataset.impacts, new.impacts], ignore_index=True),
                               dataset.source + " + design check")
            idata, table, diagnostics, _ = infer(combined, replace(settings, seed=seed + r))
            rows.append({"candidate": candidate["experiment_id"], "replication": r,
                         "eig_nats": candidate["eig_nats"],
                         "predicted_sd": candidate["sd_after_K_v_over_K_z"],
                         "realised_sd": float(table.loc["K_v/K_z", "sd"]),
                         "max_r_hat": diagnostics.max_r_hat})
            if say is not None:
                say(f"  {candidate['experiment_id']} replication {r + 1}: sd of K_v/K_z "
                    f"{rows[-1]['realised_sd']:.4g} (predicted {rows[-1]['predicted_sd']:.4g})")
    return pd.DataFrame(rows)


def recommendation(table: pd.DataFrame, targets: str) -> str:
    """One line: which experiment to run next and why."""
    best = table.iloc[0]
    worst = table.iloc[-1]
    before = table.attrs.get("sd_before", {})
    walls = ("unbounded bed" if not np.isfinite(best["container_diameter_m"])
             else f"D = {best['container_diameter_m'] * 1e3:.1f} mm (d/D = "
                  f"{best['impactor_diameter_m'] / best['container_diameter_m']:.2f})")
    line = (f"run next: {best['experiment_id']} (d = {best['impactor_diameter_m'] * 1e3:.1f} mm, "
            f"h = {best['drop_height_m'] * 1e2:.1f} cm, {walls}, {int(best[IMPACTS_COLUMN])} "
            f"blows): expected gain {best['eig_nats']:.3f} nats about {targets}, sd of K_v/K_z "
            f"{before.get('K_v/K_z', float('nan')):.3g} -> {best['sd_after_K_v_over_K_z']:.3g}")
    return line + (f"; the least useful candidate ({worst['experiment_id']}) gains "
                   f"{worst['eig_nats']:.3f} nats")


__all__ = ["IMPACTS_COLUMN", "TARGETS", "check_by_refit", "default_candidates",
           "expected_information", "load_candidates", "posterior_theta", "recommendation"]
