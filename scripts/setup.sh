#!/usr/bin/env bash
# Installs what building and testing boatland needs on Debian 12, and nothing that is there
# already. Idempotent: a second run installs nothing. Needs root (or sudo) only when a package
# is missing.
set -euo pipefail

# Debian packages the build and the tests use:
#   build-essential  the C linker and libc headers cargo's link step needs
#   pkg-config       locating system libraries (libapriltag, OpenCV)
#   libapriltag-dev  Debian's AprilTag 3 library: the daemon's tag detector, the renderer's code table
#   libopencv-dev    OpenCV 4.6: solvePnP and camera calibration in the daemon
#   clang libclang-dev  the opencv crate generates its bindings with libclang at build time
#   socat            a pseudo-terminal pair for the serial end-to-end tests
#   python3-venv     the venv of the interop tests' Python peers (scripts/setup-interop.sh)
PACKAGES=(build-essential pkg-config socat python3-venv libapriltag-dev libopencv-dev clang libclang-dev)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: system packages present (${PACKAGES[*]})"
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found: install Rust (1.85 or newer) first, e.g. with rustup" >&2
  exit 1
fi
