#!/usr/bin/env bash
# Set everything up, then run the whole test suite (unit, integration with real node
# processes, colcon build, ROS linters).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
source scripts/env.sh
exec .venv/bin/python -m pytest -q -p no:cacheprovider test/ "$@"
