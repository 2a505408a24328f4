"""Where should the importance path move its proposal after a first round fails?
(issue 38.2, confined data)

    .venv/bin/python benchmarks/importance_moves.py --data-seeds 1,0 --seeds 0,1,2,3 \
        --out benchmarks/results/importance_moves.csv

On four clean tubes (the confined regime of ``regimes.py``) the first round, drawn
from the conditional proposal, has k-hat 0.6-0.85 at every seed tried, and the second
round, a split Student-t at the first round's weighted moments, decides whether the
fit stays on the importance path. Per data seed and seed this runs the first round
(``importance_sample(rounds=1)``) and then one second round of ``--draws`` draws from
each candidate move, all from the same first round:

- ``moments``: the package's move (the weighted covariance, shrunk towards the first
  proposal's by the weights' ESS, times 1.2);
- ``moments_x1.5``: the same, times 1.5;
- ``tempered``: moments of the weights to the power 1/2 (a wider, steadier estimate);
- ``floored``: the weighted covariance never narrower than the first proposal's own
  draws in any direction (eigenvalues floored at 1, whitened by the draws' covariance);
- ``pooled``: the package's move, its draws and the first round's judged as one sample
  under the mixture of the two proposals (the balance heuristic of multiple importance
  sampling).

Printed and written per candidate: k-hat, the smallest judged ESS, and K_z's weighted
mean and sd (compare with a NUTS run: ``importance_k_rule.py --nuts-reference``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))  # the regime benchmark's campaign

from regimes import campaign  # noqa: E402

import granular_hammer as gh  # noqa: E402
from granular_hammer.inference import importance as imp  # noqa: E402
from granular_hammer.inference.fit import InferenceSettings  # noqa: E402
from granular_hammer.inference.mcmc import sampled_problem  # noqa: E402
from granular_hammer.inference.mode import laplace_start  # noqa: E402
from granular_hammer.inference.model import Priors  # noqa: E402
from granular_hammer.inference.potential import constrained, potential  # noqa: E402
from granular_hammer.inference.problem import prepare  # noqa: E402
from granular_hammer.inference.proposals import SplitProposal, Symmetrised  # noqa: E402
from granular_hammer.inference.settings import model_of  # noqa: E402


def setup(data_seed: int, settings: InferenceSettings, priors: Priors):
    """The potential, problem and Laplace start that ``infer`` would use."""
    problem = prepare(campaign(0.0, 0.0, confined=True, seed=data_seed), settings.model,
                      settings.law)
    problem, separate, _ = sampled_problem(problem, settings, priors)
    pot = potential(model_of(settings, priors, problem), problem)
    return pot, problem, laplace_start(problem, settings, priors, separate)


def k_z(pot, problem, x, weights) -> tuple[float, float]:
    keep = weights > 0
    values = np.asarray(constrained(pot, problem, x[keep])["K_z"]).reshape(-1)
    w = weights[keep]
    mean = float(w @ values)
    return mean, math.sqrt(float(w @ (values - mean) ** 2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data-seeds", default="1,0")
    parser.add_argument("--seeds", default="0,1,2,3")
    parser.add_argument("--draws", type=int, default=24000)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    gh.enable_float64()
    settings, priors = InferenceSettings(progress_bar=False), Priors()
    rows = []
    for data_seed in (int(s) for s in args.data_seeds.split(",")):
        pot, problem, start = setup(data_seed, settings, priors)
        flips, heavy = imp.sign_flips(pot, problem), imp.scale_coordinates(pot, problem)
        mode = np.asarray(start.x)
        first_cov = imp.widened(pot, problem, mode, np.asarray(start.covariance))
        for seed in (int(s) for s in args.seeds.split(",")):
            first = imp.importance_sample(pot, problem, mode, np.asarray(start.covariance),
                                          seed, settings.ess_target, rounds=1)
            folded = imp.fold(first.x, mode, first_cov, flips, heavy)

            def moments(w, folded=folded):
                m = w @ folded
                c = folded - m
                return m, (c * w[:, None]).T @ c

            w = first.weights
            share = min(1.0, 1.0 / (1.0 + np.sum(w**2) * 50.0))
            mean, cov = moments(w)
            shrunk = share * cov + (1.0 - share) * first_cov
            tempered = np.sqrt(w) / np.sqrt(w).sum()
            draws_cov = np.cov(folded.T)
            chol = np.linalg.cholesky(draws_cov)
            inverse = np.linalg.inv(chol)
            values, vectors = np.linalg.eigh(inverse @ cov @ inverse.T)
            floored = chol @ (vectors * np.maximum(values, 1.0)) @ vectors.T @ chol.T
            candidates = {"moments": (mean, 1.2 * shrunk), "moments_x1.5": (mean, 1.5 * shrunk),
                          "tempered": (moments(tempered)[0], 1.2 * moments(tempered)[1]),
                          "floored": (mean, floored)}
            rng = np.random.default_rng(seed + 1)
            row0 = {"data_seed": data_seed, "seed": seed, "first_k": first.pareto_k,
                    "first_min_ess": first.min_ess, "first_draws": first.x.shape[0]}
            for name, (m, c) in candidates.items():
                q = Symmetrised(SplitProposal.of(m, c, heavy), flips)
                start_s = time.perf_counter()
                x = q.draw(rng, args.draws)
                log_q = q.log_density(x)
                energy = imp.potential_energies(pot, problem, x)
                judged = imp._judge(pot, problem, x, log_q, energy, m, c, flips,
                                    settings.ess_target, 2, start_s, imp.CONFINED_K_MAX)
                rows.append({**row0, "move": name, "draws": args.draws, "k": judged.pareto_k,
                             "min_ess": judged.min_ess,
                             **dict(zip(("K_z", "K_z_sd"), k_z(pot, problem, x, judged.weights),
                                        strict=True))})
                if name == "moments":
                    # both rounds as one sample, under the mixture of both proposals
                    # (the first round's proposal density recomputed on every draw)
                    first_q = Symmetrised(imp.conditional_laplace(
                        pot, problem, mode, first_cov, flips, heavy), flips)
                    xs = np.concatenate([first.x, x])
                    n1, n2 = first.x.shape[0], x.shape[0]
                    mix = np.logaddexp(math.log(n1 / (n1 + n2)) + first_q.log_density(xs),
                                       math.log(n2 / (n1 + n2)) + q.log_density(xs))
                    pooled = imp._judge(pot, problem, xs, mix,
                                        np.concatenate([first.potential_energy, energy]), m, c,
                                        flips, settings.ess_target, 2, start_s,
                                        imp.CONFINED_K_MAX)
                    rows.append({**row0, "move": "pooled", "draws": n1 + n2,
                                 "k": pooled.pareto_k, "min_ess": pooled.min_ess,
                                 **dict(zip(("K_z", "K_z_sd"),
                                            k_z(pot, problem, xs, pooled.weights), strict=True))})
            print(pd.DataFrame(rows[-5:]).to_string(index=False, float_format="%.4g"),
                  flush=True)
    frame = pd.DataFrame(rows)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        frame.to_csv(args.out, index=False)


if __name__ == "__main__":
    main()
