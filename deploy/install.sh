#!/usr/bin/env bash
# Create .venv (if missing) and install Tether into it from the lock, uv.lock:
# `bash deploy/install.sh [EXTRA...]`, EXTRA being an extra of pyproject.toml such as
# "dev" (the test and lint tools). Every library and tool gets the exact version and
# hash the lock names, whatever the registry has released since; the example
# controllers (examples/controllers) are installed too. uv itself comes at the version
# and hashes of deploy/uv.txt. Output goes to .venv/install.log, shown if it fails.
# Refresh the lock: bash deploy/lock.sh (README.md, Development).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "Creating .venv with $("$PYTHON" --version)..."
  "$PYTHON" -m venv .venv
fi
extras=()
for extra in "$@"; do extras+=(--extra "$extra"); done
log=.venv/install.log
echo "Installing tether-cosim${*:+ [$*]} from uv.lock into .venv (log: $log)..."
fail() {
  tail -n 40 "$log" >&2
  echo "$1; the whole log is in $log." >&2
  exit 1
}
: > "$log"
.venv/bin/python -m pip install --disable-pip-version-check --require-hashes --no-deps \
  -r deploy/uv.txt >> "$log" 2>&1 || fail "The install of uv (deploy/uv.txt) failed"
# --locked: refuse a lock that no longer matches pyproject.toml (CI fails on a stale lock).
# --inexact: keep what else the venv holds (pip, the example controllers).
if ! .venv/bin/uv sync --locked --inexact "${extras[@]}" >> "$log" 2>&1; then
  if grep -q "needs to be updated" "$log"; then
    fail "uv.lock does not match pyproject.toml: run 'bash deploy/lock.sh' and commit uv.lock"
  fi
  fail "The install failed"
fi
.venv/bin/uv pip install --python .venv/bin/python --no-deps -e examples/controllers \
  >> "$log" 2>&1 || fail "The install of examples/controllers failed"
