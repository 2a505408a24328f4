"""A synthetic replica of the paper's experimental campaign (its data are not public).

The experiment table follows the set-ups of Figs. 1b, 2a-c and 4 of Seguin,
Bertho & Darbois Texier; the depths are simulated from the paper's model with
stated truths and realistic noise. Everything is seeded: the same seed gives the
same data set on every machine (to floating-point round-off).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from granular_hammer.data.schema import Dataset, confinement, validate_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.paper import CONFINED_ABOVE

HAMMER_MASS = 0.209  # [kg]
INITIAL_DEPTH = 0.05  # [m]
PACKING_FRACTION = 0.62
GRAINS = {  # material: (grain density [kg m^-3], grain diameter [m])
    "plastic": (920.0, 1.0e-3),
    "glass": (2500.0, 0.45e-3),
    "steel": (7740.0, 2.0e-3),
}

TRUTH = {
    "K_v": 6.0,  # population inertial prefactor (the paper's estimate)
    "K_z": 15.0,  # population friction prefactor (the paper's estimate)
    "janssen_ratio": 0.25,  # lambda = janssen_ratio * D, i.e. D / (4 mu K) with mu K = 1
    "confined_above": CONFINED_ABOVE,  # the confined law is used where d/D >= this
    "prefactor_scatter": 0.15,  # log-sd of K_v and K_z between preparations
    "increment_scatter": 0.10,  # log-sd of each blow's increment (grain-scale randomness)
    "measurement_noise_m": 0.3e-3,  # sd of the photo measurement error
    "missing_fraction": 0.03,  # photos missed at random (never the last one)
    "impacts": 80,  # blows per series (Fig. 1b: 125)
    "fig1b_impacts": 125,
}


def _row(exp_id, figure, d, m0, h, material, container=np.nan, hammer=HAMMER_MASS):
    rho_g, d_g = GRAINS[material]
    return {
        "experiment_id": exp_id, "impactor_diameter_m": d, "impactor_mass_kg": m0,
        "hammer_mass_kg": hammer, "drop_height_m": h,
        "bulk_density_kg_m3": round(PACKING_FRACTION * rho_g, 1),
        "container_diameter_m": container, "initial_depth_m": INITIAL_DEPTH,
        "grain_material": material, "grain_diameter_m": d_g, "figure": figure,
    }


def replica_experiments() -> pd.DataFrame:
    """The experiment table of the replica campaign (validated)."""
    rows = [_row("fig1b", "1b", 0.050, 0.460, 0.255, "glass")]
    for h in (0.10, 0.20, 0.30, 0.40):
        rows.append(_row(f"fig2a_h{int(h * 1000)}", "2a", 0.033, 0.210, h, "glass"))
    # same energy E = m_i g h = 0.52 J from two (m_i, h) pairs
    rows.append(_row("fig2a_mi105_h510", "2a", 0.033, 0.210, 0.510, "glass", hammer=0.1045))
    rows.append(_row("fig2a_mi418_h128", "2a", 0.033, 0.210, 0.1275, "glass", hammer=0.418))
    for d in (0.016, 0.025, 0.040, 0.050):
        rows.append(_row(f"fig2b_d{int(d * 1000)}", "2b", d, 0.210, 0.255, "glass"))
    for material in ("plastic", "glass", "steel"):
        rows.append(_row(f"fig2c_{material}", "2c", 0.033, 0.210, 0.255, material))
    for ratio in (0.1, 0.2, 0.25, 0.3, 0.35, 0.4):
        rows.append(_row(f"fig4_dD{int(round(ratio * 100)):02d}", "4", 0.033, 0.210, 0.255,
                         "glass", container=round(0.033 / ratio, 4)))
    table = pd.DataFrame(rows)
    as_text = table.map(lambda v: "" if isinstance(v, float) and np.isnan(v) else repr(v)
                        if isinstance(v, float) else str(v))
    return validate_experiments(as_text, "replica experiments")


def replica_truth_per_experiment(experiments: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """Per-experiment true prefactors (preparation scatter) and lambda (NaN: unbounded)."""
    rng = np.random.default_rng([seed, 1])
    n = len(experiments)
    scatter = TRUTH["prefactor_scatter"]
    big_d = experiments["container_diameter_m"].to_numpy(float)
    ratio = confinement(experiments)
    confined = ratio >= TRUTH["confined_above"]
    return pd.DataFrame({
        "experiment_id": experiments["experiment_id"].to_numpy(),
        "K_v": TRUTH["K_v"] * np.exp(scatter * rng.standard_normal(n)),
        "K_z": TRUTH["K_z"] * np.exp(scatter * rng.standard_normal(n)),
        "lambda_m": np.where(confined, TRUTH["janssen_ratio"] * big_d, np.nan),
        "confinement": ratio,
    })


def make_replica(seed: int = 0, noise: bool = True) -> tuple[Dataset, pd.DataFrame]:
    """Simulate the replica campaign; returns the data set and the per-experiment truths.

    With ``noise=False`` the depths are the model's (population prefactors, no
    scatter), which the tests compare with the simulator directly.
    """
    experiments = replica_experiments()
    truth = replica_truth_per_experiment(experiments, seed)
    counts = np.where(experiments["experiment_id"] == "fig1b", TRUTH["fig1b_impacts"],
                      TRUTH["impacts"])
    if noise:
        kv, kz = truth["K_v"].to_numpy(), truth["K_z"].to_numpy()
    else:
        kv, kz = TRUTH["K_v"], TRUTH["K_z"]
    dataset = simulate_dataset(
        experiments, kv, kz, janssen_length=truth["lambda_m"].to_numpy(), n_impacts=counts,
        noise_m=TRUTH["measurement_noise_m"] if noise else 0.0,
        increment_scatter=TRUTH["increment_scatter"] if noise else 0.0,
        missing_fraction=TRUTH["missing_fraction"] if noise else 0.0, seed=seed,
        source="replica")
    return dataset, truth


__all__ = ["TRUTH", "make_replica", "replica_experiments", "replica_truth_per_experiment"]
