#!/usr/bin/env bash
# Refresh uv.lock from pyproject.toml: `bash deploy/lock.sh [UV LOCK FLAGS...]`.
#   bash deploy/lock.sh                          after a change to pyproject.toml: keeps
#                                                every pin that still fits, adds what is new
#   bash deploy/lock.sh --upgrade-package NAME   move one package to its newest release
#   bash deploy/lock.sh --upgrade                move everything (a deliberate change)
# Then run the test command (bash tests/run.sh) and commit uv.lock. uv is the version of
# deploy/uv.txt, installed into .venv (by deploy/install.sh, or here if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
if [ ! -x .venv/bin/uv ]; then
  .venv/bin/python -m pip install -q --disable-pip-version-check --require-hashes --no-deps \
    -r deploy/uv.txt
fi
exec .venv/bin/uv lock "$@"
