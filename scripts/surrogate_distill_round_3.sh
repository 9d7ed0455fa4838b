#!/usr/bin/env bash
# Rebuild the wind surrogate v0.4 from the v0.3 model in git history (wind_server/surrogate/README.md,
# "Distillation", round 3). Needs the v0.3 chain's control teacher runs/wind_ft/wind_surrogate.pt
# (bash scripts/surrogate_distill_rounds_1_2.sh makes it). About 1 h of one CPU core. The result goes to
# runs/wind_distill3/wind_surrogate.pt (copy it and its .json to checkpoints/ to ship it).
#
#   bash scripts/surrogate_distill_round_3.sh            # every step; a step whose output exists is skipped
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
THREADS=${THREADS:-1}
V03_COMMIT=d543ecf          # the commit that shipped checkpoints/wind_surrogate.pt v0.3
mkdir -p runs/pseudo runs/wind_distill3
step() { echo "== $*" >&2; }

if [ ! -f runs/v03.pt ]; then
  step "v0.3 model from git ($V03_COMMIT)"
  git show "$V03_COMMIT:checkpoints/wind_surrogate.json" > runs/v03.json     # config + normalisation beside it
  git show "$V03_COMMIT:checkpoints/wind_surrogate.pt" > runs/v03.pt.tmp && mv runs/v03.pt.tmp runs/v03.pt
fi
if [ ! -f runs/wind_ft/wind_surrogate.pt ]; then
  echo "error: runs/wind_ft/wind_surrogate.pt (the v0.3 chain's control teacher) is missing:" \
       "run bash scripts/surrogate_distill_rounds_1_2.sh first" >&2
  exit 2
fi
if [ ! -f runs/pseudo/pseudo3_f16.npz ]; then
  step "2000 new districts labelled by teacher 3: the mean of the symmetry-averaged v0.3 and control models"
  $PY -m wind_server.surrogate.distill --n 2000 --teacher runs/v03.pt runs/wind_ft/wind_surrogate.pt \
    --seed0 700100000 --out runs/pseudo/pseudo3_f16.npz --threads "$THREADS"
fi
if [ ! -f runs/wind_distill3/wind_surrogate.pt ]; then
  step "student 3 (v0.4): v0.3 + every CFD training layout + the 2000 districts of teacher 3 (8 epochs, lr 5e-4)"
  $PY -m wind_server.surrogate.train --init-from runs/v03.pt --pseudo runs/pseudo/pseudo3_f16.npz \
    --lr 5e-4 --epochs 8 --threads "$THREADS" --chunk-minutes 600 --checkpoint runs/wind_distill3/wind_surrogate.pt \
    --state runs/wind_distill3/state.pt
fi
step "done: runs/wind_distill3/wind_surrogate.pt; python -m benchmarks.wind_accuracy --checkpoint runs/wind_distill3/wind_surrogate.pt"
