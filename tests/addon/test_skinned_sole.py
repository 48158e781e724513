"""The soles measured from a mesh skinned to the feet, where the bones say too little."""

import numpy as np
import pytest
from conftest import add_metarig, bpy, fresh_scene

from stepbalance_addon import bonemap as bm
from stepbalance_addon import rig
from stepbalance_addon.sole import measure_sole

HEEL_Y, TOE_Y, HALF_WIDTH, X_L = 0.07, -0.17, 0.05, 0.098  # metres, Blender world (faces -Y)


def add_feet_mesh(arm, group: str = "foot.{}") -> "bpy.types.Object":
    """A vertices-only mesh of two foot blocks (a 5 x 5 grid on the ground and one 8 cm up,
    per foot) under the metarig's feet, weighted fully to ``foot.L`` / ``foot.R`` and deformed
    by the metarig: the heel 5.4 cm behind the ankle, where the metarig's heel bone is 3.0.
    ``group``: the vertex groups' names, ``{}`` the side (a generated Rigify rig's skin is
    weighted to ``DEF-foot.L``)."""
    me = bpy.data.meshes.new("feet")
    verts, side = [], []
    for s, x0 in (("L", X_L), ("R", -X_L)):
        for z in (0.0, 0.08):
            for x in np.linspace(x0 - HALF_WIDTH, x0 + HALF_WIDTH, 5):
                for y in np.linspace(TOE_Y, HEEL_Y, 5):
                    verts.append((float(x), float(y), z))
                    side.append(s)
    me.from_pydata(verts, [], [])
    ob = bpy.data.objects.new("feet", me)
    bpy.context.scene.collection.objects.link(ob)
    for s in "LR":
        vg = ob.vertex_groups.new(name=group.format(s))
        vg.add([i for i, si in enumerate(side) if si == s], 1.0, "REPLACE")
    md = ob.modifiers.new("Armature", "ARMATURE")
    md.object = arm
    return ob


def test_a_skinned_foot_gives_the_sole():
    """With the mesh, the heel is where the mesh's sole ends (5.4 cm behind the ankle), the toe
    where it begins, the foot as wide as the mesh; without it (or ``skin=False``) the bones'
    measure (the heel bone 3.0 cm behind). Nothing in the scene changes."""
    fresh_scene()
    arm = add_metarig()
    m = rig.bonemap_for(arm)
    bones_only = rig.measure(arm, m, 70.0, list(bm.BODIES))
    assert bones_only.sole_source == "bones"
    add_feet_mesh(arm)
    before = [tuple(v.co) for v in bpy.data.objects["feet"].data.vertices]
    skinned = rig.measure(arm, m, 70.0, list(bm.BODIES))
    assert skinned.sole_source == "feet"
    assert rig.measure(arm, m, 70.0, list(bm.BODIES), skin=False).sole_source == "bones"
    ankle_y = arm.data.bones["foot.L"].head_local[1]
    for s in "lr":
        b, k = bones_only.skeleton.landmarks, skinned.skeleton.landmarks
        assert b[f"ankle_{s}"][0] - b[f"heel_{s}"][0] == pytest.approx(0.030, abs=1e-3)
        assert k[f"ankle_{s}"][0] - k[f"heel_{s}"][0] == pytest.approx(HEEL_Y - ankle_y, abs=1e-6)
        assert k[f"toe_{s}"][0] - k[f"ankle_{s}"][0] == pytest.approx(ankle_y - TOE_Y, abs=1e-6)
        assert abs(k[f"heel_{s}"][1]) == pytest.approx(X_L, abs=1e-6)
    assert skinned.skeleton.foot_width_m == pytest.approx(2 * HALF_WIDTH, abs=1e-6)
    assert [tuple(v.co) for v in bpy.data.objects["feet"].data.vertices] == before
    # Turned and moved with its skin (the mesh parented to the rig): the same sole.
    feet = bpy.data.objects["feet"]
    feet.parent = arm
    arm.rotation_euler = (0.0, 0.0, 1.1)
    arm.location = (0.4, -2.0, 0.0)
    bpy.context.view_layer.update()
    turned = rig.measure(arm, m, 70.0, list(bm.BODIES)).skeleton
    for name in ("heel_l", "toe_r", "ankle_l"):
        assert np.allclose(turned.landmarks[name], skinned.skeleton.landmarks[name], atol=1e-6)
    assert turned.foot_width_m == pytest.approx(skinned.skeleton.foot_width_m, abs=1e-6)


