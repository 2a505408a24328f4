#!/usr/bin/env bash
# Judges the stiffness study from the series' own states (issue 37.3): writes study.md,
# study.json, depths.csv and study.png here (scripts/dem_study.py; a minute of one core).
# Run it after the series move on; it starts no simulation (study.sh and lanes.sh do).
#
#   data/dem/stiffness/judge.sh
#
# The control is the pour settled again at its own stiffness (chaos and settling alone);
# each --check sets a series beside its variant in one protocol setting, each --compare
# one contact law beside another at glass's modulus.
set -euo pipefail
cd "$(dirname "$0")/../../.."
exec .venv/bin/python scripts/dem_study.py data/dem/stiffness \
  --control tube40_k012000,tube40_k012000_resettled \
  --check damping=tube40_k768000,tube40_k768000_tau10 \
  --check "time step=tube40_k768000,tube40_k768000_dt24" \
  --check "time step at glass's modulus=tube40_hertzve_e63,tube40_hertzve_e63_dt24" \
  --check "end of blow at 15.75 GPa=tube40_hertzve_e16,tube40_hertzve_e16_rest" \
  --check "contacts' damping at glass's modulus=tube40_hertzve_e63,tube40_hertzve_e63_cor09" \
  --compare "Hertz (pair granular) at glass's modulus=tube40_k1536000,tube40_hertz_e63" \
  --compare "viscoelastic Hertz at glass's modulus=tube40_k1536000,tube40_hertzve_e63" \
  "$@"
