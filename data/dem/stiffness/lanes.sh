#!/usr/bin/env bash
# Runs the stiffness study's series (issue 37.3) in lanes, one core each, under `nice`
# (work in the foreground takes a core first), resumable like any campaign (restart
# files here, compact checkpoints in git), committing as it goes.
#
#   nohup data/dem/stiffness/lanes.sh [--after PID] CHECKPOINTS_AT LANE... > lanes.log 2>&1 &
#
# A LANE is spec stems joined by commas, run one after the other (a finished series
# returns at once), e.g. tube40_k384000 or tube40_k048000,tube40_k012000. --after PID:
# start once that process has ended (another run of the study). Every series but a
# pour's own settles a 12000 N/m pour again (resettle_from = "beds/<pour>.restart.gz",
# <pour>.toml the spec that pours it: tube40_k012000 for the tube, wide16_k012000 for
# the periodic bed); where a lane's pour is missing (a fresh machine) it is poured again
# first, in a scratch campaign of one blow (the tube's about 4 minutes, the periodic
# bed's about an hour; the pour is deterministic: the tube's, made again on 2026-12-22,
# was the same to every digit). Every 10 minutes the small files (states, data sets, provenance, the
# beds' JSON) are committed; the compact checkpoints (about 1 MB a series) once, at
# CHECKPOINTS_AT (anything `date -d` reads, in the future: a full date, since "01:25"
# read before midnight is the day gone), the lanes' own series only, so that a
# later session resumes each series from there (at most one such commit per series
# and session).
set -uo pipefail
cd "$(dirname "$0")/../../.."
export OMP_NUM_THREADS=1
here=data/dem/stiffness
gh=.venv/bin/granular-hammer
if [ "${1:-}" = "--after" ]; then
  while kill -0 "$2" 2>/dev/null; do sleep 30; done
  shift 2
fi
checkpoints_at=$(date -d "$1" +%s) || exit 2
if [ "$checkpoints_at" -le "$(date +%s)" ]; then
  # `date -d "01:25"` before midnight reads the day already gone: refuse, rather than
  # commit the checkpoints at once (a session's one compact commit per series).
  echo "lanes.sh: CHECKPOINTS_AT '$1' is $(date -d "@$checkpoints_at") - in the past;" \
       "give a full date, e.g. \"$(date -d '+2 hours' '+%Y-%m-%d %H:%M')\"" >&2
  exit 2
fi
shift

keep_pour() {  # the pours that the lanes' specs settle again, each made once if missing
  local stem from pour name bed scratch
  for stem in $(printf '%s\n' "$@" | tr ',' '\n'); do
    from=$(sed -n 's/^resettle_from *= *"\([^"]*\)".*/\1/p' "$here/$stem.toml" | head -n 1)
    case $from in beds/*.restart.gz) ;; *) continue ;; esac
    pour=$here/$from name=$(basename "$from" .restart.gz)
    [ -e "$pour" ] && continue
    bed=$(sed -n 's/^name *= *"\([^"]*\)".*/\1/p' "$here/$name.toml" | head -n 1)
    scratch=$here/beds/pour_$name
    nice -n 10 "$gh" dem "$here/$name.toml" --out "$scratch" --max-blows 1 \
      || echo "keep_pour: $name exited with $?"
    cp "$scratch/state/beds/$bed.restart.gz" "$pour" || echo "keep_pour: no pour of $name to keep"
    cp "$scratch/state/beds/$bed.json" "${pour%.restart.gz}.json"
  done
}

lane() {  # comma-separated spec stems, one after the other
  local stem
  for stem in ${1//,/ }; do
    "$gh" dem "$here/$stem.toml" --out "$here/$stem" || echo "lane: $stem exited with $?"
  done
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

keep_pour "$@"
pids=() folders=()  # the lanes' own series: their checkpoints only, one commit a session
for spec in "$@"; do
  for stem in ${spec//,/ }; do folders+=("$here/$stem"); done
  nice -n 10 bash -c "$(declare -f lane); gh=$gh here=$here; lane $spec" \
    > "$here/lane_${spec//,/_}.log" 2>&1 &
  pids+=("$!")
done
running() { local p; for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && return 0; done; return 1; }
committed_checkpoints=0
while running; do
  sleep 600
  mapfile -t files < <(small_files)
  commit "DEM stiffness study (issue 37): progress $(date -u +%H:%M) UTC" "${files[@]}"
  if [ "$committed_checkpoints" = 0 ] && [ "$(date +%s)" -ge "$checkpoints_at" ]; then
    mapfile -t files < <(git ls-files --others --deleted --modified --exclude-standard \
                         -- "${folders[@]}" | grep -E '\.compact\.npz$')
    commit "DEM stiffness study (issue 37): compact checkpoints to resume from" "${files[@]}"
    committed_checkpoints=1
  fi
done
mapfile -t files < <(small_files)
commit "DEM stiffness study (issue 37): lanes ended $(date -u +%H:%M) UTC" "${files[@]}"
echo "lanes: all ended"
