"""Does the posterior's spread in the other coordinates grow with a signed scale? (issue
38.6: why the importance path is narrow on clean tubes)

    .venv/bin/python benchmarks/importance_conditional_spread.py --data confined --seed 1

Runs ``infer`` with ``--sampler importance`` on a regime of ``regimes.py``, keeps the
importance sample it judged (draws and PSIS weights, in numpyro's unconstrained
coordinates), and prints for each signed scale (the spreads, the increment scatter)
the weighted sd of every other coordinate within four bins of |scale| (cut at the
proposal draws' 50, 80 and 95 % points), relative to the first bin, and the weight in
each bin. The split proposal holds the other coordinates' conditional covariance
fixed at the mode's (where the scales are near zero); a ratio above 1 in the bins
that carry weight is posterior spread the proposal does not cover there.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))  # the regime benchmark's campaign

from regimes import REGIMES, campaign  # noqa: E402

from granular_hammer.inference import importance  # noqa: E402
from granular_hammer.inference.fit import InferenceSettings, infer  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="confined", choices=sorted(REGIMES))
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    import numpyro

    numpyro.set_host_device_count(4)
    kept = {}
    original = importance.importance_sample

    def keep(pot, problem, *rest, **options):
        result = original(pot, problem, *rest, **options)
        kept.update(pot=pot, problem=problem, result=result)
        return result

    importance.importance_sample = keep  # read by mcmc.importance_fit at call time
    data = campaign(*REGIMES[args.data], confined=args.data == "confined")
    infer(data, InferenceSettings(progress_bar=False, seed=args.seed, sampler="importance"))
    pot, result = kept["pot"], kept["result"]
    names = {}
    for name, value in pot.layout.unravel(np.arange(pot.layout.size, dtype=float)).items():
        for position, j in enumerate(np.atleast_1d(np.asarray(value, dtype=int)).ravel()):
            names[int(j)] = f"{name}[{position}]"
    heavy = importance.scale_coordinates(pot, kept["problem"])
    x, w = result.x, result.weights
    print(f"{args.data}, seed {args.seed}: {x.shape[0]} draws, Pareto k-hat "
          f"{result.pareto_k:.2f}, accepted {result.accepted}")
    for h in heavy:
        size = np.abs(x[:, h])
        cuts = np.quantile(size, [0.5, 0.8, 0.95])
        bins = np.digitize(size, cuts)
        share = [float(w[bins == b].sum()) for b in range(4)]
        print(f"\n{names[h]}: |scale| cut at {', '.join(f'{c:.3g}' for c in cuts)}; weight "
              f"per bin {', '.join(f'{s:.3f}' for s in share)}")
        for j in range(x.shape[1]):
            if j in heavy:
                continue
            sds = []
            for b in range(4):
                inside = bins == b
                wb = w[inside] / max(w[inside].sum(), 1e-300)
                centre = wb @ x[inside, j]
                sds.append(np.sqrt(wb @ (x[inside, j] - centre) ** 2))
            print(f"  {names[j]:24s} sd relative to the first bin: "
                  + "  ".join(f"{s / sds[0]:.2f}" for s in sds))


if __name__ == "__main__":
    main()
