#!/usr/bin/env bash
# mypy --strict on code written as users write it, against `import tether` alone: the
# example controllers, the outside agent, the learning example, a package fresh from
# `tether new-controller`, and
# the controllers of README.md and docs/*.md.
# Each is checked from its own folder with no configuration of ours, as its author would.
# (An editable install hides packages behind an import hook that mypy cannot follow, so
# MYPYPATH names Tether's source folders, and --follow-imports=silent keeps mypy from
# reporting on them, as it does not report on an installed package.)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
export MYPYPATH="$root/services:$root/schemas"
mypy=("$root/.venv/bin/mypy" --strict --follow-imports=silent --no-incremental --cache-dir /dev/null --config-file /dev/null)
(cd examples/controllers && "${mypy[@]}" tether_examples measure.py)
(cd examples && "${mypy[@]}" outside_agent.py)
(cd examples/learning && "${mypy[@]}" train.py agreement.py)
"$root/.venv/bin/tether" new-controller my-law --dir "$tmp" > /dev/null
(cd "$tmp/my-law" && "${mypy[@]}" my_law tests)
# The controllers of README.md and docs/*.md, as a user would copy them.
mkdir "$tmp/docs"
"$root/.venv/bin/python" tests/dockit.py "$tmp/docs" > /dev/null
(cd "$tmp/docs" && "${mypy[@]}" .)
