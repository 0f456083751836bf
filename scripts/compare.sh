#!/usr/bin/env bash
# The main job on a fresh machine: install (scripts/install.sh), then compare encoder and vision
# feedback on the pot carry (`visionsync compare`); arguments go to `visionsync compare`
# (default: --out results/compare --seeds 3 --pixel-noise 2 --allow-stopped; add --force to
# replace an earlier comparison).
# --seeds 3 --pixel-noise 2: every claim of the page checked on three seeds, the camera given pixel
# noise so that the seeds differ (a noise-free rendered camera gives the same numbers on every
# seed); each seed runs the 16 runs again (12 rendered): the rendered frames are the cost.
# --allow-stopped: the default comparison's stopped modes are its findings (each is a row with its
# cause), so the main job exits 0 with them; without it compare exits 3 when a run stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
EDITABLE=1 bash scripts/install.sh
if [ $# -eq 0 ]; then set -- --out results/compare --seeds 3 --pixel-noise 2 --allow-stopped; fi
exec .venv/bin/visionsync compare "$@"
