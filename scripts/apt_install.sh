#!/usr/bin/env bash
# apt_install.sh WHO PACKAGE...: install Debian packages that a script of this project found
# missing, with apt where this user may (root, or sudo without a password); otherwise say
# what is missing and how to install it, and exit 1. WHO names the caller in the messages.
set -euo pipefail
who=$1
shift
if ! command -v apt-get >/dev/null 2>&1; then
  echo "$who: missing $* and no apt-get: install them with this system's package manager" >&2
  exit 1
fi
if [ "$(id -u)" -eq 0 ]; then
  as_root=()
elif sudo -n true 2>/dev/null; then
  as_root=(sudo -n)
else
  echo "$who: missing $*; install them: sudo apt-get install $*" >&2
  exit 1
fi
echo "$who: installing $* (apt)"
export DEBIAN_FRONTEND=noninteractive
"${as_root[@]}" apt-get update -qq
"${as_root[@]}" apt-get install -y -qq --no-install-recommends "$@" >/dev/null
