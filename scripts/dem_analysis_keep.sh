#!/usr/bin/env bash
# Keep the record of a ./scripts/dem_analysis.sh run: copy the outputs that
# data/dem/analysis/ holds (tables, diagnostics, the report and a few figures; not
# the posteriors, which are large and recomputed in minutes) from OUT into
# data/dem/analysis/, replacing the previous record, and write the packing table.
# Usage: ./scripts/dem_analysis_keep.sh OUT
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:?usage: $0 OUT (the folder of a dem_analysis.sh run)}
KEEP=data/dem/analysis
mkdir -p "$KEEP"
copy() {  # copy SOURCE TARGET-NAME (a missing optional output is said, not fatal)
  if [ -f "$OUT/$1" ]; then cp "$OUT/$1" "$KEEP/$2"; else echo "not in $OUT: $1"; fi
}
copy fit/summary.csv summary.csv
copy fit/diagnostics.txt diagnostics.txt
copy fit/posterior_predictive.png posterior_predictive.png
for f in comparison.csv comparison.md comparison_totals.csv; do copy "fit/$f" "$f"; done
for f in comparison.csv comparison.md comparison_totals.csv; do copy "laws/$f" "laws_$f"; done
copy report/report.md report.md
for f in resistance.csv resistance.png residuals.csv; do copy "report/$f" "$f"; done
for f in holdout.csv holdout_summary.csv holdout.png; do copy "holdout/$f" "$f"; done
copy fit_weight/summary.csv summary_weight.csv
copy fit_weight/diagnostics.txt diagnostics_weight.txt
copy fit_hardening/summary.csv summary_hardening.csv
copy fit_hardening/diagnostics.txt diagnostics_hardening.txt
copy fit_hardening/posterior_predictive.png posterior_predictive_hardening.png
copy report_hardening/residuals.csv residuals_hardening.csv
for f in holdout.csv holdout_summary.csv holdout.png; do
  copy "holdout_hardening/$f" "${f/holdout/holdout_hardening}"
done
for f in comparison.csv comparison.md comparison_totals.csv; do copy "populations/$f" "populations_$f"; done
copy fit_per_law/summary.csv summary_per_law.csv
copy fit_per_law/diagnostics.txt diagnostics_per_law.txt
for f in holdout.csv holdout_summary.csv; do copy "holdout_per_law/$f" "${f/holdout/holdout_per_law}"; done
for f in holdout.csv holdout_summary.csv holdout.png; do
  copy "holdout_diameter/$f" "${f/holdout/holdout_diameter}"
done
copy preparations.csv preparations.csv
copy digest.txt digest.txt
copy series_table.md series_table.md
copy friction_scaling.csv friction_scaling.csv
for d in holdout_preparation holdout_preparation_hardening; do
  copy "$d/holdout_summary.csv" "${d}_summary.csv"
  copy "$d/holdout.csv" "$d.csv"
done
.venv/bin/python scripts/dem_packing.py --out "$KEEP/packing.csv"
echo "kept in $KEEP: $(ls "$KEEP" | wc -l) files"
