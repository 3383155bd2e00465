#!/usr/bin/env bash
# Regenerate the robustness results in results/ (Monte Carlo over the declared [uncertainty], and the
# optima over oil temperature). Long: every case runs 1000 exact simulations.
#   bash results/regenerate_robustness.sh            # uses the camless next to the python in PATH
#   CAMLESS=/path/to/camless WORKERS=2 bash results/regenerate_robustness.sh
#   OIL_TEMPERATURES="" bash results/regenerate_robustness.sh   # the Monte Carlo runs only
# The printed tables go to results/regenerate_robustness.log as well.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
WORKERS=${WORKERS:-2}
I=problems/intake_4ws2em10.toml
RI=results/intake_4ws2em10
R=$RI/robustness
LOG=results/regenerate_robustness.log
. results/common.sh

# optima at 70 and 100 C oil, 3000 rpm / 6 MPa (the 40 C optimum is fig7_3000rpm_6MPa: the [oil]
# table's T_ref is 40 C)
for T in ${OIL_TEMPERATURES-70 100}; do
  run optimise $I --rpm 3000 --supply-pressure 6MPa --oil-temperature "${T} degC" --force \
    --out $RI/oil_${T}C_3000rpm_6MPa
done

# Monte Carlo, 1000 samples each (seed 0): the committed optima and the step command, both spreads
F7=$RI/fig7_3000rpm_6MPa
F8=$RI/fig8_6000rpm_10MPa
for case in scheduled unscheduled; do
  run robustness $I --command $F7 --case $case --samples 1000 --workers "$WORKERS" --force \
    --out $R/3000rpm_6MPa_optimum_$case
  run robustness $I --command step --case $case --samples 1000 --workers "$WORKERS" --force \
    --no-one-at-a-time --out $R/3000rpm_6MPa_step_$case
  run robustness $I --command $F8 --rpm 6000 --supply-pressure 10MPa --case $case --samples 1000 \
    --workers "$WORKERS" --force --out $R/6000rpm_10MPa_optimum_$case
done

# keep results/ small: the oil optima keep every file but the exact trajectory, subsampled
for d in $RI/oil_*C_3000rpm_6MPa $RI/oil_*C_3000rpm_6MPa.failed; do
  trim_trajectory "$d" --nlp
done
du -sh results | tee -a "$LOG"
