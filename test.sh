#!/usr/bin/env bash
# The test command: set up the environment, lint, type-check, run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")"
./scripts/setup-env.sh
. .venv/bin/activate
ruff check .
mypy app workers frontend bench
python -m pytest -q -n 2 --dist loadgroup --no-loadscope-reorder "$@"  # two workers, groups in file order: the long ones first (tests/conftest.py)
