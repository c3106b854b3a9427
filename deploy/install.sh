#!/usr/bin/env bash
# Create .venv (if missing) and install Tether into it: `bash deploy/install.sh [EXTRA]`,
# EXTRA being a pip extra such as "dev". pip's output goes to .venv/install.log and is
# shown only if the install fails.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
extra=${1:-}
if [ ! -x .venv/bin/python ]; then
  echo "Creating .venv with $("$PYTHON" --version)..."
  "$PYTHON" -m venv .venv
fi
target="."
[ -n "$extra" ] && target=".[$extra]"
echo "Installing tether-cosim${extra:+ [$extra]} into .venv (log: .venv/install.log)..."
if ! { .venv/bin/python -m pip install --upgrade pip \
       && .venv/bin/python -m pip install -e "$target"; } > .venv/install.log 2>&1; then
  tail -n 40 .venv/install.log >&2
  echo "The install failed; the whole log is in .venv/install.log." >&2
  exit 1
fi
