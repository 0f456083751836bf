#!/usr/bin/env bash
# The main job on a fresh machine: install (scripts/install.sh), then compare encoder and vision
# feedback on the pot carry (`visionsync compare`); arguments go to `visionsync compare`
# (default: --out results/compare; add --force to replace an earlier comparison).
set -euo pipefail
cd "$(dirname "$0")/.."
EDITABLE=1 bash scripts/install.sh
if [ $# -eq 0 ]; then set -- --out results/compare; fi
exec .venv/bin/visionsync compare "$@"
