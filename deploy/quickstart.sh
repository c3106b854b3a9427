#!/usr/bin/env bash
# Install Tether into .venv and run the UF formation scenario, leaving a run directory.
# Usage: bash deploy/quickstart.sh [extra `tether run` flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e .
exec .venv/bin/tether run scenarios/uf_formation.yaml "$@"
