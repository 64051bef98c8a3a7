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
# --no-compile: compiling the bytecode of every file of torch, Ray and scipy took most of this
# script's time; Python writes a module's bytecode when it is first imported instead (test.sh and
# run.sh unset PYTHONDONTWRITEBYTECODE so that it may).
python -m pip install -q --no-compile "torch==2.13.0"
python -m pip install -q --no-compile -e ".[test]"
