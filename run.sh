#!/usr/bin/env bash
# The run command: set up the environment, then train Q-learning on the paper's Exp 1 and route its starts.
set -euo pipefail
cd "$(dirname "$0")"
./scripts/setup-env.sh
. .venv/bin/activate
mkdir -p data
flowroute train scenarios/paper-exp1.json --algorithm qlearning --episodes 20000 --out data/exp1-qlearning.npz
flowroute route data/exp1-qlearning.npz --scenario scenarios/paper-exp1.json
