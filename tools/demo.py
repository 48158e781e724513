"""Headless demo: Rigify human metarig in a fresh scene, the paper's Fig. 8 push baked onto it.

Fig. 8 (300 N, 0.1 s, no step) is the default; ``--duration 0.4`` gives the Fig. 7 push, which the
metarig answers by stepping (the add-on's step timing is ``auto``).

Writes ``out/demo.blend`` (bake + push arrow + CoM/ZMP trails), ``out/demo_motion.npz`` and the
pictures ``out/demo.png`` (the solver's stick-figure strip and CoM/ZMP plot, from
``solver.plot``) and ``out/demo_rig.png`` (the baked rig itself, its keyed bones read back
from Blender at the same times).

    .venv/bin/python tools/demo.py [--force 300] [--duration 0.1] [--out out]
"""

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def rig_segments(
    scene: Any, rig: Any, result: Any, frames: np.ndarray
) -> tuple[list[str], np.ndarray]:
    """``(bones, segments)``: the bones the bake ``result`` keyed on ``rig`` and the bones
    connected on from them (a metarig's head and toes; not the face, palms and fingers, which
    hang loose), the root first, and (F, B, 2, 3) their heads and tails (m, the solver's world)
    at the solver's frames ``frames``, the scene evaluated there (between its frames where need
    be)."""
    import bpy

    from stepbalance_addon.keys import keyed_paths

    paths = keyed_paths(result.action)
    keyed = [b for b in rig.pose.bones
             if any(p.startswith(f'pose.bones["{b.name}"]') for p in paths)]  # fmt: skip
    bones = [b.name for b in keyed]
    todo = list(keyed)
    while todo:
        for child in todo.pop().children:
            if child.bone.use_connect and child.name not in bones:
                bones.append(child.name)
                todo.append(child)
    bones.sort(key=lambda name: rig.pose.bones[name].parent is not None)  # the root first
    to_solver = np.linalg.inv(result.solver_to_world)
    out = []
    for k in frames:
        f = result.frame_start + float(result.motion.time[k]) * result.fps
        scene.frame_set(int(f), subframe=f - int(f))
        ev = rig.evaluated_get(bpy.context.evaluated_depsgraph_get())
        M = np.array(ev.matrix_world)
        ends = np.array([[ev.pose.bones[b].head, ev.pose.bones[b].tail] for b in bones])
        world = ends @ M[:3, :3].T + M[:3, 3]  # from armature space
        out.append(world @ to_solver[:3, :3].T + to_solver[:3, 3])
    return bones, np.array(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", type=float, default=300.0, help="push (N), Figs. 7-9: 300")
    ap.add_argument(
        "--duration", type=float, default=0.1, help="push duration (s): Fig. 8 0.1, Fig. 7 0.4"
    )
    ap.add_argument("--mass", type=float, default=70.0, help="body mass (kg)")
    ap.add_argument("--out", type=Path, default=ROOT / "out")
    args = ap.parse_args()

    import importlib

    import bpy

    addon_utils = importlib.import_module("addon_utils")  # on sys.path once bpy is imported
    import stepbalance_addon
    from stepbalance_addon.bake import bake_armature
    from stepbalance_addon.settings import BakeSettings

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("rigify", default_set=True)
    stepbalance_addon.register()
    scene = bpy.context.scene
    scene.render.fps = 30
    bpy.ops.object.armature_human_metarig_add()
    rig = bpy.context.object
    s = BakeSettings(force_n=args.force, duration_s=args.duration, mass_kg=args.mass,
                     start_frame=1, total_s=3.0)  # fmt: skip
    res = bake_armature(scene, rig, s)
    scene.frame_start, scene.frame_end = res.frame_start, max(res.frame_end, res.frame_start + 1)
    args.out.mkdir(parents=True, exist_ok=True)
    blend = args.out / "demo.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend.resolve()))
    res.motion.save(args.out / "demo_motion.npz")
    pictures = []
    try:
        from solver.plot import plot_motion

        png = args.out / "demo.png"
        plot_motion(res.motion, png)
        pictures.append(str(png))
        from solver.plot import plot_strip, push_axis, push_mask, strip_frames

        m = res.motion
        frames = strip_frames(m)
        png = args.out / "demo_rig.png"
        plot_strip(rig_segments(scene, rig, res, frames)[1], m.time[frames], png, push_axis(m),
                   push_mask(m)[frames],
                   f"the baked rig ({rig.name}), {res.outcome}")  # fmt: skip
        pictures.append(str(png))
    except ImportError as err:  # solver.plot not there yet
        print(f"demo: no pictures ({err})")
    t = res.timings
    print(json.dumps({
        "outcome": res.outcome, "min_zmp_margin_m": res.summary.get("min_zmp_margin_m"),
        "frames": [res.frame_start, res.frame_end], "blend": str(blend), "pictures": pictures,
        "solver_s": round(t["solver"], 3), "keys_ms": round(1000 * t["keys"], 1),
        "reason": res.summary.get("reason"),
    }))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
