#!/usr/bin/env bash
# Regenerate results/<problem>/comparison/: the nominal optimum open loop, a robust optimum open
# loop, the closed loop and the cycle-to-cycle adaptation on the same 1000 drawn drives (seed 0,
# scheduled spread) at 3000 rpm / 6 MPa and 6000 rpm / 10 MPa. Long: about 11000 exact runs,
# about 11 min on 2 workers (7 and 4 min for the two points with another job on the machine).
#   bash results/regenerate_comparison.sh
#   CAMLESS=/path/to/camless WORKERS=2 ADAPT_SAMPLES=100 bash results/regenerate_comparison.sh
# The closed-loop and robust result folders the comparison reads are written to $WORK (a
# temporary folder unless set) and not kept; the printed tables go to
# results/regenerate_comparison.log.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
WORKERS=${WORKERS:-2}
SAMPLES=${SAMPLES:-1000}
ADAPT_SAMPLES=${ADAPT_SAMPLES:-100}  # 30 adapted cycles per drive: 30 runs each
SPREAD_FRACTION=${SPREAD_FRACTION:-0.25}  # the robust design's share of the declared spread
WORK=${WORK:-$(mktemp -d)}
I=problems/intake_4ws2em10.toml
RI=results/intake_4ws2em10
LOG=results/regenerate_comparison.log
. results/common.sh

# point RPM P0 OPTIMUM: the strategies of one operating point (on the optimum's 10 us grid),
# then their comparison
point() {
  local rpm=$1 p0=$2 optimum=$3 name="${1}rpm_${2}"
  local at=(--rpm "$rpm" --supply-pressure "$p0")
  run optimise $I "${at[@]}" --closed-loop --robustness 0 --force --out "$WORK/${name}_closed_loop"
  # the robust design misses the 95 % target rate (exit 5): its table is in <out>.failed/
  run optimise $I "${at[@]}" --robust --scenarios 2 --spread-fraction "$SPREAD_FRACTION" \
    --robustness 0 --force --out "$WORK/${name}_robust"
  local robust="$WORK/${name}_robust"
  [ -d "$robust" ] || robust="$robust.failed"
  local with_robust=()
  [ -f "$robust/current.csv" ] && with_robust=(--robust "$robust")
  run compare $I --rpm "$rpm" --supply-pressure "$p0" --open-loop "$optimum" "${with_robust[@]}" \
    --closed-loop "$WORK/${name}_closed_loop" --samples "$SAMPLES" \
    --adapt-samples "$ADAPT_SAMPLES" --workers "$WORKERS" --force --out "$RI/comparison/$name"
}

point 3000 6MPa $RI/fig7_3000rpm_6MPa
point 6000 10MPa $RI/fig8_6000rpm_10MPa
du -sh results | tee -a "$LOG"
