#!/usr/bin/env bash
# Creates .venv (if needed) and installs torch's CPU build first, then the project with its test extras.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
# torch first: 2.13.0 is the CPU build on this machine's disk; a loose requirement would pull CUDA.
python -m pip install -q "torch==2.13.0"
python -m pip install -q -e ".[test]"
