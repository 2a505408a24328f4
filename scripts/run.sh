#!/usr/bin/env bash
# Quick start, step 1: set up (first run only), then fit the shipped synthetic replica
# campaign and write the posterior, summary, plots and report to results/.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
.venv/bin/granular-hammer infer --out results "$@"
.venv/bin/granular-hammer report results --out results/report
