#!/usr/bin/env bash
# Install everything into .venv from the lock and run the whole test suite: the lock's
# freshness, lint, types, layers, tests.
# Usage: bash tests/run.sh [PYTEST ARGS...]     (from anywhere; CI runs it via .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install.sh dev   # also the example controllers, which the tests run
if command -v npm >/dev/null; then
  echo "== npm ci (tests/foxglove_client: Foxglove's own client, pinned by its package-lock.json)"
  (cd tests/foxglove_client && npm ci --no-audit --no-fund --loglevel=error)
fi
echo "== uv lock --check (uv.lock matches pyproject.toml; refresh: bash deploy/lock.sh)"
.venv/bin/uv lock --check
echo "== ruff"
.venv/bin/ruff check .
echo "== mypy (strict: services, schemas, examples, a controller package from the template)"
.venv/bin/mypy
bash tests/typecheck_users.sh
echo "== lint-imports"
.venv/bin/lint-imports --no-cache
echo "== pytest"
.venv/bin/python -m pytest "$@"
