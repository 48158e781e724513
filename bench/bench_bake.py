"""End-to-end bake time inside Blender (bpy module; Blender start-up excluded).

3 s of the paper's Fig. 7 push (300 N, 0.4 s forward at the pelvis, stepping with the default
``auto`` timing) onto the Rigify human metarig at 30 fps, split into measuring, solver and
keyframe-writing time, and a balanced push (150 N, 0.3 s) of the same 3 s / 91 frames.
Inside Blender the solver runs its numpy path (numba is not bundled): ``STEPBALANCE_NUMBA=0``
times that. Targets: total < 1 s, keyframe writing < 50 ms.

    .venv/bin/python bench/bench_bake.py [--repeat 3]
"""

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import importlib

    import bpy

    addon_utils = importlib.import_module("addon_utils")  # on sys.path once bpy is imported
    import stepbalance_addon
    from stepbalance_addon.bake import bake_armature
    from stepbalance_addon.settings import BakeSettings

    cases = {"fig7 300N 0.4s": (300.0, 0.4), "balanced 150N 0.3s": (150.0, 0.3)}
    print(f"{'case':20s} {'frames':>6s} {'keys':>6s} {'measure':>8s} {'solver':>8s} "
          f"{'keys ms':>8s} {'total':>7s}  outcome")  # fmt: skip
    registered = False
    for label, (force, dur) in cases.items():
        rows = []
        for _ in range(args.repeat):
            bpy.ops.wm.read_factory_settings(use_empty=True)
            addon_utils.enable("rigify", default_set=True)
            if not registered:
                stepbalance_addon.register()
                registered = True
            bpy.context.scene.render.fps = 30
            bpy.ops.object.armature_human_metarig_add()
            s = BakeSettings(force_n=force, duration_s=dur, total_s=3.0, start_frame=1,
                             mass_kg=70.0)  # fmt: skip
            res = bake_armature(bpy.context.scene, bpy.context.object, s)
            rows.append(res)
        med = {k: statistics.median(r.timings[k] for r in rows) for k in rows[0].timings}
        r = rows[0]
        print(f"{label:20s} {r.frame_end - r.frame_start + 1:6d} {r.keys:6d} "
              f"{med['measure']:7.3f}s {med['solver']:7.3f}s {1000 * med['keys']:8.1f} "
              f"{med['total']:6.3f}s  {r.outcome}")  # fmt: skip


if __name__ == "__main__":
    main()
