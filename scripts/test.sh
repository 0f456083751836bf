#!/usr/bin/env bash
# Install what the tests need and run them:
#  1. scripts/install.sh: Debian's Mesa libraries for headless OpenGL and a virtual environment
#     .venv (reused when present) with the package, editable, and its dev extra;
#  2. pytest (arguments are passed through, e.g. `bash scripts/test.sh -k dynamics`).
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

EXTRAS="[dev]" EDITABLE=1 bash scripts/install.sh
.venv/bin/python -m pytest "$@"
