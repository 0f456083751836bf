#!/usr/bin/env bash
# Install what the tests need and run them:
#  1. Debian's Mesa libraries for headless OpenGL (EGL, and OSMesa as the fallback), so the
#     render tests run on a machine without a display or GPU (and python3-venv if missing);
#  2. a virtual environment .venv (reused when present) with the package and its dev extra;
#  3. pytest (arguments are passed through, e.g. `bash scripts/test.sh -k dynamics`).
# `--fast` runs the everyday lane: the tests not marked `slow` (`-m "not slow"`; under a minute on
# two cores). Without it, the full suite (what .ci/run calls).
set -euo pipefail
cd "$(dirname "$0")/.."

marker=()
args=()
for arg in "$@"; do
  if [ "$arg" = "--fast" ]; then marker=(-m "not slow"); else args+=("$arg"); fi
done
set -- ${marker[@]+"${marker[@]}"} ${args[@]+"${args[@]}"}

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
    echo "warning: cannot install ${missing[*]} (not root, no sudo): render tests will be skipped" >&2
  fi
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev]'
.venv/bin/python -m pytest "$@"
