#!/usr/bin/env bash
# Create the project's virtual environment and install the pinned dependencies into it.
# torch is pinned to 2.13.0 (CPU build); see README.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if ! "$PYTHON" -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null; then
  echo "setup: Python >= 3.11 is required (found: $("$PYTHON" --version 2>&1)); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev]'
# OpenFOAM is only needed to generate CFD data and for the CFD tests; install it when we can.
if ! command -v simpleFoam >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    bash scripts/system_deps.sh
  else
    echo "setup: OpenFOAM not found; CFD generation and its tests need it: sudo apt-get install -y openfoam" >&2
  fi
fi
echo "setup: done (.venv)"
