#!/usr/bin/env bash
# The main job: the wind server as its own process, then the trainer.
# Ctrl-C (or SIGTERM, e.g. `make down` / `docker stop`) asks the trainer to finish its iteration and save a
# checkpoint, then stops the wind server; a clean stop exits 0 (resume: the same command again).
# Extra arguments go to `python -m trainer.main` (e.g. --quick, --resume, --resume-from checkpoints/policy.pt).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${WINDSAR_PYTHON:-.venv/bin/python}
ENDPOINT=${ZENOH_ENDPOINT:-tcp/127.0.0.1:7447}
MODEL=${WIND_MODEL:-surrogate}
HEALTH_TIMEOUT_S=${WINDSAR_HEALTH_TIMEOUT_S:-120}
LOG=logs/wind_server.log
mkdir -p .run logs
if [ -f .run/wind_server.pid ] && kill -0 "$(cat .run/wind_server.pid)" 2>/dev/null; then
  echo "up: a wind server is already running (pid $(cat .run/wind_server.pid)); run 'make down' first" >&2
  exit 1
fi
if [ "$MODEL" = surrogate ] && [ ! -f checkpoints/wind_surrogate.pt ]; then
  echo "up: checkpoints/wind_surrogate.pt is missing; using the analytic wind model instead" >&2
  MODEL=analytic
fi
TRAINER=""
STOPPING=0
stop_server() {
  if [ -f .run/wind_server.pid ]; then
    pid=$(cat .run/wind_server.pid)
    kill -TERM "$pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
    rm -f .run/wind_server.pid .run/trainer.pid
    echo "up: wind server stopped"
  fi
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

echo "up: starting the wind server (model=$MODEL, listening on $ENDPOINT); log: $LOG"
RID="up-$$-$RANDOM"      # this run's replica id: the health check must find THIS server, not another process
$PY -m wind_server serve --model "$MODEL" --zenoh-mode peer --zenoh-listen "$ENDPOINT" --replica-id "$RID" > "$LOG" 2>&1 &
SERVER=$!
echo $SERVER > .run/wind_server.pid
# wait for the server's ready line; a server that dies (a busy port, a bad checkpoint) is reported at once
t0=$SECONDS
until grep -q '"event": "ready"' "$LOG" 2>/dev/null; do
  if ! kill -0 "$SERVER" 2>/dev/null; then
    rm -f .run/wind_server.pid
    echo "up: the wind server exited during start-up; the last lines of $LOG:" >&2
    tail -n 5 "$LOG" | sed 's/^/  /' >&2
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
echo $TRAINER > .run/trainer.pid
while :; do      # a trapped signal interrupts `wait`; wait again until the trainer has really exited
  wait "$TRAINER"
  rc=$?
  kill -0 "$TRAINER" 2>/dev/null || break
done
if [ "$STOPPING" = 1 ] && { [ "$rc" = 0 ] || [ "$rc" = 130 ] || [ "$rc" = 143 ]; }; then
  echo "up: stopped cleanly (checkpoint saved); continue with the same command"
  exit 0
fi
exit "$rc"