def test_a_vertex_in_two_of_a_foots_groups_counts_once():
    """Six sole vertices per foot (fewer than ``MIN_SOLE_POINTS``), each weighted fully to both
    ``foot.L`` and ``toe.L`` (weights need not sum to 1): still six, so the bones' measure
    stands. Counted once per group they were twelve, and the mesh gave the sole."""
    fresh_scene()
    arm = add_metarig()
    m = rig.bonemap_for(arm)
    me = bpy.data.meshes.new("feet")
    verts, side = [], []
    for s, x0 in (("L", X_L), ("R", -X_L)):
        for x in (x0 - HALF_WIDTH, x0 + HALF_WIDTH):
            for y in (TOE_Y, 0.5 * (TOE_Y + HEEL_Y), HEEL_Y):
                verts.append((x, y, 0.0))
                side.append(s)
    me.from_pydata(verts, [], [])
    ob = bpy.data.objects.new("feet", me)
    bpy.context.scene.collection.objects.link(ob)
    for s in "LR":
        for bone in (f"foot.{s}", f"toe.{s}"):
            vg = ob.vertex_groups.new(name=bone)
            vg.add([i for i, si in enumerate(side) if si == s], 1.0, "REPLACE")
    ob.modifiers.new("Armature", "ARMATURE").object = arm
    assert rig.measure(arm, m, 70.0, list(bm.BODIES)).sole_source == "bones"


def test_a_sole_that_does_not_fit_the_ankle_is_not_used():
    """Too few vertices, a sole entirely in front of the ankle, or one too narrow: the
    bones' measure stands (None)."""
    ankle = np.array([0.0, 0.1, 0.08])
    grid = np.array([[x, y, 0.0] for x in np.linspace(-0.05, 0.2, 4)
                     for y in np.linspace(0.06, 0.14, 3)])  # fmt: skip
    assert measure_sole(grid, ankle) == pytest.approx((-0.05, 0.2, 0.1, 0.08))
    assert measure_sole(grid[:5], ankle) is None
    assert measure_sole(grid + np.array([0.1, 0.0, 0.0]), ankle) is None  # heel ahead of the ankle
    assert measure_sole(grid * np.array([1.0, 0.2, 1.0]), ankle) is None  # 1.6 cm wide


def test_the_skinned_heel_catches_a_backward_push_the_heel_bone_does_not():
    """Backward 400 N x 0.2 s on the metarig (70 kg): measured from its heel bone (3.0 cm behind
    the ankle, the sole 7.2 cm wide) it runs back the eight steps allowed (and falls, before the
    arms were kept out of the body); with the feet mesh (5.4 cm, 10 cm) it stands after four."""
    from stepbalance_addon.bake import bake_armature
    from stepbalance_addon.settings import BakeSettings

    outcomes = {}
    for skin in (False, True):
        fresh_scene(fps=30)
        arm = add_metarig()
        if skin:
            add_feet_mesh(arm)
        s = BakeSettings(force_n=400.0, duration_s=0.2, direction_deg=180.0, total_s=5.0,
                         start_frame=1, mass_kg=70.0, trails=False, arrow=False)  # fmt: skip
        res = bake_armature(bpy.context.scene, arm, s)
        assert res.sole_source == ("feet" if skin else "bones")
        outcomes[skin] = (res.outcome, res.summary["steps"])
    assert outcomes[False][1] == 8  # the most StepConfig.max_steps allows
    assert outcomes[True][0] == "stepped" and outcomes[True][1] <= 5


def test_a_generated_rigify_rig_reads_the_sole_from_its_deform_foot():
    """A generated Rigify rig is baked onto its FK controls (``foot_fk.L``), but its skin is
    weighted to the deform bones (``DEF-foot.L``) at the same joint: the sole comes from the
    mesh all the same."""
    fresh_scene()
    add_metarig()
    bpy.ops.pose.rigify_generate()
    arm = bpy.context.object
    m = rig.bonemap_for(arm)
    assert m["bodies"]["foot_l"] == "foot_fk.L"
    add_feet_mesh(arm, "DEF-foot.{}")
    model = rig.measure(arm, m, 70.0, list(bm.BODIES))
    assert model.sole_source == "feet"
    lm = model.skeleton.landmarks
    assert lm["ankle_l"][0] - lm["heel_l"][0] > 0.05
    assert model.skeleton.foot_width_m == pytest.approx(2 * HALF_WIDTH, abs=1e-6)
