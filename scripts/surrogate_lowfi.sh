#!/usr/bin/env bash
# Wind surrogate v0.5 (cheap labels): v0.4 + a second output head trained on cheap low-fidelity OpenFOAM
# labels (steady simpleFoam, ~25 s a case against ~190 s for the URANS truth) of new random districts and of
# Manhattan-like street grids, beside the URANS cases on the first head (wind_server/surrogate/README.md,
# "Cheap labels: fidelity heads"). Every step whose output exists is skipped, so the script resumes.
#
#   bash scripts/surrogate_lowfi.sh                        # uses the committed data/wind_steady_f16.npz
#   RANDOM_SEEDS=5000000:5000400 STREET_SEEDS=6000000:6000150 GENERATE=1 bash scripts/surrogate_lowfi.sh
#                                                          # regenerate / extend the steady labels first (~1 h a
#                                                          # 100 cases per core; WORKERS=2 uses both cores)
# The result goes to runs/wind_lowfi/wind_surrogate.pt (copy it and its .json to checkpoints/ to ship it).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
THREADS=${THREADS:-1}
WORKERS=${WORKERS:-1}
EPOCHS=${EPOCHS:-8}
GENERATE=${GENERATE:-0}
RANDOM_SEEDS=${RANDOM_SEEDS:-5000000:5000400}
STREET_SEEDS=${STREET_SEEDS:-6000000:6000150}
V04_COMMIT=91c2943          # the commit that shipped checkpoints/wind_surrogate.pt v0.4
STORE=data/wind_steady_f16.npz
mkdir -p runs/wind_lowfi runs/cfd
step() { echo "== $*" >&2; }

if [ ! -f runs/v04.pt ]; then
  step "v0.4 model from git ($V04_COMMIT)"
  git show "$V04_COMMIT:checkpoints/wind_surrogate.json" > runs/v04.json
  git show "$V04_COMMIT:checkpoints/wind_surrogate.pt" > runs/v04.pt.tmp && mv runs/v04.pt.tmp runs/v04.pt
fi
if [ "$GENERATE" = 1 ] || [ ! -f "$STORE" ]; then
  step "steady low-fidelity labels: random districts $RANDOM_SEEDS, street grids $STREET_SEEDS (resumable)"
  $PY -m wind_server.cfd generate --fidelity steady --steady-max-iters 500 --out runs/cfd/openfoam-steady-128 \
    --seeds "$RANDOM_SEEDS" --workers "$WORKERS" --tag steady
  $PY -m wind_server.cfd generate --fidelity steady --steady-max-iters 500 --layouts streets \
    --out runs/cfd/openfoam-steady-streets-128 --seeds "$STREET_SEEDS" --workers "$WORKERS" --tag steady-streets
  step "compact store $STORE (float16, merged with what it holds)"
  $PY -m wind_server.data.store build --dirs runs/cfd/openfoam-steady-128 runs/cfd/openfoam-steady-streets-128 \
    --out "$STORE"
fi
if [ ! -f runs/wind_lowfi/wind_surrogate.pt ]; then
  step "v0.5: v0.4 + fidelity heads on the URANS training cases (head 0) and the steady districts (head 1), x 8 symmetries"
  $PY -m wind_server.surrogate.train --init-from runs/v04.pt --fidelity-heads --pseudo "$STORE" \
    --pseudo-symmetries 8 --lr 5e-4 --epochs "$EPOCHS" --threads "$THREADS" --chunk-minutes 600 \
    --checkpoint runs/wind_lowfi/wind_surrogate.pt --state runs/wind_lowfi/state.pt
fi
step "done: runs/wind_lowfi/wind_surrogate.pt; python -m benchmarks.wind_accuracy --checkpoint runs/wind_lowfi/wind_surrogate.pt"
