#!/usr/bin/env bash
# Installs what the interop tests (tests/interop/, hil/tests/autopilot_interop.rs) need
# beyond scripts/setup.sh's Debian packages (socat among them):
#   - a Python venv under target/interop-venv with pinned, independent MAVLink peers from PyPI:
#     pymavlink (mavgen, mavlogdump) and MAVSDK (whose wheel ships mavsdk_server).
# Idempotent: a second run installs nothing. Packages only from the registries, by name.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${INTEROP_VENV:-$ROOT/target/interop-venv}"
PYMAVLINK_VERSION="2.4.50"
MAVSDK_VERSION="3.17.4"  # the last gRPC line: its wheel ships bin/mavsdk_server (4.x ships a C library instead)
PYTHON="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup-interop: creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi

want() { # is package $1 installed at version $2?
  local shown
  shown="$("$VENV/bin/python" -m pip show "$1" 2>/dev/null || true)"
  grep -qx "Version: $2" <<<"$shown"
}
pkgs=()
want pymavlink "$PYMAVLINK_VERSION" || pkgs+=("pymavlink==$PYMAVLINK_VERSION")
want mavsdk "$MAVSDK_VERSION" || pkgs+=("mavsdk==$MAVSDK_VERSION")
if ((${#pkgs[@]})); then
  echo "setup-interop: pip install ${pkgs[*]}"
  # lxml makes mavgen faster and validates the XML; future is pymavlink's own dependency.
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check "${pkgs[@]}" "lxml>=4,<7"
else
  echo "setup-interop: pymavlink $PYMAVLINK_VERSION and mavsdk $MAVSDK_VERSION present in $VENV"
fi
