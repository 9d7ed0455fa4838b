#!/usr/bin/env bash
# System packages: Debian's OpenFOAM v1912 (CFD ground truth). Needs root.
set -euo pipefail
if command -v simpleFoam >/dev/null 2>&1; then echo "system-deps: OpenFOAM present"; exit 0; fi
if [ "$(id -u)" != 0 ]; then echo "system-deps: run as root (sudo make system-deps)" >&2; exit 1; fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq openfoam >/dev/null
echo "system-deps: installed $(dpkg-query -W -f='${Package} ${Version}' openfoam)"
