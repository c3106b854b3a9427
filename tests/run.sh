#!/usr/bin/env bash
# Install everything into .venv and run the whole test suite: lint, types, layers, tests.
# Usage: bash tests/run.sh [PYTEST ARGS...]     (from anywhere; CI runs it via .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install.sh dev
echo "== ruff"
.venv/bin/ruff check .
echo "== mypy"
.venv/bin/mypy
echo "== lint-imports"
.venv/bin/lint-imports --no-cache
echo "== pytest"
.venv/bin/python -m pytest "$@"
