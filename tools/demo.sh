#!/usr/bin/env bash
# Main job: sets up .venv/ if needed, runs the solver on the paper's Fig. 8 push (out/fig8.*), then
# bakes a push onto a Rigify metarig headless (Fig. 8 by default, --duration 0.4 for Fig. 7) and
# writes out/demo.blend and pictures.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
bash tools/setup.sh
mkdir -p out
.venv/bin/python -m solver simulate --force 300 --duration 0.1 --out out/fig8.npz --plot out/fig8.png
.venv/bin/python tools/demo.py "$@"
