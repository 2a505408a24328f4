#!/usr/bin/env bash
# The stiffness convergence study's first three stiffnesses (issue 37.3): the 40 mm tube
# (d/D = 0.40, h = 6 cm) at k_n = 12000, 48000 and 192000 N/m (16x), the same pour
# settled again at each, no drag, and the control (the 12000 N/m pour settled again at
# 12000, tube40_k012000_resettled.toml). All four finished 30 blows on 2026-12-22; run
# again, each returns at once. Two lanes, one core each (lanes.sh: the pour kept first,
# progress committed every 10 minutes, the compact checkpoints once at
# COMMIT_CHECKPOINTS_AT, default 2 h 30 min from now):
#
#   nohup data/dem/stiffness/study.sh [COMMIT_CHECKPOINTS_AT] > study.log 2>&1 &
#
# The two stiffer points (384000 and 768000 N/m) run the same way:
#
#   nohup data/dem/stiffness/lanes.sh TIME tube40_k768000 tube40_k384000 > lanes.log 2>&1 &
exec "$(dirname "$0")/lanes.sh" "${1:-now + 150 minutes}" \
  tube40_k192000,tube40_k012000_resettled tube40_k048000,tube40_k012000
