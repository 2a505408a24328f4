"""Leave one set-up out: fit the others, predict the held-out series blow by blow.

The test that matters to a user who will run a new set-up: fit every experiment but
one, then predict the held-out experiment's whole series from its set-up alone, as
:mod:`granular_hammer.analysis.plan` would (each posterior draw a new bed preparation drawn
from the hierarchy, the fitted impact-to-impact scatter, the photo error), and ask
whether the measured series lies inside the 94 % predictive band, blow by blow
(``granular-hammer holdout``).
"""

from __future__ import annotations

from dataclasses import replace

import jax
import numpy as np
import pandas as pd

from granular_hammer import choices
from granular_hammer.analysis.plan import Setup, depth_paths, posterior_worlds
from granular_hammer.data.schema import Dataset
from granular_hammer.inference import sites
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.precision import enable_float64
from granular_hammer.units import to_mm

BAND = (0.03, 0.97)
SETUP_COLUMNS = ("impactor_diameter_m", "impactor_mass_kg", "hammer_mass_kg", "drop_height_m",
                 "container_diameter_m", "initial_depth_m")
"""What an experimenter chooses: series that agree in all of these are one set-up, each
series a preparation of its bed (the bulk density is the preparation's, not the
set-up's)."""
LEAVE = choices.HOLDOUT_LEAVE
"""What a hold-out fit leaves out with the held-out series: its set-up (every
preparation of it), the series alone, or every series with its impactor diameter (a
new impactor, predicted from fits of the others: the model's d-scaling put to the
test)."""
LEAVE_NAMES = {"setup": "set-up", "series": "series", "diameter": "impactor diameter"}
"""What each :data:`LEAVE` mode leaves out, in words."""


def setup_of(dataset: Dataset, experiment_id: str) -> Setup:
    return Setup.from_row(dataset.experiments.set_index("experiment_id").loc[experiment_id])


def without(dataset: Dataset, experiment_id: str) -> Dataset:
    keep = dataset.experiments["experiment_id"] != experiment_id
    return Dataset(dataset.experiments[keep].reset_index(drop=True),
                   dataset.impacts[dataset.impacts["experiment_id"] != experiment_id]
                   .reset_index(drop=True), dataset.source + f" (without {experiment_id})")


def same_setup(dataset: Dataset, experiment_id: str) -> list[str]:
    """The experiments of ``experiment_id``'s set-up (itself included, in table order):
    :data:`SETUP_COLUMNS` equal to 1e-6 relative (a depth written as 0.024000000000000007
    in one row and 0.023999999999999994 in another is one z0), two missing container
    diameters counting as equal."""
    table = dataset.experiments.set_index("experiment_id")
    mine = table.loc[experiment_id, list(SETUP_COLUMNS)].to_numpy(float)
    others = table[list(SETUP_COLUMNS)].to_numpy(float)
    equal = np.isclose(others, mine, rtol=1e-6, atol=0.0) | (np.isnan(others) & np.isnan(mine))
    return [exp_id for exp_id, row in zip(table.index, equal, strict=True) if row.all()]


def same_diameter(dataset: Dataset, experiment_id: str) -> list[str]:
    """The experiments (itself included, in table order) whose impactor diameter is
    ``experiment_id``'s, to 1e-6 relative."""
    d = dataset.experiments.set_index("experiment_id")["impactor_diameter_m"]
    return [exp_id for exp_id, di in d.items()
            if np.isclose(di, d.loc[experiment_id], rtol=1e-6, atol=0.0)]


def left_out_with(dataset: Dataset, experiment_id: str, leave: str = "setup") -> tuple:
    """The series a hold-out fit for ``experiment_id`` leaves out (see :data:`LEAVE`)."""
    if leave not in LEAVE:
        raise ValueError(f"unknown leave {leave!r}; use {', '.join(LEAVE)}")
    if leave == "setup":
        return tuple(same_setup(dataset, experiment_id))
    if leave == "diameter":
        return tuple(same_diameter(dataset, experiment_id))
    return (experiment_id,)


