# Sourced by setup.sh and test_bpy45.sh: the pip install both venvs use.

# Exits with a message naming the free space when the disk under DIR has less than GIB GiB. A venv
# with bpy takes 1.5 GiB and pip holds the 0.4 GiB wheel beside it while it unpacks; on a full disk
# pip only says its download was interrupted, at the same byte count on every retry.
require_free_gib() {
  local dir=$1 gib=$2 free_kib
  free_kib="$(df -Pk "$dir" | awk 'NR == 2 { print $4 }')"
  if [ "$free_kib" -lt $((gib * 1024 * 1024)) ]; then
    echo "error: $((free_kib / 1024)) MiB free on the disk of $dir; installing needs $gib GiB" >&2
    exit 1
  fi
}

# pip_install VENV_PYTHON REQUIREMENT...: upgrades pip (for --resume-retries), then installs. The
# bpy wheels are 0.4 GiB: resume a dropped download instead of failing after pip's default 5 tries.
pip_install() {
  local py=$1
  shift
  require_free_gib "$(dirname "$py")" 3
  "$py" -m pip install --quiet --upgrade pip
  "$py" -m pip install --quiet --resume-retries 30 "$@"
}
