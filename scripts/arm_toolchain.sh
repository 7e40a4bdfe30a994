#!/usr/bin/env bash
# The Cortex-M4 toolchain of `make -C firmware arm` and `make -C firmware qemu-test`:
# Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm. Installs them
# with apt where they are missing and this user may (root, or sudo without a password);
# otherwise says what is missing and exits 1.
set -euo pipefail
missing=()
command -v arm-none-eabi-gcc >/dev/null 2>&1 || missing+=(gcc-arm-none-eabi)
if ! command -v arm-none-eabi-gcc >/dev/null 2>&1 ||
    [ ! -f "$(arm-none-eabi-gcc -print-file-name=rdimon.specs)" ]; then
  missing+=(libnewlib-arm-none-eabi)
fi
command -v qemu-system-arm >/dev/null 2>&1 || missing+=(qemu-system-arm)
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if command -v apt-get >/dev/null 2>&1; then
  if [ "$(id -u)" -eq 0 ]; then
    as_root=()
  elif sudo -n true 2>/dev/null; then
    as_root=(sudo -n)
  else
    echo "arm_toolchain: missing ${missing[*]}; install them: sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
  echo "arm_toolchain: installing ${missing[*]} (apt)"
  export DEBIAN_FRONTEND=noninteractive
  "${as_root[@]}" apt-get update -qq
  "${as_root[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  exit 0
fi
echo "arm_toolchain: missing ${missing[*]} and no apt-get: install the Arm GNU toolchain" \
  "(arm-none-eabi-gcc with newlib) and qemu-system-arm" >&2
exit 1
