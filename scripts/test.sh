#!/usr/bin/env bash
# Quick start, step 2: set up (first run only) and run the default test suite
# (everything not marked `slow`).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
.venv/bin/python -m pytest -q -m "not slow" "$@"
