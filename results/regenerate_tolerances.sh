#!/usr/bin/env bash
# Regenerate results/<problem>/tolerances/: every declared input's held tolerance (`camless
# tolerances`: alone, each side, the largest fraction of the way to its declared bound at which
# the landing stays soft) of the nominal optimum open loop and of its closed loop (one
# sensor-noise sequence, seed 0) at 3000 rpm / 6 MPa and 6000 rpm / 10 MPa, and of the robust
# table designed for 1 % of the spread at 3000 rpm. About 1800 exact runs and one robust
# design, about 3 min on 2 workers.
#   bash results/regenerate_tolerances.sh
#   CAMLESS=/path/to/camless WORKERS=2 bash results/regenerate_tolerances.sh
# The closed-loop folders the searches read are written to $WORK (a temporary folder unless
# set) and not kept; the printed tables go to results/regenerate_tolerances.log.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
WORKERS=${WORKERS:-2}
WORK=${WORK:-$(mktemp -d)}
I=problems/intake_4ws2em10.toml
RI=results/intake_4ws2em10
LOG=results/regenerate_tolerances.log
. results/common.sh

# point RPM P0 OPTIMUM: the optimum's table open loop, then its closed loop
point() {
  local rpm=$1 p0=$2 optimum=$3 name="${1}rpm_${2}"
  local at=(--rpm "$rpm" --supply-pressure "$p0")
  run tolerances $I "${at[@]}" --command "$optimum" --workers "$WORKERS" --force \
    --out "$RI/tolerances/${name}_open_loop"
  run optimise $I "${at[@]}" --closed-loop --robustness 0 --force --out "$WORK/${name}_closed_loop"
  run tolerances $I "${at[@]}" --command "$WORK/${name}_closed_loop" --seed 0 \
    --workers "$WORKERS" --force --out "$RI/tolerances/${name}_closed_loop"
}

point 3000 6MPa $RI/fig7_3000rpm_6MPa
point 6000 10MPa $RI/fig8_6000rpm_10MPa
# the robust table designed for 1 % of the spread (the default K = 16: 95.0 % of 200 fresh drives
# soft in benchmark/robust_rows.txt; 47 of the 50 here, so it exits 5 and its table is in .failed)
run optimise $I --rpm 3000 --supply-pressure 6MPa --robust --spread-fraction 0.01 \
  --robust-samples 50 --robustness 0 --force --out "$WORK/3000rpm_6MPa_robust_x0.01"
robust="$WORK/3000rpm_6MPa_robust_x0.01"
[ -d "$robust" ] || robust="$robust.failed"  # below its target rate (exit 5): the table it reached
run tolerances $I --rpm 3000 --supply-pressure 6MPa --command "$robust" --workers "$WORKERS" \
  --force --out "$RI/tolerances/3000rpm_6MPa_robust_x0.01"
du -sh "$RI/tolerances" | tee -a "$LOG"
