#!/usr/bin/env bash
# Creates .venv/ at the repo root with the pinned dependencies of pyproject.toml (idempotent).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
# shellcheck source=tools/pip_lib.sh
source tools/pip_lib.sh
py="${PYTHON:-python3.11}"
command -v "$py" >/dev/null || py=python3
if [ ! -x .venv/bin/python ]; then
  "$py" -m venv .venv
fi
stamp=.venv/.stepbalance-deps
want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  deps="$(.venv/bin/python - <<'PY'
import tomllib
p = tomllib.load(open("pyproject.toml", "rb"))["project"]
print(" ".join(p["dependencies"] + p["optional-dependencies"]["dev"]))
PY
)"
  # shellcheck disable=SC2086
  pip_install .venv/bin/python $deps
  echo "$want" > "$stamp"
fi
