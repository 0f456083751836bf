#!/usr/bin/env bash
# The main job on a fresh machine: install (scripts/install.sh), then compare encoder and vision
# feedback on the pot carry (`visionsync compare`); arguments go to `visionsync compare`
# (default: --out results/compare --allow-stopped; add --force to replace an earlier comparison).
# --allow-stopped: the default comparison's stopped modes are its findings (each is a row with its
# cause), so the main job exits 0 with them; without it compare exits 3 when a run stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
EDITABLE=1 bash scripts/install.sh
if [ $# -eq 0 ]; then set -- --out results/compare --allow-stopped; fi
exec .venv/bin/visionsync compare "$@"
