#!/usr/bin/env bash
# Main job: sets up .venv/ if needed, then bakes the paper's Fig. 7 push onto a Rigify metarig
# headless and writes out/demo.blend and pictures, plus the solver's own Fig. 8 run.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
bash tools/setup.sh
mkdir -p out
.venv/bin/python -m solver simulate --force 300 --duration 0.1 --out out/fig8.npz --plot out/fig8.png
.venv/bin/python tools/demo.py "$@"
