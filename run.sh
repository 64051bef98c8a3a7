#!/usr/bin/env bash
# The run command: set up the environment, then start the service on the embedded defaults:
# API on http://127.0.0.1:8000 (OpenAPI at /docs), a training worker on a local Ray, SQLite in
# ./data/flowroute.db, and the map viewer on http://127.0.0.1:8080. The first start creates the
# paper's Exp 1 field and queues a Q-learning job on it.
set -euo pipefail
cd "$(dirname "$0")"
unset PYTHONDONTWRITEBYTECODE  # the first start writes the bytecode the later ones load (scripts/setup-env.sh)
./scripts/setup-env.sh
. .venv/bin/activate
exec flowroute serve "$@"
