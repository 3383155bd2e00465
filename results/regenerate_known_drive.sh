#!/usr/bin/env bash
# Regenerate results/benchmark/known_drive/: what knowing the drive would give
# (benchmarks/closed_loop_known_drive.py). For each drawn drive of the scheduled spread the
# optimum of that drive itself, open loop and with the controller around it, at 3000 rpm / 6 MPa
# and 6000 rpm / 10 MPa, [ocp] feedback_margin 0 and 0.5; unknown to the design either the supply
# ripple and the timing jitter (the inputs that change from cycle to cycle) or the jitter alone.
# 200 drives each (seed 0: the first 200 of the comparison's 1000), and 1000 drives for the
# two rows that reach 99 % on 200 (about 45 min on 2 workers). Then the same two rows with the
# drive identified from learning cycles instead of known (--identify 3 --rounds 2), on 20 and
# 100 drives (about 25 min each). Last, the rows of a pressure axis (--pressure-step 0.005: the
# design made at the table of a rail-pressure axis of 0.5 % steps that serves the cycle's
# reading), the drives known (1000) and identified (20, 100; and 100 with a third round):
# about 100 min; then the controller's reference at the read pressure (--reference-step) and
# its deadband, the drives known and identified, at 3000 rpm with each drive's cell placed on
# its own table's landing margins (--own-cell): about 70 min; ROWS=axis runs
# only these, into regenerate_known_drive_axis.log. Last, the deadband of the controller around
# the table made at each cycle's read pressure (1000 drives known, about 15 min) and around the
# tables of drives identified in four rounds (100 drives at 6000 rpm, about 65 min; 20 at
# 3000 rpm, about 30 min); ROWS=deadband runs
# only these, into regenerate_known_drive_deadband.log. Last, each cycle's supply pressure read
# with an error (--pressure-noise), the drives known (about 60 min); ROWS=noise runs only these,
# into regenerate_known_drive_noise.log.
#   bash results/regenerate_known_drive.sh
#   ROWS=axis bash results/regenerate_known_drive.sh
#   ROWS=deadband bash results/regenerate_known_drive.sh
#   ROWS=noise bash results/regenerate_known_drive.sh   (the pressure reading's error, ~50 min)
#   KEEP=1 ...: a row whose JSON exists is kept (and the log says so), not run again; the
#   log is appended to
#   PYTHON=/path/to/python WORKERS=2 bash results/regenerate_known_drive.sh
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PYTHON=${PYTHON:-.venv/bin/python}
WORKERS=${WORKERS:-2}
OUT=results/benchmark/known_drive
ROWS=${ROWS:-all}
case $ROWS in all | axis | deadband | noise) ;; *) echo "ROWS: all, axis, deadband or noise" >&2; exit 2 ;; esac
LOG=results/regenerate_known_drive.log
[ "$ROWS" = all ] || LOG=results/regenerate_known_drive_$ROWS.log
export OPENBLAS_NUM_THREADS=1
mkdir -p "$OUT"
[ -n "${KEEP:-}" ] || : > "$LOG"  # KEEP appends

