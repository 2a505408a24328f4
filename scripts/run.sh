#!/usr/bin/env bash
# Quick start, step 1: set up (first run only), then fit the shipped synthetic replica
# campaign and write the posterior, summary, plots and diagnostics to results/, then
# the paper's analysis with the posterior to results/report/.
# Extra arguments are passed to `granular-hammer infer` (e.g. --warmup 1000 --draws 1000).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
.venv/bin/granular-hammer infer --out results "$@"  # 4 parallel chains, 150 warm-up, draws auto
.venv/bin/granular-hammer report results --out results/report
