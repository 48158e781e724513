#!/usr/bin/env bash
# Runs the add-on tests on Blender 4.5 LTS too: a second venv (.venv-bpy45/) with bpy 4.5.15 and
# the solver's pinned runtime packages (idempotent).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
# shellcheck source=tools/pip_lib.sh
source tools/pip_lib.sh
py="${PYTHON:-python3.11}"
command -v "$py" >/dev/null || py=python3
venv=.venv-bpy45
if [ ! -x "$venv/bin/python" ]; then
  "$py" -m venv "$venv"
fi
stamp="$venv/.stepbalance-deps"
want="$(sha256sum pyproject.toml "$0" | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  deps="$("$venv/bin/python" - <<'PY'
import tomllib
p = tomllib.load(open("pyproject.toml", "rb"))["project"]
dev = [d for d in p["optional-dependencies"]["dev"] if d.startswith("pytest")]
print(" ".join(p["dependencies"] + dev + ["bpy==4.5.15"]))
PY
)"
  # shellcheck disable=SC2086
  pip_install "$venv/bin/python" $deps
  echo "$want" > "$stamp"
fi
# bpy 4.5 can segfault while tearing the interpreter down, after pytest has finished: judge the run
# by pytest's own report in that case.
report="$venv/junit.xml"
rm -f "$report"
set +e
"$venv/bin/python" -m pytest tests/addon -p no:cacheprovider --junitxml="$report" "$@"
rc=$?
set -e
if [ "$rc" -eq 139 ] && grep -q ' errors="0" failures="0"' "$report" 2>/dev/null; then
  echo "bpy 4.5 crashed at interpreter exit after all tests passed; counting the run as passed"
  rc=0
fi
exit "$rc"
