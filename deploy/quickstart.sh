#!/usr/bin/env bash
# Install Tether into .venv and run the UF formation scenario, distributed and headless,
# leaving a run directory. Usage: bash deploy/quickstart.sh [extra `tether run` flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/install.sh foxglove   # with the Foxglove SDK: --viewer foxglove, export --format mcap
exec .venv/bin/tether run scenarios/uf_formation.yaml "$@"
