"""How heavy should the importance proposal's tails be? (issue 38.2: the shipped replica
falls back to NUTS)

    .venv/bin/python benchmarks/importance_tails.py --tails t7,t15,mix0.8 \
        --replica-seeds 0,1,2,3 --tube-data-seeds 1,0 --seeds 0,1,2,3 \
        --out benchmarks/results/importance_tails.csv

The package's proposal is a Student-t with :data:`~granular_hammer.inference.proposals.NU`
(7) degrees of freedom in every coordinate but the signed scales (those have their own,
heavier t). Two data sets pull in opposite directions:

- the shipped replica (``data/replica``, 1,602 blows, 47 unconstrained coordinates):
  its first round (4000 draws) has k-hat well below 0.5 but a smallest judged ESS of
  about 60, so the ESS target of 400 needs more draws than one proposal may have, and
  ``infer`` falls back to NUTS. Here only that first round is run (``rounds=1``); the
  row gives its k-hat, the weights' own ESS (``1 / sum w^2``) and the smallest judged ESS;
- four clean tubes (the confined regime of ``regimes.py``, the data seeds given): every
  round of ``importance_sample`` at the package's defaults; the row gives whether a
  round was accepted, the last round's k-hat and ESS, K_z's weighted mean and sd, and
  the rounds (draws@k-hat).

The tails compared replace the t of the non-scale coordinates (the scales keep theirs):
``tN`` a Student-t with N degrees of freedom (``t7`` is the package's), ``mixP`` a
defensive mixture (Hesterberg 1995): a Gaussian with probability P, else the t7, both
at the same scale. They are swapped in by replacing the proposals module's two kernel
functions for the run (the rest of the package is unchanged). Times are comparable
only within one run (shared cores).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))  # the moves benchmark's set-up

from importance_k_rule import ROUND  # noqa: E402
from importance_moves import k_z, setup  # noqa: E402

import granular_hammer as gh  # noqa: E402
from granular_hammer.data.schema import load_dataset  # noqa: E402
from granular_hammer.inference import importance as imp  # noqa: E402
from granular_hammer.inference import proposals  # noqa: E402
from granular_hammer.inference.fit import InferenceSettings  # noqa: E402
from granular_hammer.inference.mcmc import sampled_problem  # noqa: E402
from granular_hammer.inference.mode import laplace_start  # noqa: E402
from granular_hammer.inference.model import Priors  # noqa: E402
from granular_hammer.inference.potential import potential  # noqa: E402
from granular_hammer.inference.problem import prepare  # noqa: E402
from granular_hammer.inference.settings import model_of  # noqa: E402

REPLICA = Path(__file__).parents[1] / "data" / "replica"
PACKAGE = (proposals._t_kernel, proposals._t_normals)


def use_tails(name: str) -> None:
    """Swap the proposals module's t kernel and draws for the tails ``name``."""
    proposals._t_kernel, proposals._t_normals = PACKAGE
    if name.startswith("t"):
        nu = float(name[1:])

        def kernel(z, _nu=None):
            return PACKAGE[0](z, nu)

        def normals(rng, n, dim, _nu=None):
            return PACKAGE[1](rng, n, dim, nu)
    elif name.startswith("mix"):
        p, nu = float(name[3:]), proposals.NU

        def kernel(z, _nu=None):
            d = z.shape[-1]
            gauss = -0.5 * d * math.log(2.0 * math.pi) - 0.5 * np.sum(z**2, axis=-1)
            return np.logaddexp(math.log(p) + gauss, math.log1p(-p) + PACKAGE[0](z, nu))

        def normals(rng, n, dim, _nu=None):
            z = rng.standard_normal((n, dim))
            scale = np.sqrt(nu / rng.chisquare(nu, size=n))
            return z * np.where(rng.random(n) < p, 1.0, scale)[:, None]
    else:
        raise SystemExit(f"unknown tails {name!r}: tN or mixP")
    proposals._t_kernel, proposals._t_normals = kernel, normals


class Rounds(logging.Handler):
    """The importance module's round lines, as draws@k-hat."""

    def __init__(self):
        super().__init__()
        self.rounds = []

    def emit(self, record):
        found = ROUND.search(record.getMessage())
        if found:
            self.rounds.append(f"{found[2]}@{found[3]}")


def replica_setup(settings: InferenceSettings, priors: Priors):
    problem = prepare(load_dataset(REPLICA), settings.model, settings.law)
    problem, separate, _ = sampled_problem(problem, settings, priors)
    pot = potential(model_of(settings, priors, problem), problem)
    return pot, problem, laplace_start(problem, settings, priors, separate)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tails", default="t7,t15,mix0.8")
    parser.add_argument("--replica-seeds", default="0,1,2,3")
    parser.add_argument("--tube-data-seeds", default="1,0")
    parser.add_argument("--seeds", default="0,1,2,3")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    gh.enable_float64()
    settings, priors = InferenceSettings(progress_bar=False), Priors()
    handler = Rounds()
    logger = logging.getLogger(imp.__name__)
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    tails = args.tails.split(",")
    sets = ([("replica", None)] if args.replica_seeds else []) + [
        ("tubes", int(s)) for s in args.tube_data_seeds.split(",") if s]
    rows = []
    for data, data_seed in sets:
        pot, problem, start = (replica_setup(settings, priors) if data == "replica"
                               else setup(data_seed, settings, priors))
        seeds = args.replica_seeds if data == "replica" else args.seeds
        for name in tails:
            use_tails(name)
            for seed in (int(s) for s in seeds.split(",")):
                handler.rounds.clear()
                begin = time.perf_counter()
                result = imp.importance_sample(pot, problem, np.asarray(start.x),
                                               np.asarray(start.covariance), seed,
                                               settings.ess_target,
                                               rounds=1 if data == "replica" else imp.ROUNDS)
                mean, sd = k_z(pot, problem, result.x, result.weights)
                rows.append({"data": data, "data_seed": data_seed, "tails": name,
                             "seed": seed, "accepted": result.accepted,
                             "draws": result.x.shape[0], "k": result.pareto_k,
                             "weights_ess": 1.0 / np.sum(result.weights**2),
                             "min_ess": result.min_ess, "K_z": mean, "K_z_sd": sd,
                             "rounds": ";".join(handler.rounds),
                             "seconds": time.perf_counter() - begin})
                print(pd.DataFrame(rows[-1:]).to_string(index=False, header=len(rows) == 1,
                                                        float_format="%.4g"), flush=True)
    use_tails("t7")
    if args.out is not None:  # one row per fit
        args.out.parent.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(rows).to_csv(args.out, index=False)


if __name__ == "__main__":
    main()
