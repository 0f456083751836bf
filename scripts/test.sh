#!/usr/bin/env bash
# Install what the tests need and run them:
#  1. scripts/install.sh with LOCK=test: Debian's Mesa libraries for headless OpenGL and a virtual
#     environment .venv with exactly requirements/test.lock (the package's dependencies, its dev
#     extra and Ray for the test of --backend ray), then the checkout, editable;
#  2. for the full suite, Debian's chromium (headless: tests/test_report_browser.py renders
#     report.html at 1024 and 1400 px) with apt-get, as install.sh installs the Mesa packages;
#     where it cannot be installed that test is skipped with the reason;
#  3. pytest (arguments are passed through, e.g. `bash scripts/test.sh -k dynamics`).
# `--fast` runs the everyday lane: the tests not marked `slow` (`-m "not slow"`; about a minute on
# two cores). Without it, the full suite (what .ci/run calls).
# `--latest` runs the fast lane against the newest releases that pyproject.toml's ranges admit, in
# .venv-latest, so that an upstream change is found on purpose (the lock is not touched).
set -euo pipefail
cd "$(dirname "$0")/.."

# In parallel: pytest-xdist, one worker process per core (`-n auto`: 2 on CI's two cores);
# PYTEST_XDIST_AUTO_NUM_WORKERS=N sets the count, and a `-n` of your own wins (`-n 0`: serial).
workers=(-n auto)
marker=()
args=()
latest=0
for arg in "$@"; do
  case "$arg" in
    --fast) marker=(-m "not slow") ;;
    --latest) latest=1; marker=(-m "not slow") ;;
    *) args+=("$arg") ;;
  esac
done
set -- "${workers[@]}" ${marker[@]+"${marker[@]}"} ${args[@]+"${args[@]}"}

if [ "$latest" = "1" ]; then
  # For the whole lane, pytest included: the lock test skips with its reason (the environment is
  # the newest releases on purpose, not the lock).
  export VISIONSYNC_UNLOCKED=1
  EXTRAS="[dev]" bash scripts/install.sh
  .venv-latest/bin/python -m pip list --format=freeze 2>/dev/null \
    | grep -iE '^(mujoco|numpy|scipy|opencv-python-headless|filterpy|matplotlib)==' | paste -sd' ' \
    | sed 's/^/newest releases: /'
  exec .venv-latest/bin/python -m pytest "$@"
fi
LOCK=test EDITABLE=1 bash scripts/install.sh
if [ ${#marker[@]} -eq 0 ] && ! command -v chromium >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  echo "installing Debian's chromium (the browser test of report.html)"
  if [ "$(id -u)" -eq 0 ]; then
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; } \
      || echo "warning: chromium could not be installed; the browser test is skipped" >&2
  elif command -v sudo >/dev/null 2>&1; then
    { sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; } \
      || echo "warning: chromium could not be installed; the browser test is skipped" >&2
  else
    echo "warning: cannot install chromium (not root, no sudo): the browser test is skipped" >&2
  fi
fi
exec .venv/bin/python -m pytest "$@"
