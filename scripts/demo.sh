#!/usr/bin/env bash
# The main job on a fresh machine: set everything up, then run the paper's simulation
# scenario over the real ROS graph (nodes as processes, lockstep), recorded to MCAP, with
# the summary and the plots in runs/paper_sim/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
source scripts/env.sh
.venv/bin/fwfr-takeoff run paper_sim -o runs/paper_sim "$@"
