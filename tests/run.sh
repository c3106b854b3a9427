#!/usr/bin/env bash
# Install everything into .venv and run the whole test suite: lint, types, layers, tests.
# Usage: bash tests/run.sh [PYTEST ARGS...]     (from anywhere; CI runs it via .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install.sh dev
# The example controllers (examples/controllers), a package installed as users install
# theirs: tests/test_user_controllers.py runs them. pip's output goes to the same log.
echo "Installing the example controllers into .venv (log: .venv/install.log)..."
if ! .venv/bin/python -m pip install -e examples/controllers >> .venv/install.log 2>&1; then
  tail -n 40 .venv/install.log >&2
  echo "The install of examples/controllers failed; the whole log is in .venv/install.log." >&2
  exit 1
fi
echo "== ruff"
.venv/bin/ruff check .
echo "== mypy"
.venv/bin/mypy
echo "== lint-imports"
.venv/bin/lint-imports --no-cache
echo "== pytest"
.venv/bin/python -m pytest "$@"
