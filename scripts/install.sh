#!/usr/bin/env bash
# Install what visionsync needs on a fresh machine (sourced by scripts/compare.sh and scripts/test.sh):
#  1. Debian's Mesa libraries for headless OpenGL (EGL, and OSMesa as the fallback), so cameras
#     render on a machine without a display or GPU (and python3-venv if missing);
#  2. a virtual environment .venv (reused when present) with the package; EXTRAS (e.g. "[dev]")
#     adds optional dependencies, EDITABLE=1 installs the checkout in place.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

packages=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libopengl0 libosmesa6)
python3 -c "import venv, ensurepip" 2>/dev/null || packages+=(python3-venv)
missing=()
if command -v dpkg >/dev/null 2>&1; then
  for pkg in "${packages[@]}"; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
  done
fi
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  if [ "$(id -u)" -eq 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  elif command -v sudo >/dev/null 2>&1; then
    sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  else
    echo "warning: cannot install ${missing[*]} (not root, no sudo): camera rendering will not work" >&2
  fi
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
if [ "${EDITABLE:-0}" = "1" ]; then
  .venv/bin/python -m pip install -q -e ".${EXTRAS:-}"
else
  .venv/bin/python -m pip install -q ".${EXTRAS:-}"
fi
