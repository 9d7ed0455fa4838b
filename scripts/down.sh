#!/usr/bin/env bash
# Stop whatever `make up` left running (pid files in $WINDSAR_STATE_DIR, default .run/): the trainer first, then
# the wind server's supervisor (which stops the server it keeps running), then anything left.
set -uo pipefail
cd "$(dirname "$0")/.."
STATE=${WINDSAR_STATE_DIR:-.run}
shopt -s nullglob
found=0
for f in "$STATE/trainer.pid" "$STATE/wind_supervisor.pid" "$STATE"/*.pid; do
  [ -f "$f" ] || continue
  found=1
  pid=$(cat "$f")
  if kill -0 "$pid" 2>/dev/null; then
    kill -TERM "$pid"
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
    echo "down: stopped $(basename "$f" .pid) (pid $pid)"
  fi
  rm -f "$f"
done
[ "$found" = 1 ] || echo "down: nothing running"
