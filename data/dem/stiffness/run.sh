#!/usr/bin/env bash
# The sensitivity check of the campaign's end-of-blow rule and contact stiffness:
# the 40 mm tube series with k_n = 12000 N/m (4x the campaign's) and a drag of 10 and
# 30 ms while coming to rest (one core, about an hour; resumable like the campaign).
set -euo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1
.venv/bin/granular-hammer dem data/dem/stiffness/k12000_tau10.toml --out data/dem/stiffness/k12000_tau10
mkdir -p data/dem/stiffness/k12000_tau30/state/beds
# the same bed preparation for both (prepared under the first run)
cp -n data/dem/stiffness/k12000_tau10/state/beds/tube40.* data/dem/stiffness/k12000_tau30/state/beds/ 2>/dev/null || true
.venv/bin/granular-hammer dem data/dem/stiffness/k12000_tau30.toml --out data/dem/stiffness/k12000_tau30
