#!/usr/bin/env bash
# The docs' picture of a run's page: an offline paper_sim run, its page
# (`fwfr-takeoff report LOG --html`), and headless Chromium's screenshot of it, into
# docs/images/run_page.png.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh >/dev/null
browser=$(bash scripts/chromium.sh | tail -1)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
.venv/bin/fwfr-takeoff simulate paper_sim --profile prototype -o "$work/run.mcap" >/dev/null
.venv/bin/fwfr-takeoff report "$work/run.mcap" --html "$work/run.html" >/dev/null
mkdir -p docs/images
"$browser" --headless=new --no-sandbox --disable-gpu --hide-scrollbars --window-size=1100,1500 \
  --virtual-time-budget=3000 --screenshot=docs/images/run_page.png "file://$work/run.html" \
  >/dev/null 2>&1
echo "screenshots: docs/images/run_page.png"
