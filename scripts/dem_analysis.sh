#!/usr/bin/env bash
# What the paper's model does on the DEM campaign (data/dem): the posterior, the
# comparison of the unbounded and confined laws (PSIS-LOO, leave-future-out, Pareto k),
# the report (with its virtual-experiment section) and leave-one-set-up-out
# predictions against the 94 % band. Writes under OUT (default results/dem):
#   OUT/fit/        infer output, comparison.* beside it (read by the report)
#   OUT/report/     report.md and figures
#   OUT/holdout/    holdout.csv, holdout_summary.csv, holdout.png
#   OUT/laws/       comparison.* of the open beds' friction laws (lateral z^2 against a
#                   power law z^n with n free, against lateral+hardening, a friction
#                   that grows as N^beta with the blows, and power+hardening, both; the
#                   tubes keep the Janssen-like law)
#   OUT/fit_hardening/, OUT/report_hardening/, OUT/holdout_hardening/: the posterior,
#                   its report (residuals) and the hold-out with lateral+hardening in the
#                   open beds
#   OUT/preparations.csv: a repeated set-up's preparations, depth by depth
#   OUT/holdout_preparation{,_hardening}/: where a set-up was run in more than one bed
#                   preparation, each predicted from a fit that has the others
#                   (holdout --leave series; the default leaves the whole set-up out)
#   OUT/fit_per_law/, OUT/holdout_per_law/: lateral+hardening with the tubes' own
#                   population K_z (--kz-population per-law), and the tubes held out;
#   OUT/populations/ comparison.* of one K_z population against one per law
#   OUT/holdout_diameter/: with two impactor diameters in the open beds, each series of
#                   the rarer one predicted from a fit without its diameter (a new
#                   impactor; lateral+hardening, per-law population)
#   OUT/digest.txt, OUT/series_table.md, OUT/friction_scaling.csv: scripts/dem_digest.py,
#                   the numbers in one text, one row per series, and the open beds' K_z
#                   against h and d over the draws
#   OUT/fit_weight/ infer with the impactor's weight m g (the DEM has gravity on every
#                   body; the paper's model leaves it out): how much the posterior moves
# Usage: [LANES=1|2] ./scripts/dem_analysis.sh [OUT [DATA]]
# LANES=2 (the default) runs the steps in two lanes of independent steps side by side,
# one process each, with each lane's log in OUT/lane_{1,2}.log (a failed lane's tail
# is printed at the end, once the other lane is done); LANES=1 runs them one after
# another (beside a DEM campaign on the other core). On 2026-12-22, eight series of 30
# blows, LANES=2 on both cores of session 23's machine: 44 minutes of wall clock and
# 83 of CPU (lane 2 done after 34; the test suite ran beside it at lower priority for
# its first 17 minutes). Earlier: 14.6-18 minutes with 6-7 series on one core beside the
# campaign, 2026-12-16; 31.5 minutes with eight series (the eighth at 13 blows),
# 2026-12-21; on session 22's machine, where a DEM step took 1.25-1.9 times as long, the
# steps up to the first hold-out took 40 minutes at one core beside the campaign; most of
# it is the law comparison's refits and the hold-outs, one fit per set-up. Each command
# is echoed with the UTC time it started (PS4), so the log says what each step cost.
# DATA (default data/dem): e.g. a copy of the folder taken while the campaign runs.
set -euo pipefail
PS4='+ $(date -u +%H:%M:%S) '
cd "$(dirname "$0")/.."
./scripts/setup.sh
OUT=${1:-results/dem}
DATA=${2:-data/dem}
gh=.venv/bin/granular-hammer
set -x
$gh validate "$DATA"
# Two lanes of steps that do not read each other's outputs (lane 1: the paper's law;
# lane 2: the history term and the populations)
lane1() {
  $gh infer "$DATA" --out "$OUT/fit"
  $gh compare "$DATA" --models unbounded,confined --out "$OUT/fit"
  $gh report "$OUT/fit" --out "$OUT/report"
  $gh holdout "$DATA" --out "$OUT/holdout"
  $gh compare "$DATA" --laws lateral,power,lateral+hardening,power+hardening --model confined \
    --out "$OUT/laws"
  $gh infer "$DATA" --out "$OUT/fit_weight" --weight
}
lane2() {
  $gh infer "$DATA" --out "$OUT/fit_hardening" --law lateral+hardening
  $gh report "$OUT/fit_hardening" --out "$OUT/report_hardening"
  $gh holdout "$DATA" --out "$OUT/holdout_hardening" --law lateral+hardening
  # The tubes with their own population K_z (--kz-population per-law: their K_z multiplies
  # lambda^2 exp(z/lambda), the open beds' z^2), with the history term in the open beds:
  # the fit, and each tube predicted from a fit that has the other tube
  $gh infer "$DATA" --out "$OUT/fit_per_law" --law lateral+hardening --kz-population per-law
  $gh compare "$DATA" --laws lateral+hardening@shared,lateral+hardening@per-law --model confined \
    --out "$OUT/populations"
  tubes=$(.venv/bin/python - "$DATA" <<'PY'
import sys
from granular_hammer.data.schema import load_dataset
from granular_hammer.paper import CONFINED_ABOVE
data = load_dataset(sys.argv[1])
print(",".join(i for i, r in zip(data.experiment_ids, data.confinement()) if r >= CONFINED_ABOVE))
PY
  )
  if [ -n "$tubes" ]; then
    $gh holdout "$DATA" --out "$OUT/holdout_per_law" --law lateral+hardening \
      --kz-population per-law --only "$tubes"
  fi
  # A repeated set-up (two bed preparations): each preparation predicted from a fit that
  # has the other one (--leave series), with both laws
  repeated=$(.venv/bin/python - "$DATA" <<'PY'
import sys
from granular_hammer.analysis.holdout import same_setup
from granular_hammer.data.schema import load_dataset
data = load_dataset(sys.argv[1])
print(",".join(i for i in data.experiment_ids if len(same_setup(data, i)) > 1))
PY
  )
  if [ -n "$repeated" ]; then
    # the preparations' depths side by side, blow by blow (the scatter between beds)
    .venv/bin/python - "$DATA" "$OUT/preparations.csv" <<'PY'
import sys
import pandas as pd
from granular_hammer.analysis.holdout import same_setup
from granular_hammer.data.schema import load_dataset
data = load_dataset(sys.argv[1])
rows, done = [], set()
for exp_id in data.experiment_ids:
    group = same_setup(data, exp_id)
    if len(group) < 2 or exp_id in done:
        continue
    done.update(group)
    depth = {g: data.impacts[data.impacts["experiment_id"] == g].set_index("impact")["depth_m"]
             for g in group}
    rho = data.experiments.set_index("experiment_id")["bulk_density_kg_m3"]
    for other in group[1:]:
        both = pd.concat([depth[group[0]], depth[other]], axis=1, join="inner")
        for impact, (a, b) in both.iterrows():
            rows.append({"reference": group[0], "preparation": other, "impact": impact,
                         "reference_depth_m": a, "depth_m": b, "difference_m": b - a,
                         "relative_advance": (b - a) / (a - data.experiments.set_index(
                             "experiment_id").loc[group[0], "initial_depth_m"]),
                         "bulk_density_ratio": rho[other] / rho[group[0]]})
pd.DataFrame(rows).to_csv(sys.argv[2], index=False, float_format="%.6g")
print(f"wrote {sys.argv[2]} ({len(rows)} blows)")
PY
    $gh holdout "$DATA" --out "$OUT/holdout_preparation" --leave series --only "$repeated"
    $gh holdout "$DATA" --out "$OUT/holdout_preparation_hardening" --leave series \
      --only "$repeated" --law lateral+hardening
  fi
  # A new impactor: each series of the campaign's rarer impactor diameters predicted
  # from a fit that has no series with its diameter (--leave diameter), with the history
  # term and the tubes' own population (needs two diameters in the open beds)
  new_impactor=$(.venv/bin/python - "$DATA" <<'PY'
import sys
from granular_hammer.data.schema import load_dataset
from granular_hammer.paper import CONFINED_ABOVE
data = load_dataset(sys.argv[1])
beds = data.experiments[data.confinement() < CONFINED_ABOVE]
d = beds["impactor_diameter_m"].round(6)
counts = d.value_counts()
if len(counts) > 1:
    print(",".join(beds["experiment_id"][d.isin(counts.index[counts == counts.min()])]))
PY
  )
  if [ -n "$new_impactor" ]; then
    $gh holdout "$DATA" --out "$OUT/holdout_diameter" --leave diameter --only "$new_impactor" \
      --law lateral+hardening --kz-population per-law
  fi
}
if [ "${LANES:-2}" = 1 ]; then
  lane1
  lane2
else
  mkdir -p "$OUT"
  lane1 > "$OUT/lane_1.log" 2>&1 &
  first=$!
  lane2 > "$OUT/lane_2.log" 2>&1 &
  second=$!
  failed=()
  wait "$first" || failed+=("$OUT/lane_1.log")
  wait "$second" || failed+=("$OUT/lane_2.log")
  if [ "${#failed[@]}" -gt 0 ]; then
    { set +x; } 2>/dev/null
    for log in "${failed[@]}"; do echo "failed: $log"; tail -n 20 "$log"; done
    exit 1
  fi
fi
# The numbers above in one text (OUT/digest.txt) and the scaling of the open beds'
# K_z with h and d over the posterior draws (OUT/friction_scaling.csv)
.venv/bin/python scripts/dem_digest.py "$OUT" > /dev/null
echo "digest: $OUT/digest.txt"
