#!/usr/bin/env bash
# The browser of the run page's test (a real one, headless): Debian's chromium, installed
# with apt where it is missing and this user may; prints its command.
set -euo pipefail
for name in chromium chromium-browser; do
  if command -v "$name" >/dev/null 2>&1; then
    command -v "$name"
    exit 0
  fi
done
bash "$(dirname "$0")/apt_install.sh" chromium chromium >&2
command -v chromium
