#!/usr/bin/env bash
# The main job: the wind server as its own process, then the trainer in the foreground.
# Ctrl-C (or SIGTERM) stops the trainer (which saves a checkpoint and exits) and then the wind server.
# Extra arguments go to `python -m trainer.main` (e.g. --quick, --resume, --resume-from checkpoints/policy.pt).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
ENDPOINT=${ZENOH_ENDPOINT:-tcp/127.0.0.1:7447}
MODEL=${WIND_MODEL:-surrogate}
mkdir -p .run logs
if [ -f .run/wind_server.pid ] && kill -0 "$(cat .run/wind_server.pid)" 2>/dev/null; then
  echo "up: a wind server is already running (pid $(cat .run/wind_server.pid)); run 'make down' first" >&2
  exit 1
fi
if [ "$MODEL" = surrogate ] && [ ! -f checkpoints/wind_surrogate.pt ]; then
  echo "up: checkpoints/wind_surrogate.pt is missing; using the analytic wind model instead" >&2
  MODEL=analytic
fi
stop() {
  if [ -f .run/wind_server.pid ]; then
    pid=$(cat .run/wind_server.pid)
    kill -TERM "$pid" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
    rm -f .run/wind_server.pid
    echo "up: wind server stopped"
  fi
}
trap stop EXIT
trap 'exit 130' INT TERM
echo "up: starting the wind server (model=$MODEL, listening on $ENDPOINT); log: logs/wind_server.log"
$PY -m wind_server serve --model "$MODEL" --zenoh-mode peer --zenoh-listen "$ENDPOINT" > logs/wind_server.log 2>&1 &
echo $! > .run/wind_server.pid
$PY -m wind_server health --zenoh-connect "$ENDPOINT" --timeout 120
echo "up: wind server healthy; starting the trainer (progress below; TensorBoard: .venv/bin/tensorboard --logdir runs)"
$PY -m trainer.main --wind-model "$MODEL" --wind-endpoint "$ENDPOINT" --no-start-server "$@"