# row RPM P0 MARGIN UNKNOWN SAMPLES [identified[ROUNDS]] [LANDING_MARGIN PRESSURE_STEP] [OPTIONS]
# OPTIONS: own (--own-cell), ref<STEP> (--reference-step STEP), db<N> (--controller
# deadband=N), pr<PA> (--controller pressure_rms=PA), refit (--refit), pn<S> (--pressure-noise
# S), joined by "_"
row() {
  local name="${1}_m${3}_${4%%,*}${6:+_$6}${8:+_lm${7}_axis${8}}${9:+_$9}_n${5}"
  local args=(problems/intake_4ws2em10.toml --rpm "$1" --supply-pressure "$2" --margin "$3"
    --unknown "$4" --samples "$5" --workers "$WORKERS" --out "$OUT/$name.json")
  local rounds=${6#identified}
  [ -n "${6:-}" ] && args+=(--identify 3 --rounds "${rounds:-2}" --rows)
  [ -n "${8:-}" ] && args+=(--landing-margin "$7" --pressure-step "$8")
  local opt options=${9:-} ctl=()
  for opt in ${options//_/ }; do
    case $opt in
      own) args+=(--own-cell) ;;
      ref*) args+=(--reference-step "${opt#ref}") ;;
      db*) ctl+=("deadband=${opt#db}") ;;
      pr*) ctl+=("pressure_rms=${opt#pr}") ;;
      refit) args+=(--refit) ;;
      pn*) args+=(--pressure-noise "${opt#pn}") ;;
    esac
  done
  [ ${#ctl[@]} -eq 0 ] || args+=(--controller "$(IFS=,; echo "${ctl[*]}")")
  if [ -n "${KEEP:-}" ] && [ -f "$OUT/$name.json" ]; then
    echo "kept $OUT/$name.json (a finished run of: python benchmarks/closed_loop_known_drive.py ${args[*]})" | tee -a "$LOG"
    echo | tee -a "$LOG"
    return
  fi
  echo "\$ python benchmarks/closed_loop_known_drive.py ${args[*]}" | tee -a "$LOG"
  "$PYTHON" benchmarks/closed_loop_known_drive.py "${args[@]}" 2>&1 | tee -a "$LOG"
  echo | tee -a "$LOG"
}

if [ "$ROWS" = all ]; then
  for point in "3000 6MPa" "6000 10MPa"; do
    for margin in 0 0.5; do
      for unknown in p_0_ripple,timing_jitter timing_jitter; do
        row $point $margin $unknown 200
      done
    done
  done
  row 3000 6MPa 0.5 timing_jitter 1000
  row 6000 10MPa 0 timing_jitter 1000
  row 3000 6MPa 0.5 timing_jitter 20 identified
  row 6000 10MPa 0 timing_jitter 100 identified
fi
runs() { [ "$ROWS" = all ] || [ "$ROWS" = "$1" ]; }

if runs axis; then
# the pressure axis: 3000 rpm with the feedback margin 0.5, 6000 rpm with the landing margin 0.5
row 3000 6MPa 0.5 timing_jitter 1000 "" 0.8 0.005
row 6000 10MPa 0 timing_jitter 1000 "" 0.5 0.005
row 3000 6MPa 0.5 timing_jitter 20 identified 0.8 0.005
row 6000 10MPa 0 timing_jitter 100 identified 0.5 0.005
row 6000 10MPa 0 timing_jitter 100 identified3 0.5 0.005
# the controller's reference at the read pressure, rounded to 0.1 % (--reference-step 0.001),
# alone and with the feedback's deadband of 6 noise standard deviations (the drives known, and
# identified with three rounds); at 3000 rpm with each drive's own cell (--own-cell) and the
# landing margin 0.5
row 6000 10MPa 0 timing_jitter 1000 "" 0.5 0.005 ref0.001
row 6000 10MPa 0 timing_jitter 1000 "" 0.5 0.005 ref0.001_db6
row 6000 10MPa 0 timing_jitter 100 identified3 0.5 0.005 ref0.001_db6
row 3000 6MPa 0.5 timing_jitter 500 "" 0.5 0.005 own_ref0.001_db6
fi
if runs deadband; then
# the deadband around the table of each cycle's read pressure, the drives known; around the
# tables of the pressure axis made for drives identified in four rounds of learning cycles
row 6000 10MPa 0 timing_jitter 1000 "" "" "" db6
row 3000 6MPa 0.5 timing_jitter 1000 "" "" "" db6
row 6000 10MPa 0 timing_jitter 100 identified4 0.5 0.005 ref0.001_db6
row 3000 6MPa 0.5 timing_jitter 20 identified4 0.8 0.005 ref0.001_db6
fi
if runs noise; then
# the cycle's supply pressure read with an error of 0.1 and 0.3 % rms: the drives known, the
# table at the reading and of the axis, the deadband of the noise alone and with pressure_rms
# of the reading's error (10 and 30 kPa at 10 MPa, 6 kPa at 6 MPa)
row 6000 10MPa 0 timing_jitter 1000 "" "" "" db6_pn0.001
row 6000 10MPa 0 timing_jitter 1000 "" "" "" db6_pn0.003
row 6000 10MPa 0 timing_jitter 1000 "" 0.5 0.005 ref0.001_db6_pn0.001
row 6000 10MPa 0 timing_jitter 1000 "" 0.5 0.005 ref0.001_db6_pn0.003
row 6000 10MPa 0 timing_jitter 1000 "" 0.5 0.005 ref0.001_db6_pr10000_pn0.001
row 6000 10MPa 0 timing_jitter 1000 "" 0.5 0.005 ref0.001_db6_pr30000_pn0.003
row 3000 6MPa 0.5 timing_jitter 1000 "" "" "" db6_pn0.001
row 3000 6MPa 0.5 timing_jitter 1000 "" "" "" db6_pr6000_pn0.001
# at 3000 rpm the table of the 0.5 % axis, whose cell keeps the readings 0.2 % below the
# table's pressure, away from the buffer's edge 0.1 % above it
row 3000 6MPa 0.5 timing_jitter 1000 "" 0.8 0.005 ref0.001_db6_pn0.001
fi
