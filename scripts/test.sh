#!/usr/bin/env bash
# Quick start, step 2: set up (first run only) and run the default test suite
# (everything not marked `slow`), one process per test file. With arguments, they are
# passed to one pytest run instead (e.g. ./scripts/test.sh tests/test_model.py -x).
# One process per file: a long process that compiles many different programs has
# crashed inside XLA's compiler (backend_compile_and_load, 2026-12-15: SIGSEGV or
# SIGABRT after a few hundred compilations, in the default suite run as one
# process); every file alone passes.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest -q -m "not slow" "$@"
fi
failed=()
for file in tests/test_*.py; do
  echo "== $file"
  rc=0
  .venv/bin/python -m pytest -q -m "not slow" -p no:cacheprovider "$file" || rc=$?
  # 5: every test of the file is marked slow (nothing collected)
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 5 ]; then failed+=("$file (exit $rc)"); fi
done
if [ "${#failed[@]}" -gt 0 ]; then
  printf 'FAILED: %s\n' "${failed[@]}"
  exit 1
fi
echo "all test files passed"
