#!/usr/bin/env bash
# Set up (scripts/setup.sh), then lint, type-check and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check tracking silm replay tests bench
.venv/bin/ruff format --check tracking silm replay tests bench
.venv/bin/mypy
.venv/bin/python -m pytest tests
