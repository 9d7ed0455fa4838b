#!/usr/bin/env bash
# The GPU check, one prepared script for a machine with a GPU (docs/RUNNING.md, "On a workstation"):
#  1. the learner's samples/s on the GPU against the CPU, side by side: the same short training (phase-2 wind,
#     pure PPO, the default 64 envs x 64 steps) with --device cpu and --device cuda, then with --sim-workers auto;
#  2. the larger surrogate (--recipe large: ~9x the parameters of v0.6, the same data) trained on the GPU in
#     chunks, and its accuracy beside v0.6's (benchmarks.wind_accuracy).
# Results land in $OUT (default results/gpu_check): one JSON per part and the logs. Resumable: a finished part is
# skipped on a second run. The surrogate trains on the data the project ships (data/, wind_server/data).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${WINDSAR_PYTHON:-.venv/bin/python}
OUT=${OUT:-results/gpu_check}
ITERS=${ITERS:-20}
SURROGATE_MINUTES=${SURROGATE_MINUTES:-8}
mkdir -p "$OUT"
$PY -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else 3)' || {
  echo "gpu_check: torch sees no GPU here; nothing to measure" >&2; exit 3; }
$PY -c 'import torch; print(f"gpu_check: {torch.cuda.get_device_name(0)}, torch {torch.__version__}")'

train() {  # name, extra flags: a short phase-2 run; its per-iteration samples/s from metrics.jsonl
  local name=$1; shift
  [ -f "$OUT/train_$name/metrics.jsonl" ] && return 0
  $PY -m trainer.train --start-phase 2 --imitation-iterations 0 --iterations "$ITERS" --max-iterations "$ITERS" \
    --wind-model analytic --run-dir "$OUT/train_$name" --no-progress --wind-endpoint "tcp/127.0.0.1:$((7600 + RANDOM % 300))" \
    "$@" > "$OUT/train_$name.log" 2>&1
}
train cpu --device cpu --sim-workers 1
train cuda --device cuda --sim-workers 1
train cuda_auto_workers --device cuda --sim-workers auto
$PY - "$OUT" <<'EOF'
import json, statistics, sys
from pathlib import Path
out = Path(sys.argv[1])
rows = {}
for name in ("cpu", "cuda", "cuda_auto_workers"):
    m = [json.loads(line) for line in (out / f"train_{name}" / "metrics.jsonl").read_text().splitlines()]
    steady = m[2:] or m                       # the first iterations include start-up
    rows[name] = {k: round(statistics.median(x[k] for x in steady), 3) for k in ("samples_per_s", "collect_s", "learn_s")}
rows["cuda_vs_cpu_samples_per_s"] = round(rows["cuda"]["samples_per_s"] / rows["cpu"]["samples_per_s"], 2)
(out / "learner.json").write_text(json.dumps(rows, indent=1) + "\n")
print(json.dumps(rows))
EOF

# the larger surrogate: chunks of SURROGATE_MINUTES until its run is finished (resumable state in $OUT)
CK="$OUT/wind_surrogate_large.pt"; STATE="$OUT/surrogate_large_state.pt"
resume=()
[ -f "$STATE" ] && resume=(--resume)
until [ -f "${CK%.pt}.json" ] && $PY -c 'import json, sys; sys.exit(0 if json.load(open(sys.argv[1])).get("finished") else 1)' "${CK%.pt}.json"
do
  $PY -m wind_server.surrogate.train --device cuda --recipe large --checkpoint "$CK" --state "$STATE" \
    --chunk-minutes "$SURROGATE_MINUTES" "${resume[@]}" | tee -a "$OUT/surrogate_large.log"
  resume=(--resume)
done
$PY -m benchmarks.wind_accuracy --checkpoint "$CK" --out "$OUT/wind_accuracy_large.json" | tee "$OUT/wind_accuracy_large.log"
echo "gpu_check: done; $OUT/learner.json, $OUT/wind_accuracy_large.json"
