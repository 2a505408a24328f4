#!/usr/bin/env bash
# Quick start, step 2: set up (first run only) and run the default test suite
# (everything not marked `slow`), one pytest process per test file, two files at a time
# on two cores (TEST_JOBS=N sets how many; scripts/test_files.py says why one process
# per file). With arguments, they are passed to one pytest run instead (e.g.
# ./scripts/test.sh tests/test_model.py -x).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest -q -m "not slow" "$@"
fi
exec .venv/bin/python scripts/test_files.py --marker "not slow"
