#!/usr/bin/env bash
# Set up (scripts/setup.sh), then replay the bundled fixture log with the bundled SILM checkpoint.
# Writes out/intersection.silm.mcap (the fixture itself is never modified).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
.venv/bin/replay run fixtures/intersection.mcap -o out/intersection.silm.mcap --force
.venv/bin/replay info out/intersection.silm.mcap
