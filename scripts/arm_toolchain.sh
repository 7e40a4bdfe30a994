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
exec bash "$(dirname "$0")/apt_install.sh" arm_toolchain "${missing[@]}"
