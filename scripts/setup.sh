#!/usr/bin/env bash
# Create .venv and install the project with its dev and cluster extras.
# torch is pinned to the CPU build 2.13.0 (the package metadata keeps a looser range).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --disable-pip-version-check torch==2.13.0
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[dev,cluster]" "torch==2.13.0"
