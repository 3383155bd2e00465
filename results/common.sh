# Shared by results/regenerate.sh and results/regenerate_robustness.sh (sourced, from the
# repository root, with LOG set): the camless to run, and run / trim_trajectory.
CAMLESS=${CAMLESS:-$(command -v camless || echo .venv/bin/camless)}
export COLUMNS=160
: > "$LOG"

# run ARGS...: one camless command, its printed table and exit code appended to $LOG
run() {
  echo "\$ camless ${*}" | tee -a "$LOG"
  local t0=$SECONDS
  "$CAMLESS" "$@" 2>&1 | tee -a "$LOG"
  local code=${PIPESTATUS[0]}
  echo "exit code ${code}, $((SECONDS - t0)) s" | tee -a "$LOG"
  echo | tee -a "$LOG"
}

# trim_trajectory DIR [--nlp]: keep every tenth row of DIR's exact trajectory
# (trajectory_every10.csv); --nlp also deletes the NLP trajectory
trim_trajectory() {
  local d=$1
  if [ -f "$d/trajectory.csv" ]; then
    awk 'NR == 1 || (NR - 2) % 10 == 0' "$d/trajectory.csv" > "$d/trajectory_every10.csv"
    rm -f "$d/trajectory.csv"
    [ "${2:-}" = --nlp ] && rm -f "$d/nlp_trajectory.csv"
  fi
  return 0
}
