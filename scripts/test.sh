#!/usr/bin/env bash
# Set everything up, then run the whole test suite (unit, integration with real node
# processes, colcon build, ROS linters), then the core's tests once more with the floating
# point of another CPU (scripts/other_cpu_numerics.py): no test may hold only on the
# machine that wrote it. Arguments go to pytest, and then the second pass is left out.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
source scripts/env.sh
if [ $# -gt 0 ]; then
  exec .venv/bin/python -m pytest -q -p no:cacheprovider test/ "$@"
fi
.venv/bin/python -m pytest -q -p no:cacheprovider test/
numerics="$(.venv/bin/python scripts/other_cpu_numerics.py)"
echo "test: the core's tests again with another CPU's floating point (${numerics##*# })"
eval "$numerics"
exec .venv/bin/python -m pytest -q -p no:cacheprovider -m unit test/
