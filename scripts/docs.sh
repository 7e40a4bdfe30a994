#!/usr/bin/env bash
# Build the documentation site into site/ in strict mode (a broken link, a missing page or
# a warning fails): the reference pages generated from the code first, then MkDocs. Nothing
# of it is needed to run the package.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh >/dev/null
.venv/bin/python -m fwfr_takeoff.tools.reference docs
.venv/bin/python -m mkdocs build --strict --site-dir site "$@"
echo "docs: site/index.html"
