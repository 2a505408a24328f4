"""What the ``infer`` command pays in imports before it computes anything.

    python benchmarks/imports.py [--repeat 3]

Each repeat runs a new interpreter with ``-X importtime`` on the modules that
``granular-hammer infer`` imports (the command line, the fit, ArviZ, the plots) and
prints, as medians over the repeats: the whole import's wall clock, and the
cumulative time of the packages that take the most (each counted where it is first
imported, so a package's figure excludes what an earlier one already loaded). The
line for ``ml_dtypes._ml_dtypes_ext`` is the reason for ``ml_dtypes!=0.7.0`` in
``pyproject.toml``: that release's extension took 1.4 s to load, 0.6.0's 0.01 s.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import time
from importlib.metadata import version

IMPORTS = ("import granular_hammer.cli, granular_hammer.cli.fitting; "
           "from granular_hammer.inference.fit import infer; "
           "from granular_hammer.viz.plots import pair_plot; import arviz")
"""The command's imports, in its order (the parser first, the fit once the data pass)."""

WATCHED = ("jax", "ml_dtypes._ml_dtypes_ext", "numpyro", "diffrax", "arviz", "pandas",
           "matplotlib.pyplot", "scipy.optimize", "granular_hammer.cli")


def one_run() -> tuple[float, dict[str, float]]:
    """Wall clock of the imports and the cumulative seconds of each watched module."""
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-X", "importtime", "-c", IMPORTS],
                         capture_output=True, text=True, check=True)
    wall = time.perf_counter() - start
    seconds = {}
    for line in run.stderr.splitlines():
        found = re.match(r"import time:\s+\d+ \|\s+(\d+) \|\s*(\S+)$", line)
        if found and found.group(2) in WATCHED and found.group(2) not in seconds:
            seconds[found.group(2)] = int(found.group(1)) / 1e6
    return wall, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    one_run()  # the files into the page cache: the first import after a boot reads disk
    runs = [one_run() for _ in range(args.repeat)]
    print(f"infer's imports: {statistics.median(r[0] for r in runs):.2f} s wall "
          f"(median of {args.repeat}; ml_dtypes {version('ml_dtypes')}, jax {version('jax')}, "
          f"numpy {version('numpy')})")
    for name in WATCHED:
        values = [r[1][name] for r in runs if name in r[1]]
        if values:
            print(f"  {name:28s} {statistics.median(values):6.2f} s")


if __name__ == "__main__":
    main()
