"""Fixtures for the add-on tests: real Blender through the ``bpy`` module.

``BLENDER_USER_RESOURCES`` points at a temp dir before bpy is imported, so no test ever reads or
writes the developer's real Blender preferences or extensions.
"""

import os
import tempfile
from pathlib import Path

_USER = tempfile.mkdtemp(prefix="sb-blender-user-")
os.environ.setdefault("BLENDER_USER_RESOURCES", _USER)

import pytest  # noqa: E402

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

_registered = False


def register_addon() -> None:
    """Register the add-on from the source tree once per session (idempotent)."""
    global _registered
    if not _registered:
        import stepbalance_addon

        stepbalance_addon.register()
        _registered = True


def fresh_scene(fps: int = 30) -> None:
    """Empty factory scene (keeps the registered add-on's RNA), Rigify enabled."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("rigify", default_set=True)
    register_addon()
    bpy.context.scene.render.fps = fps
    bpy.context.scene.render.fps_base = 1.0


def add_metarig() -> "bpy.types.Object":
    bpy.ops.object.armature_human_metarig_add()
    return bpy.context.object


def evaluated_heads(obj, bones: list[str]) -> "list[tuple[float, float, float]]":
    """World-space heads of ``bones`` in Blender's own evaluation of the current frame."""
    import numpy as np

    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    M = np.array(ev.matrix_world)
    return [tuple((M @ np.append(np.array(ev.pose.bones[b].head), 1.0))[:3]) for b in bones]


@pytest.fixture
def scene():
    fresh_scene()
    return bpy.context.scene
