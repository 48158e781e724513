"""Build the StepBalance Blender extension zips under ``dist/``.

Steps: download the run-time wheels (never numpy: Blender ships it) for every supported platform
into ``wheels/``, write their file names into ``blender_manifest.toml``'s ``wheels`` list, then run
Blender's own extension tool (``blender_ext.py`` from the bpy wheel; it needs no Blender binary)
to ``validate`` the package and ``build --split-platforms`` it.

Usage::

    .venv/bin/python tools/build_extension.py            # download (cached), validate, build
    .venv/bin/python tools/build_extension.py --offline  # use wheels/ as it is
"""

import argparse
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WHEELS = ROOT / "wheels"
DIST = ROOT / "dist"
MANIFEST = ROOT / "blender_manifest.toml"

#: Run-time closure of ``import solver`` inside Blender. ``mujoco`` 4.x is split: the ``mujoco``
#: wheel is the import shim, ``mujoco-core`` holds the bindings; ``mujoco-studio``, glfw and
#: pyopengl are only imported lazily for viewers/rendering, which the add-on never uses.
REQUIREMENTS = ("scipy==1.17.1", "mujoco==4.0.1", "mujoco-core==4.0.1", "daqp==0.11.0",
                "threadpoolctl==3.8.0")  # fmt: skip

#: Blender platform -> pip ``--platform`` tags accepted for it.
PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": tuple(f"macosx_{v}_0_arm64" for v in (11, 12, 13, 14, 15)),
}


def blender_ext() -> Path:
    """Path of ``blender_ext.py`` inside the installed bpy wheel."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        sys.exit("bpy is not installed in this interpreter (run tools/setup.sh)")
    hits = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not hits:
        sys.exit("blender_ext.py not found in the bpy wheel")
    return hits[-1]


def download_wheels() -> None:
    """Fetch every requirement for every platform (pip skips files already in ``wheels/``)."""
    WHEELS.mkdir(exist_ok=True)
    for platform, tags in PLATFORMS.items():
        print(f"[build] wheels for {platform}", flush=True)
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:",
               "--no-deps", "--python-version", "3.11", "--implementation", "cp",
               "--dest", str(WHEELS)]  # fmt: skip
        for t in tags:
            cmd += ["--platform", t]
        subprocess.run([*cmd, *REQUIREMENTS], check=True)


def wheel_files() -> list[str]:
    """Wheel file names in ``wheels/`` that belong to a requirement (stale versions ignored)."""
    names = []
    for req in REQUIREMENTS:
        dist, version = req.split("==")
        prefix = f"{dist.replace('-', '_')}-{version}-"
        names += sorted(p.name for p in WHEELS.glob(f"{prefix}*.whl"))
    return names


def write_manifest_wheels(names: list[str]) -> None:
    """Replace the ``wheels = [...]`` list of the manifest with ``names``."""
    text = MANIFEST.read_text(encoding="utf-8")
    body = "".join(f'  "./wheels/{n}",\n' for n in names)
    new, n = re.subn(r"(?ms)^wheels = \[.*?^\]", f"wheels = [\n{body}]", text)
    if n != 1:
        sys.exit("blender_manifest.toml has no 'wheels = [ ... ]' block to update")
    MANIFEST.write_text(new, encoding="utf-8")


def check_platform_coverage(names: list[str]) -> None:
    """Every requirement must have a wheel for every platform, or the zip would not import."""
    markers = {"linux-x64": "linux", "windows-x64": "win_amd64", "macos-arm64": "macosx"}
    missing = []
    for req in REQUIREMENTS:
        dist = req.split("==")[0].replace("-", "_")
        mine = [n for n in names if n.startswith(dist + "-")]
        for plat, mark in markers.items():
            if not any(mark in n or n.endswith("-none-any.whl") for n in mine):
                missing.append(f"{req} ({plat})")
    if missing:
        sys.exit("missing wheels: " + ", ".join(missing))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offline", action="store_true", help="do not download; use wheels/")
    ap.add_argument("--output-dir", type=Path, default=DIST)
    args = ap.parse_args()
    if not args.offline:
        download_wheels()
    names = wheel_files()
    check_platform_coverage(names)
    write_manifest_wheels(names)
    tool = blender_ext()
    subprocess.run([sys.executable, str(tool), "validate", str(ROOT)], check=True)
    args.output_dir.mkdir(parents=True, exist_ok=True)
    subprocess.run(
        [sys.executable, str(tool), "build", "--split-platforms",
         "--source-dir", str(ROOT), "--output-dir", str(args.output_dir)],
        check=True,
    )  # fmt: skip
    for z in sorted(args.output_dir.glob("stepbalance-*.zip")):
        print(f"[build] {z.relative_to(ROOT) if z.is_relative_to(ROOT) else z} "
              f"{z.stat().st_size / 1e6:.1f} MB")  # fmt: skip


if __name__ == "__main__":
    main()
