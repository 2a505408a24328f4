"""Regenerate the shipped synthetic replica data set: ``python data/make_replica.py``.

Writes data/replica/{experiments.csv, impacts.csv, truth.json, truth_per_experiment.csv}.
"""

import argparse
from pathlib import Path

import granular_hammer
from granular_hammer.data import write_dataset, write_json
from granular_hammer.data.replica import TRUTH, make_replica


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(Path(__file__).parent / "replica"))
    args = parser.parse_args()
    dataset, truth = make_replica(seed=args.seed)
    out = write_dataset(dataset, args.out)
    truth.to_csv(out / "truth_per_experiment.csv", index=False)
    meta = {"synthetic": True, "seed": args.seed, "generator": "data/make_replica.py",
            "package_version": granular_hammer.__version__, "model": "paper's model "
            "(inertial drag + unbounded z^2 friction, Janssen-like exp(z/lambda) friction "
            "where d/D >= confined_above), no weight, no tip pressure", **TRUTH}
    write_json(out / "truth.json", meta)
    print(f"wrote {len(dataset.experiments)} experiments, {len(dataset.impacts)} depths to {out}")


if __name__ == "__main__":
    main()
