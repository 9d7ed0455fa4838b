#!/usr/bin/env bash
# The main job: the wind server as its own process, kept running by trainer.wind_supervisor (started again
# whenever it dies, with backoff; a line in the log each time), then the trainer.
# Ctrl-C (or SIGTERM, e.g. `make down` / `docker stop`) asks the trainer to finish its iteration and save a
# checkpoint, then stops the wind server; a clean stop exits 0 (resume: the same command again).
# Extra arguments go to `python -m trainer.main` (e.g. --quick, --resume, --resume-from checkpoints/policy.pt).
# Pid files go to $WINDSAR_STATE_DIR (default .run: what `make down` stops), logs to $WINDSAR_LOG_DIR (default logs).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${WINDSAR_PYTHON:-.venv/bin/python}
ENDPOINT=${ZENOH_ENDPOINT:-tcp/127.0.0.1:7447}
MODEL=${WIND_MODEL:-surrogate}
HEALTH_TIMEOUT_S=${WINDSAR_HEALTH_TIMEOUT_S:-120}
STATE=${WINDSAR_STATE_DIR:-.run}
LOGS=${WINDSAR_LOG_DIR:-logs}
LOG=$LOGS/wind_server.log
mkdir -p "$STATE" "$LOGS"
for f in "$STATE/wind_server.pid" "$STATE/wind_supervisor.pid"; do
  if [ -f "$f" ] && kill -0 "$(cat "$f")" 2>/dev/null; then
    echo "up: a wind server is already running ($(basename "$f" .pid), pid $(cat "$f")); run 'make down' first" >&2
    exit 1
  fi
done
if [ "$MODEL" = surrogate ] && [ ! -f checkpoints/wind_surrogate.pt ]; then
  echo "up: checkpoints/wind_surrogate.pt is missing; using the analytic wind model instead" >&2
  MODEL=analytic
fi
# the trainer checks its flags and files first (one line naming the flag, exit 2) so a typo costs no server start
$PY -m trainer.main --check-args --wind-model "$MODEL" --wind-endpoint "$ENDPOINT" --no-start-server "$@" || exit $?
TRAINER=""
SUPERVISOR=""
STOPPING=0
WIND_FAILED=0
stop_server() {
  [ -n "$SUPERVISOR" ] || return 0
  if kill -0 "$SUPERVISOR" 2>/dev/null; then
    kill -TERM "$SUPERVISOR" 2>/dev/null || true   # it stops the server (SIGINT, SIGTERM, SIGKILL), then exits
    for _ in $(seq 250); do kill -0 "$SUPERVISOR" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$SUPERVISOR" 2>/dev/null || true
  fi
  if [ -f "$STATE/wind_server.pid" ]; then        # the supervisor did not get to stop it
    kill -KILL "$(cat "$STATE/wind_server.pid")" 2>/dev/null || true
  fi
  rm -f "$STATE/wind_server.pid" "$STATE/wind_supervisor.pid" "$STATE/trainer.pid"
  echo "up: wind server stopped"
}
on_signal() {
  STOPPING=1
  if [ -n "$TRAINER" ] && kill -0 "$TRAINER" 2>/dev/null; then
    kill -TERM "$TRAINER" 2>/dev/null || true   # the trainer latches it: finishes the iteration, saves, exits
  else
    exit 0
  fi
}
trap stop_server EXIT
trap on_signal INT TERM

echo "up: starting the wind server (model=$MODEL, listening on $ENDPOINT, started again if it dies); log: $LOG"
RID="up-$$-$RANDOM"      # this run's replica id: the health check must find THIS server, not another process
: > "$LOG"
$PY -m trainer.wind_supervisor --model "$MODEL" --listen "$ENDPOINT" --replica-id "$RID" --log "$LOG" \
  --pid-file "$STATE/wind_server.pid" --start-timeout "$HEALTH_TIMEOUT_S" &
SUPERVISOR=$!
echo $SUPERVISOR > "$STATE/wind_supervisor.pid"
# wait for the server's ready line; a server that dies (a busy port, a bad checkpoint) is reported at once: the
# supervisor prints the last lines of its log and exits
t0=$SECONDS
until grep -q '"event": "ready"' "$LOG" 2>/dev/null; do
  if ! kill -0 "$SUPERVISOR" 2>/dev/null; then
    if grep -qi "address already in use" "$LOG"; then
      echo "up: ${ENDPOINT} is taken by another process; free it or choose another: make up ZENOH_ENDPOINT=tcp/127.0.0.1:7500" >&2
    fi
    exit 1
  fi
  if [ $((SECONDS - t0)) -ge "$HEALTH_TIMEOUT_S" ]; then
    echo "up: the wind server did not report ready within ${HEALTH_TIMEOUT_S} s; see $LOG" >&2
    exit 1
  fi
  [ "$STOPPING" = 1 ] && exit 0
  sleep 0.2
done
HEALTH=$($PY -m wind_server health --zenoh-connect "$ENDPOINT" --timeout 30) || { echo "up: the wind server is not healthy; see $LOG" >&2; exit 1; }
if ! grep -q "\"replica_id\": \"$RID\"" <<< "$HEALTH"; then
  echo "up: the replica answering at $ENDPOINT is not the one this script started ($RID): $HEALTH" >&2
  echo "up: another process serves that endpoint; stop it or choose another: make up ZENOH_ENDPOINT=tcp/127.0.0.1:7500" >&2
  exit 1
fi
echo "up: wind server ready in $((SECONDS - t0)) s; starting the trainer"
$PY -m trainer.main --wind-model "$MODEL" --wind-endpoint "$ENDPOINT" --no-start-server "$@" &
TRAINER=$!
echo $TRAINER > "$STATE/trainer.pid"
rc=""
WATCH=("$TRAINER" "$SUPERVISOR")
while [ -z "$rc" ]; do   # a trapped signal interrupts `wait`; wait again until the trainer has really exited
  DONE=""
  wait -n -p DONE "${WATCH[@]}"
  st=$?
  if [ "${DONE:-}" = "$TRAINER" ]; then
    rc=$st
  elif [ "${DONE:-}" = "$SUPERVISOR" ]; then   # it gave up (it printed why) or died: no wind for the trainer
    WATCH=("$TRAINER")
    WIND_FAILED=1
    echo "up: the wind server could not be kept running (log: $LOG); stopping the trainer (it resumes from its" \
         "last checkpoint when you run the same command again)" >&2
    kill -TERM "$TRAINER" 2>/dev/null || true
    sleep 1
    kill -TERM "$TRAINER" 2>/dev/null || true   # the second one: stop now, the iteration cannot finish without wind
  fi
done
[ "$WIND_FAILED" = 1 ] && exit 1
if [ "$STOPPING" = 1 ] && { [ "$rc" = 0 ] || [ "$rc" = 130 ] || [ "$rc" = 143 ]; }; then
  echo "up: stopped cleanly (checkpoint saved); continue with the same command"
  exit 0
fi
exit "$rc"
