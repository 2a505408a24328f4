#!/usr/bin/env bash
# The DEM campaign (data/dem/spec.toml) in the background on one core, committing its
# progress (state, restart, data set) every COMMIT_EVERY seconds, so that a session
# stopped at any time leaves the last blows in git. Resumes where the last run stopped.
#   nohup ./scripts/dem_campaign.sh > /tmp/dem_campaign.log 2>&1 &
set -uo pipefail
cd "$(dirname "$0")/.."
COMMIT_EVERY=${COMMIT_EVERY:-600}
export OMP_NUM_THREADS=1
.venv/bin/granular-hammer dem data/dem/spec.toml --out data/dem --threads 1 "$@" &
dem=$!

commit() {
    kill -STOP "$dem" 2>/dev/null   # no file half-written while git reads the folder
    for _ in 1 2 3 4 5 6; do
        [ -e .git/index.lock ] && { sleep 5; continue; }
        git add -A data/dem >/dev/null 2>&1
        git commit -q -m "DEM campaign: progress ($(date -u +%H:%M) UTC)" -- data/dem \
            >/dev/null 2>&1 || true
        break
    done
    kill -CONT "$dem" 2>/dev/null
}

while kill -0 "$dem" 2>/dev/null; do
    for _ in $(seq "$COMMIT_EVERY"); do kill -0 "$dem" 2>/dev/null || break; sleep 1; done
    commit
done
wait "$dem"; rc=$?
commit
echo "campaign process ended with exit status $rc"
exit $rc
