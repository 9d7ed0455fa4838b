#!/usr/bin/env bash
# Rebuild the shipped v0.3 wind surrogate from the v0.2 model in git history (wind_server/surrogate/README.md,
# "Distillation"). About 2 h on one CPU core. Intermediate models and pseudo-labelled districts go to runs/;
# the result to runs/wind_distill2/wind_surrogate.pt (copy it to checkpoints/ to ship it).
#
#   bash scripts/surrogate_distill_rounds_1_2.sh            # every step; a step whose output exists is skipped
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
V02_COMMIT=b514b63          # the last commit that changed checkpoints/wind_surrogate.pt before v0.3
mkdir -p runs/pseudo runs/wind_ft runs/wind_distill runs/wind_distill2
step() { echo "== $*" >&2; }

if [ ! -f runs/v02.pt ]; then
  step "v0.2 model from git ($V02_COMMIT)"
  git show "$V02_COMMIT:checkpoints/wind_surrogate.json" > runs/v02.json     # config + normalisation beside it
  git show "$V02_COMMIT:checkpoints/wind_surrogate.pt" > runs/v02.pt.tmp && mv runs/v02.pt.tmp runs/v02.pt
fi
if [ ! -f runs/wind_ft/wind_surrogate.pt ]; then
  step "teacher 2: v0.2 fine-tuned on the CFD training layouts (35 epochs, lr 5e-4)"
  $PY -m wind_server.surrogate.train --init-from runs/v02.pt --lr 5e-4 --epochs 35 --chunk-minutes 600 \
    --checkpoint runs/wind_ft/wind_surrogate.pt --state runs/wind_ft/state.pt
fi
if [ ! -f runs/pseudo/pseudo_f16.npz ]; then
  step "1500 random districts labelled by v0.2 averaged over the 8 symmetries"
  $PY -m wind_server.surrogate.distill --n 1500 --teacher runs/v02.pt --out runs/pseudo/pseudo_f16.npz
fi
if [ ! -f runs/wind_distill/wind_surrogate.pt ]; then
  step "student 1: v0.2 + CFD cases + the 1500 pseudo-labelled districts (12 epochs, lr 5e-4)"
  $PY -m wind_server.surrogate.train --init-from runs/v02.pt --pseudo runs/pseudo/pseudo_f16.npz --lr 5e-4 \
    --epochs 12 --chunk-minutes 600 --checkpoint runs/wind_distill/wind_surrogate.pt --state runs/wind_distill/state.pt
fi
if [ ! -f runs/pseudo/pseudo2_f16.npz ]; then
  step "2000 districts labelled by teacher 2 averaged over the 8 symmetries"
  $PY -m wind_server.surrogate.distill --n 2000 --teacher runs/wind_ft/wind_surrogate.pt --out runs/pseudo/pseudo2_f16.npz
fi
if [ ! -f runs/wind_distill2/wind_surrogate.pt ]; then
  step "student 2 (shipped): student 1 + CFD cases + the 2000 districts of teacher 2 (10 epochs, lr 5e-4)"
  $PY -m wind_server.surrogate.train --init-from runs/wind_distill/wind_surrogate.pt --pseudo runs/pseudo/pseudo2_f16.npz \
    --lr 5e-4 --epochs 10 --chunk-minutes 600 --checkpoint runs/wind_distill2/wind_surrogate.pt \
    --state runs/wind_distill2/state.pt
fi
step "done: runs/wind_distill2/wind_surrogate.pt; python -m benchmarks.wind_accuracy --checkpoint runs/wind_distill2/wind_surrogate.pt"
