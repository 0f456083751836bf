#!/usr/bin/env bash
# Install what visionsync needs on a fresh machine (sourced by scripts/compare.sh and scripts/test.sh):
#  1. Debian's Mesa libraries for headless OpenGL (EGL, and OSMesa as the fallback), so cameras
#     render on a machine without a display or GPU (and CPython 3.11 with venv if missing), and a C
#     compiler with Python's headers for the compiled hot path (gcc, libc6-dev, python3.11-dev where
#     missing; without them the package installs without it, says so, and runs the Python loop);
#  2. a virtual environment .venv on CPython 3.11 (reused when present) holding exactly the locked
#     versions: LOCK=main (requirements/main.lock, the default) or LOCK=test (requirements/test.lock:
#     main plus the dev and cluster extras), installed with pip --require-hashes, packages in neither
#     lock removed; then the checkout itself (EDITABLE=1: in place) without dependencies or build
#     isolation, built by the locked setuptools.
# VISIONSYNC_UNLOCKED=1 installs the newest releases the ranges of pyproject.toml admit instead (into
# .venv-latest; scripts/test.sh --latest); EXTRAS (e.g. "[dev]") then picks the extras.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
LOCKED_PYTHON=3.11
if [ $# -gt 0 ]; then
  echo "install.sh: error: it takes no arguments (got '$*'); LOCK=main|test, EDITABLE=1 and" \
       "VISIONSYNC_UNLOCKED=1 choose what it installs" >&2
  exit 2
fi
case "${LOCK:-main}" in main|test) ;; *)
  echo "install.sh: error: LOCK=${LOCK} is no lock; LOCK is main (requirements/main.lock) or test" >&2; exit 2 ;;
esac

python_ok() { "$1" -c "import sys, venv, ensurepip; sys.exit(sys.version_info[:2] != (3, 11))" 2>/dev/null; }
PY=""
for cand in python3.11 python3; do
  if command -v "$cand" >/dev/null 2>&1 && python_ok "$cand"; then PY=$(command -v "$cand"); break; fi
done

packages=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libopengl0 libosmesa6)
[ -n "$PY" ] || packages+=(python3.11 python3.11-venv python3.11-dev)
# The compiled hot path (setup.py): a C compiler, the C library's headers and Python.h.
command -v cc >/dev/null 2>&1 || command -v gcc >/dev/null 2>&1 || packages+=(gcc libc6-dev)
if [ -n "$PY" ] && ! "$PY" -c "import os, sys, sysconfig
sys.exit(not os.path.isfile(os.path.join(sysconfig.get_paths()['include'], 'Python.h')))" 2>/dev/null; then
  packages+=(python3.11-dev)
fi
missing=()
if command -v dpkg >/dev/null 2>&1; then
  for pkg in "${packages[@]}"; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
  done
fi
# What each missing package is for, as the warning names it.
lost() {
  local what=()
  for pkg in "$@"; do
    case "$pkg" in
      gcc|libc6-dev|python3.11-dev) [[ " ${what[*]-} " == *" the compiled hot path"* ]] || what+=("the compiled hot path (runs use the Python loop)") ;;
      python3.11|python3.11-venv) ;;
      *) [[ " ${what[*]-} " == *"camera rendering"* ]] || what+=("camera rendering") ;;
    esac
  done
  local IFS=";"; echo "${what[*]}" | sed 's/;/ and /g'
}
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  if [ "$(id -u)" -eq 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  elif command -v sudo >/dev/null 2>&1; then
    sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  else
    echo "warning: cannot install ${missing[*]} (not root, no sudo): without them, no $(lost "${missing[@]}")" >&2
  fi
fi
# The compiled hot path is built by pip below, quietly (-q hides setup.py's own note): said here.
compiled_note() {
  "$1" -c "import visionsync.experiment._hotloop" >/dev/null 2>&1 && return 0
  local why="the C compiler or Python's headers are missing"
  if ! command -v cc >/dev/null 2>&1 && ! command -v gcc >/dev/null 2>&1; then why="no C compiler is installed: neither cc nor gcc"; fi
  echo "note: the compiled hot path was not built ($why): runs use the Python loop, the same results" \
       "about 10x slower (timing.hot_path = \"compiled\" is refused); install gcc, libc6-dev and" \
       "python3.11-dev (apt-get install gcc libc6-dev python3.11-dev) and run scripts/install.sh again" >&2
}
if [ -z "$PY" ] && command -v python3.11 >/dev/null 2>&1 && python_ok python3.11; then PY=$(command -v python3.11); fi

if [ "${VISIONSYNC_UNLOCKED:-0}" = "1" ]; then
  # The newest releases the ranges admit: for finding upstream changes on purpose (test.sh --latest).
  VENV=.venv-latest
  [ -x "$VENV/bin/python" ] || "${PY:-python3}" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q --upgrade --upgrade-strategy eager -e ".${EXTRAS:-}"
  compiled_note "$VENV/bin/python"
  exit 0
fi

if [ -z "$PY" ]; then
  echo "install.sh: error: the lock (requirements/*.lock) is for CPython $LOCKED_PYTHON, and no python$LOCKED_PYTHON with venv is" \
       "installed here (python3 is $(python3 -V 2>&1)); install it (Debian: apt-get install python3.11" \
       "python3.11-venv), or run with VISIONSYNC_UNLOCKED=1 for the newest releases instead" >&2
  exit 2
fi
LOCK_FILE="requirements/${LOCK:-main}.lock"
[ -f "$LOCK_FILE" ] || { echo "install.sh: error: no lock file $LOCK_FILE (LOCK is main or test)" >&2; exit 2; }
if [ -x .venv/bin/python ] && ! python_ok .venv/bin/python; then
  echo "note: .venv is not CPython $LOCKED_PYTHON; making it anew"
  rm -rf .venv
fi
[ -x .venv/bin/python ] || "$PY" -m venv .venv
# pip reads the hashes of every file; --no-deps: the lock is the whole environment already.
.venv/bin/python -m pip install -q --disable-pip-version-check --require-hashes --no-deps -r "$LOCK_FILE"
.venv/bin/python scripts/lock_sync.py "$LOCK_FILE" requirements/main.lock requirements/test.lock
if [ "${EDITABLE:-0}" = "1" ]; then
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
else
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation .
fi
compiled_note .venv/bin/python
