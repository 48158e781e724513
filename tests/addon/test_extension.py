"""The extension validates, builds, installs from its zip headless, enables, and bakes.

The installed add-on runs in a fresh interpreter whose ``sys.path`` holds only bpy and numpy
(and bpy's own requirements), so scipy, mujoco, daqp and threadpoolctl can only come from the
wheels bundled in the zip: this tests the zip, not the source tree.
"""

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SITE = Path(sysconfig.get_paths()["purelib"])
# bpy and what the bpy wheel itself requires; never scipy/mujoco/daqp/threadpoolctl.
BPY_CLOSURE = ("bpy", "numpy", "numpy.libs", "requests", "urllib3", "idna", "certifi",
               "charset_normalizer", "zstandard", "Cython", "cython.py")  # fmt: skip

INSTALL_AND_BAKE = r"""
import json, os, sys
sys.path[:] = [p for p in sys.path if "site-packages" not in p] + [os.environ["SB_MINISITE"]]
import bpy, addon_utils
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(
    filepath=os.environ["SB_ZIP"], repo="user_default", enable_on_install=True)
import importlib
mod = importlib.import_module("bl_ext.user_default.stepbalance")
addon_utils.enable("rigify", default_set=True)
bpy.ops.object.armature_human_metarig_add()
sb = bpy.context.scene.stepbalance
sb.force_n, sb.duration_s, sb.total_s, sb.delay_s = 150.0, 0.3, 0.5, 0.1
ret = bpy.ops.stepbalance.bake()
import mujoco, scipy, daqp, threadpoolctl
print("RESULT " + json.dumps({
    "ret": sorted(ret), "module": mod.__name__, "outcome": sb.result_outcome,
    "actions": [a.name for a in bpy.data.actions],
    "files": {m.__name__: m.__file__ for m in (mujoco, scipy, daqp, threadpoolctl)},
}))
"""


def _platform_zip(dist: Path) -> Path:
    tag = {"linux": "linux_x64", "win32": "windows_x64", "darwin": "macos_arm64"}[sys.platform]
    return dist / f"stepbalance-0.1.0-{tag}.zip"


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    dist = tmp_path_factory.mktemp("dist")
    cmd = [sys.executable, str(ROOT / "tools" / "build_extension.py"), "--output-dir", str(dist)]
    have = list((ROOT / "wheels").glob("mujoco_core-*.whl"))
    r = subprocess.run(cmd + (["--offline"] if have else []), capture_output=True, text=True)
    if r.returncode != 0 and not have and "pip" in r.stderr:
        pytest.skip(f"wheels could not be downloaded: {r.stderr.strip()[-300:]}")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Success parsing TOML" in r.stdout  # blender_ext.py validate
    return dist


def test_zips_built_per_platform_without_dev_files(built):
    import zipfile

    for tag in ("linux_x64", "windows_x64", "macos_arm64"):
        z = built / f"stepbalance-0.1.0-{tag}.zip"
        assert z.is_file(), f"missing {z.name}"
        names = zipfile.ZipFile(z).namelist()
        assert "__init__.py" in names and "blender_manifest.toml" in names
        assert "solver/simulate.py" in names and "stepbalance_addon/bake.py" in names
        assert "rigs/bonemap_mixamo.json" in names
        bad = [n for n in names if n.split("/")[0] in
               (".venv", "tests", "bench", "out", "dist", ".git", "tools", "experiments")]  # fmt: skip
        assert not bad, bad
        wheels = [n for n in names if n.endswith(".whl")]
        assert not any(n.startswith("wheels/numpy") for n in wheels)
        for dist in ("scipy", "mujoco-", "mujoco_core", "daqp", "threadpoolctl"):
            assert any(n.startswith(f"wheels/{dist}") for n in wheels), (tag, dist)


def test_installed_zip_enables_and_bakes(built, tmp_path):
    mini = tmp_path / "minisite"
    mini.mkdir()
    for name in BPY_CLOSURE:
        if (SITE / name).exists():
            (mini / name).symlink_to(SITE / name)
    user = tmp_path / "blender_user"
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(user), "SB_MINISITE": str(mini),
           "SB_ZIP": str(_platform_zip(built))}  # fmt: skip
    env.pop("PYTHONPATH", None)
    r = subprocess.run([sys.executable, "-I", "-c", INSTALL_AND_BAKE], env=env, cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, r.stdout[-3000:] + r.stderr[-3000:]
    out = json.loads(lines[-1][len("RESULT ") :])
    assert out["ret"] == ["FINISHED"]
    assert out["module"] == "bl_ext.user_default.stepbalance"
    assert out["outcome"]
    assert any(a.startswith("SB_metarig") for a in out["actions"])
    for mod, path in out["files"].items():
        assert str(user) in path, f"{mod} imported from {path}, not from the installed extension"
