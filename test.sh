#!/usr/bin/env bash
# The test command: set up the environment, lint, type-check, run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")"
# Each test process (servers, workers, CLI runs) would compile the project's modules again when the
# environment forbids writing bytecode: let the first one write it.
unset PYTHONDONTWRITEBYTECODE
./scripts/setup-env.sh
. .venv/bin/activate
ruff check .
# The numba kernels compile into their on-disk cache beside mypy (which uses one core), so the
# suite's processes load them instead of compiling the same kernels at once (scripts/warm_kernels.py).
python scripts/warm_kernels.py > .warm-kernels.log 2>&1 &
warm=$!
mypy app workers frontend bench
wait "$warm" || { cat .warm-kernels.log; exit 1; }
python -m pytest -q -n 2 --dist loadgroup --no-loadscope-reorder "$@"  # two workers, groups in file order: the long ones first (tests/conftest.py)
