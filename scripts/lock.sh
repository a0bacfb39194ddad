#!/usr/bin/env bash
# Re-pin requirements/constraints.txt: install requirements.txt into a fresh
# throw-away venv and record the exact versions pip chose.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PY=${PYTHON:-python3.11}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$PY" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install --quiet -r "$ROOT/requirements/requirements.txt" \
    -c "$ROOT/requirements/pre-constraints.txt"
"$tmp/venv/bin/python" "$ROOT/scripts/lock_requirements.py" "$ROOT/requirements/constraints.txt"
