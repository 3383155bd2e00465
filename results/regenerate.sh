#!/usr/bin/env bash
# Regenerate every committed reference result in results/ (one process, one core at a time).
#   bash results/regenerate.sh            # uses the camless next to the python in PATH
#   CAMLESS=/path/to/camless bash results/regenerate.sh
# The printed tables go to results/regenerate.log as well. A speed or a search that fails is
# reported in its table and CSV; the script goes on and records every command's exit code.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
I=problems/intake_4ws2em10.toml
E=problems/exhaust_4ws2em10.toml
RI=results/intake_4ws2em10
RE=results/exhaust_4ws2em10
LOG=results/regenerate.log
. results/common.sh

# Order: most important first. One process at a time; about 3-6 minutes on a shared 2-core machine.
# the paper's Fig. 7 (3000 rpm, 6 MPa) and Fig. 8 (6000 rpm, 10 MPa): cam, step, optimum
run lift-figure $I --rpm 3000 --supply-pressure 6MPa --out $RI/fig7_3000rpm_6MPa
run lift-figure $I --rpm 6000 --supply-pressure 10MPa --out $RI/fig8_6000rpm_10MPa
# speed sweeps and ECU maps
run sweep $I --rpm 1000:7000:500 --supply-pressure 6MPa --out $RI/sweep_6MPa
run sweep $I --rpm 1000:7000:500 --supply-pressure 10MPa --out $RI/sweep_10MPa
# required supply pressure (optimum and step command) at the paper's two speeds
run min-pressure $I --rpm 3000,6000 --target-ratio 1.0 --tol "0.25 MPa" --start "4 MPa" --out $RI/min_pressure_R1.0
# exhaust valve against the blow-down gas force
run lift-figure $E --rpm 3000 --supply-pressure 6MPa --out $RE/3000rpm_6MPa
run sweep $E --rpm 1000:7000:1000 --supply-pressure 6MPa --out $RE/sweep_6MPa
run min-pressure $I --rpm 3000,6000 --target-ratio 1.25 --tol "0.25 MPa" --start "5 MPa" --out $RI/min_pressure_R1.25
run min-pressure $E --rpm 3000 --target-ratio 1.0 --tol "0.25 MPa" --start "5 MPa" --out $RE/min_pressure_R1.0
run min-pressure $E --rpm 3000 --target-ratio 1.25 --tol "0.25 MPa" --start "6 MPa" --out $RE/min_pressure_R1.25
# the required pressure for R = 1 over speed
run min-pressure $I --rpm 3000:7000:1000 --target-ratio 1.0 --tol "0.25 MPa" --start "4 MPa" --out $RI/min_pressure_R1.0_curve

# keep results/ small: per-speed sweep folders keep summary.json, record.json and current.csv;
# the single operating points keep every file but the exact trajectory, which is subsampled
# (every 10th row, trajectory_every10.csv)
for d in results/*/sweep_*/*rpm results/*/sweep_*/*rpm.failed; do
  [ -d "$d" ] && rm -f "$d"/trajectory.csv "$d"/nlp_trajectory.csv "$d"/lift.png "$d"/warm.npz
done
for d in $RI/fig7_3000rpm_6MPa $RI/fig8_6000rpm_10MPa $RE/3000rpm_6MPa; do
  for dd in "$d" "$d.failed"; do
    trim_trajectory "$dd"
  done
done
du -sh results | tee -a "$LOG"
