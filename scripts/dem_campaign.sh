#!/usr/bin/env bash
# The DEM campaign (data/dem/spec.toml) in the background on one core, committing its
# progress so that a session stopped at any time leaves the last blows in git.
#   nohup ./scripts/dem_campaign.sh > /tmp/dem_campaign.log 2>&1 &
#   ./scripts/dem_campaign.sh --commit-restarts   # once, before a session stops
#
# Every COMMIT_EVERY seconds (600) it commits the small files: the data set, the
# provenance and each series' state.json. The restart files (13 MB for a 64 mm bed)
# are committed only every RESTART_EVERY seconds (5400) and when the campaign
# process ends: committed at every blow they made one session's submission too
# large to land. A checkout whose state.json is ahead of its newest restart resumes
# from that restart's blow (campaign.rewind_to_resumable) and recomputes the rest.
set -uo pipefail
cd "$(dirname "$0")/.."
COMMIT_EVERY=${COMMIT_EVERY:-600}
RESTART_EVERY=${RESTART_EVERY:-5400}

commit() {  # $1 = "restarts" to include the restart files
    local what=(data/dem ':(exclude,glob)data/dem/**/*.restart.gz')
    [ "${1:-}" = restarts ] && what=(data/dem)
    [ -n "${dem:-}" ] && kill -STOP "$dem" 2>/dev/null  # no file half-written while git reads
    for _ in 1 2 3 4 5 6; do
        [ -e .git/index.lock ] && { sleep 5; continue; }
        git add -A -- "${what[@]}" >/dev/null 2>&1
        git commit -q -m "DEM campaign: progress ($(date -u +%H:%M) UTC${1:+, with restarts})" \
            -- "${what[@]}" >/dev/null 2>&1 || true  # only these paths, not what else is staged
        break
    done
    [ -n "${dem:-}" ] && kill -CONT "$dem" 2>/dev/null
}

if [ "${1:-}" = --commit-restarts ]; then
    dem=$(pgrep -f "granular-hammer dem data/dem/spec.toml" | head -n 1)
    commit restarts
    exit 0
fi

export OMP_NUM_THREADS=1
# A Python traceback on stderr if the process dies of a signal (where it crashed)
export PYTHONFAULTHANDLER=1
# A process killed by SIGSEGV or SIGABRT is started again (at most MAX_CRASHES times):
# it resumes from the states and restarts on disk. Once, on 2026-12-17, the process
# segfaulted right after finishing one series, before the next one's first blow; a
# fresh process ran that series.
MAX_CRASHES=${MAX_CRASHES:-3}
crashes=0
last_restarts=$SECONDS
while :; do
    .venv/bin/granular-hammer dem data/dem/spec.toml --out data/dem --threads 1 "$@" &
    dem=$!
    while kill -0 "$dem" 2>/dev/null; do
        for _ in $(seq "$COMMIT_EVERY"); do kill -0 "$dem" 2>/dev/null || break; sleep 1; done
        if [ $((SECONDS - last_restarts)) -ge "$RESTART_EVERY" ]; then
            commit restarts
            last_restarts=$SECONDS
        else
            commit
        fi
    done
    wait "$dem"; rc=$?
    dem=
    echo "campaign process ended with exit status $rc"
    if { [ "$rc" -eq 139 ] || [ "$rc" -eq 134 ]; } && [ "$crashes" -lt "$MAX_CRASHES" ]; then
        crashes=$((crashes + 1))
        commit  # the small files; the restarts stay on disk for the new process
        echo "started again after a crash ($crashes of at most $MAX_CRASHES)"
        continue
    fi
    commit restarts
    exit $rc
done
