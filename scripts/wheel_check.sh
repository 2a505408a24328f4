#!/usr/bin/env bash
# The package outside the checkout (issue 39.5): build the wheel, install it into a fresh
# virtual environment in an empty folder, and run the main job there, so that the
# shipped replica is read from inside the installed package, not from ./data. Fails
# when the wheel lacks the data, the command fails or writes no posterior.
set -euo pipefail
cd "$(dirname "$0")/.."
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
.venv/bin/python -m pip wheel --quiet --no-deps --wheel-dir "$work/dist" .
wheel=$(ls "$work"/dist/granular_hammer-*.whl)
.venv/bin/python - "$wheel" <<'EOF'
import sys, zipfile
names = zipfile.ZipFile(sys.argv[1]).namelist()
needed = [f"granular_hammer/data/replica/{n}" for n in
          ("experiments.csv", "impacts.csv", "truth.json", "truth_per_experiment.csv")]
missing = [n for n in needed if n not in names]
if missing:
    sys.exit(f"{sys.argv[1]} lacks {missing}")
print(f"wheel holds the replica: {', '.join(needed)}")
EOF
python3 -m venv "$work/env"
"$work/env/bin/python" -m pip install --quiet "$wheel"
mkdir "$work/empty"
cd "$work/empty"
"$work/env/bin/granular-hammer" infer --out results
test -s results/posterior.nc
test -s results/diagnostics.txt
echo "installed wheel: granular-hammer infer --out results fitted the shipped replica in an empty folder"
