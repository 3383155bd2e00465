#!/usr/bin/env bash
# Regenerate results/<problem>/robust_price_*: the price of robustness (camless robust-price) at
# 3000 rpm / 6 MPa and 6000 rpm / 10 MPa: the robust optimum's TA/TA_cam and fresh soft-landing
# rate against the spread it is designed for (0 .. 100 % of the declared scheduled spread), the
# nominal table's rate on the same drives, its open-loop limit, and each input's rate alone.
# Long: a robust design that does not converge runs its MAX_ITER Ipopt iterations first.
#   bash results/regenerate_robust_price.sh
#   CAMLESS=/path/to/camless WORKERS=2 SAMPLES=200 bash results/regenerate_robust_price.sh
#   POINTS="6000:10MPa" LOG=/tmp/price_6000.log bash results/regenerate_robust_price.sh  (one point)
# The printed tables go to results/regenerate_robust_price.log (or LOG).
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
WORKERS=${WORKERS:-2}
SAMPLES=${SAMPLES:-200}
SCENARIOS=${SCENARIOS:-16}  # the default K: its tables pass at 1 % of the spread at both points (benchmark/robust_rows.txt)
MAX_ITER=${MAX_ITER:-300}  # Ipopt iterations per robust solve: the converged designs at 3000 rpm take <= 88
FRACTIONS=${FRACTIONS:-0,0.005,0.01,0.015,0.02,0.03,0.05,0.1,0.25,0.5,1}
I=problems/intake_4ws2em10.toml
RI=results/intake_4ws2em10
POINTS=${POINTS:-"3000:6MPa 6000:10MPa"}  # rpm:supply-pressure, space separated
LOG=${LOG:-results/regenerate_robust_price.log}
. results/common.sh

for point in $POINTS; do
  set -- ${point/:/ }
  run robust-price $I --rpm "$1" --supply-pressure "$2" --fractions "$FRACTIONS" \
    --scenarios "$SCENARIOS" --samples "$SAMPLES" --max-iterations "$MAX_ITER" \
    --workers "$WORKERS" --force --out "$RI/robust_price_${1}rpm_${2}"
done
