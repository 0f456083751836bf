#!/usr/bin/env bash
# Install what the tests need and run them:
#  1. scripts/install.sh: Debian's Mesa libraries for headless OpenGL and a virtual environment
#     .venv (reused when present) with the package, editable, and its dev extra;
#  2. for the full suite, Ray (the optional extra "cluster"), so that the test of a sweep on a
#     local Ray instance runs; where no Ray wheel installs (e.g. a Python Ray does not support yet)
#     it says so and those tests are skipped, naming why;
#  3. pytest (arguments are passed through, e.g. `bash scripts/test.sh -k dynamics`).
# `--fast` runs the everyday lane: the tests not marked `slow` (`-m "not slow"`; about a minute on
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
if [ ${#marker[@]} -eq 0 ] && ! .venv/bin/python -c "import ray" 2>/dev/null; then
  echo "installing Ray for the Ray backend's tests (the optional extra 'cluster')"
  .venv/bin/python -m pip install -q -e ".[dev,cluster]" \
    || echo "note: Ray could not be installed here; the tests of --backend ray are skipped" >&2
fi
.venv/bin/python -m pytest "$@"