def predict_series(posterior, setup: Setup, n_impacts: int, draws: int = 1000,
                   seed: int = 0) -> np.ndarray:
    """``(draws, n_impacts)`` predicted measured depths for a new experiment."""
    worlds = posterior_worlds(posterior, setup, draws, seed)
    rng = np.random.default_rng(seed + 1)
    noise = jax.random.normal(jax.random.PRNGKey(seed), (worlds.n, n_impacts))
    depth = np.asarray(depth_paths(setup, worlds, n_impacts, noise))
    sigma = np.asarray(posterior[sites.NOISE]).reshape(-1)
    pick = rng.choice(sigma.size, size=worlds.n, replace=sigma.size < worlds.n)
    return depth + sigma[pick][:, None] * rng.standard_normal(depth.shape)


def hold_out(dataset: Dataset, settings: InferenceSettings, experiment_ids=None,
             draws: int = 1000, say=print, leave: str = "setup"):
    """For each experiment (default: all), fit the others and predict it.

    ``leave="setup"`` (the default) leaves out every series of the experiment's
    set-up (:func:`same_setup`: another preparation of the same bed is not in the
    fit either), ``"series"`` only the experiment itself (a repeated set-up's other
    preparations stay in: the test of a new preparation of a known set-up),
    ``"diameter"`` every series with its impactor diameter (:func:`same_diameter`: a
    new impactor). One fit per group left out, shared by its series.

    Returns ``(per_blow, per_experiment)``: per blow the measured depth, the
    predictive median and 94 % band and whether the measurement lies inside; per
    experiment the fraction inside, the first blow outside, the fit's verdict and
    the series left out of that fit."""
    enable_float64()  # the package computes in float64 (granular_hammer.precision)
    ids = list(experiment_ids or dataset.experiment_ids)
    rows, summary, fits = [], [], {}
    for exp_id in ids:
        left_out = left_out_with(dataset, exp_id, leave)
        if len(left_out) == len(dataset.experiment_ids):
            say(f"{exp_id}: not predicted (every series shares its {LEAVE_NAMES[leave]}: "
                "nothing left to fit)")
            continue
        train = dataset
        for other in left_out:
            train = without(train, other)
        confined = (settings.model != "unbounded") and np.isfinite(
            setup_of(dataset, exp_id).container_diameter)
        if left_out not in fits:
            fits[left_out] = infer(train, replace(settings, progress_bar=False))
        idata, _, diagnostics, _ = fits[left_out]
        series = dataset.impacts[dataset.impacts["experiment_id"] == exp_id].sort_values(
            "impact")
        n = int(series["impact"].max())
        try:
            predicted = predict_series(idata.posterior, setup_of(dataset, exp_id), n, draws,
                                       settings.seed)
        except ValueError as err:  # e.g. confined set-up, no confined training data
            say(f"{exp_id}: not predicted ({err})")
            continue
        lo, mid, hi = np.quantile(predicted, [BAND[0], 0.5, BAND[1]], axis=0)
        k = series["impact"].to_numpy() - 1
        z = series["depth_m"].to_numpy()
        inside = (z >= lo[k]) & (z <= hi[k])
        for j, zi, ins in zip(k, z, inside, strict=True):
            rows.append({"experiment_id": exp_id, "impact": j + 1, "depth_m": zi,
                         "median_m": mid[j], "lo_m": lo[j], "hi_m": hi[j], "inside": bool(ins)})
        outside = np.flatnonzero(~inside)
        summary.append({"experiment_id": exp_id, "blows": len(z),
                        "inside_fraction": float(inside.mean()),
                        "first_outside": int(k[outside[0]] + 1) if outside.size else None,
                        "last_depth_m": float(z[-1]), "last_median_m": float(mid[k[-1]]),
                        "last_lo_m": float(lo[k[-1]]), "last_hi_m": float(hi[k[-1]]),
                        "confined_law": bool(confined), "fit_ok": diagnostics.ok,
                        "fit_max_r_hat": diagnostics.max_r_hat,
                        "fit_divergences": diagnostics.divergences,
                        "fit_target_accept": diagnostics.target_accept,
                        "left_out": ",".join(left_out)})
        say(f"{exp_id}: {inside.mean():.0%} of {len(z)} blows inside the 94% band "
            f"(last blow: {to_mm(z[-1]):.1f} mm, predicted {to_mm(mid[k[-1]]):.1f} "
            f"[{to_mm(lo[k[-1]]):.1f}, {to_mm(hi[k[-1]]):.1f}] mm)")
    return pd.DataFrame(rows), pd.DataFrame(summary)


__all__ = ["LEAVE", "LEAVE_NAMES", "SETUP_COLUMNS", "hold_out",
           "left_out_with", "predict_series", "same_diameter", "same_setup", "setup_of", "without"]
