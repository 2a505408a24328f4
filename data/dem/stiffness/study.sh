#!/usr/bin/env bash
# The stiffness convergence study (issue 37.3): the 40 mm tube (d/D = 0.40, h = 6 cm) at
# k_n = 12000, 48000 and 192000 N/m (16x), the same pour settled again at each, no drag.
# Two lanes, one core each: the stiffest (the longest) then the control (the 12000 N/m
# pour settled again at 12000, tube40_k012000_resettled.toml), and 48000 then 12000;
# both run under `nice`, so that work in the foreground takes a core first. The
# 12000 N/m pour is kept as beds/tube40_k012000.restart.gz (gitignored): the other
# beds are that pour settled again.
# Resumable like any campaign (restart files here, compact checkpoints in git).
#
#   nohup data/dem/stiffness/study.sh [COMMIT_CHECKPOINTS_AT] > study.log 2>&1 &
#
# Every 10 minutes the small files (states, data sets, provenance, the beds' JSON) are
# committed; the compact checkpoints (about 1 MB a series) once, at the time
# COMMIT_CHECKPOINTS_AT (anything `date -d` reads; default: 2 h 30 min from now), so
# that a later session resumes each series from there.
set -uo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1
here=data/dem/stiffness
checkpoints_at=$(date -d "${1:-now + 150 minutes}" +%s)
gh=.venv/bin/granular-hammer

lane() {  # spec stems, one after the other
  for stem in "$@"; do
    "$gh" dem "$here/$stem.toml" --out "$here/$stem" || echo "lane: $stem exited with $?"
  done
}

keep_pour() {  # the 12000 N/m pour, kept for the control (the other beds are it re-settled)
  # A fresh machine pours it again in a scratch campaign (one blow; the pour is
  # deterministic: made again on 2026-12-22 it was the same to every digit).
  local pour=$here/beds/tube40_k012000.restart.gz scratch=$here/beds/pour_k012000
  if [ ! -e "$pour" ]; then
    "$gh" dem "$here/tube40_k012000.toml" --out "$scratch" --max-blows 1 \
      || echo "keep_pour: exited with $?"
    cp "$scratch/state/beds/tube40.restart.gz" "$pour" || echo "keep_pour: no pour to keep"
    cp "$scratch/state/beds/tube40.json" "${pour%.restart.gz}.json"
  fi
}

small_files() {
  git ls-files --others --modified --exclude-standard -- "$here" \
    | grep -E '(state\.json|experiments\.csv|impacts\.csv|provenance\.json|beds/[^/]*\.json)$'
}

commit() {  # message, paths...
  local message=$1; shift
  [ "$#" -gt 0 ] || return 0
  for try in 1 2 3 4 5; do
    if git add -- "$@" && git commit -q -m "$message" -- "$@"; then return 0; fi
    sleep 7  # another commit held the index
  done
  echo "commit failed: $message"
}

# lane A: the stiffest, then the control once the kept pour exists; lane B: the pour
# kept, 48000, 12000 (a finished series returns at once)
nice -n 10 bash -c "$(declare -f lane); gh=$gh here=$here; lane tube40_k192000;
  until [ -e $here/beds/tube40_k012000.json ]; do sleep 30; done;
  lane tube40_k012000_resettled" > "$here/lane_k192000.log" 2>&1 &
a=$!
nice -n 10 bash -c "$(declare -f lane keep_pour); gh=$gh here=$here; keep_pour;
  lane tube40_k048000 tube40_k012000" > "$here/lane_k048000_k012000.log" 2>&1 &
b=$!
committed_checkpoints=0
while kill -0 "$a" 2>/dev/null || kill -0 "$b" 2>/dev/null; do
  sleep 600
  mapfile -t files < <(small_files)
  commit "DEM stiffness study (issue 37): progress $(date -u +%H:%M) UTC" "${files[@]}"
  if [ "$committed_checkpoints" = 0 ] && [ "$(date +%s)" -ge "$checkpoints_at" ]; then
    mapfile -t files < <(git ls-files --others --deleted --modified --exclude-standard \
                         -- "$here" | grep -E '\.compact\.npz$')
    commit "DEM stiffness study (issue 37): compact checkpoints to resume from" "${files[@]}"
    committed_checkpoints=1
  fi
done
mapfile -t files < <(small_files)
commit "DEM stiffness study (issue 37): lanes ended $(date -u +%H:%M) UTC" "${files[@]}"
echo "study: both lanes ended"
