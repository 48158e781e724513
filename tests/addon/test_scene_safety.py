"""Bad input is refused with a message and changes nothing; the animator's work survives; undo."""

import math
import re

import numpy as np
import pytest
from conftest import add_metarig, bpy, evaluated_heads

SHORT = {"force_n": 150.0, "duration_s": 0.3, "total_s": 1.0, "delay_s": 0.1}


def configure(scene, **kw) -> None:
    sb = scene.stepbalance
    for k, v in {**SHORT, "start_frame": 10, **kw}.items():
        setattr(sb, k, v)


def snapshot() -> tuple:
    markers = bpy.context.scene.timeline_markers
    return (sorted(a.name for a in bpy.data.actions), sorted(o.name for o in bpy.data.objects),
            sorted((mk.name, mk.frame) for mk in markers))  # fmt: skip


def test_armature_without_feet_names_the_bone(scene):
    obj = add_metarig()
    bpy.ops.object.mode_set(mode="EDIT")
    obj.data.edit_bones.remove(obj.data.edit_bones["foot.L"])
    bpy.ops.object.mode_set(mode="OBJECT")
    configure(scene, preset="RIGIFY_METARIG")
    before = snapshot()
    with pytest.raises(RuntimeError, match=r"foot\.L"):
        bpy.ops.stepbalance.bake()
    assert snapshot() == before
    assert obj.animation_data is None


def test_auto_detect_without_feet_is_refused(scene):
    obj = add_metarig()
    bpy.ops.object.mode_set(mode="EDIT")
    for name in ("foot.L", "toe.L", "heel.02.L"):
        obj.data.edit_bones.remove(obj.data.edit_bones[name])
    bpy.ops.object.mode_set(mode="OBJECT")
    configure(scene)
    before = snapshot()
    with pytest.raises(RuntimeError, match=r"foot"):
        bpy.ops.stepbalance.bake()
    assert snapshot() == before


def test_mesh_selected_is_a_clear_error(scene):
    bpy.ops.mesh.primitive_cube_add()
    configure(scene)
    before = snapshot()
    with pytest.raises(RuntimeError, match=r"'Cube' is a mesh"):
        bpy.ops.stepbalance.bake()
    assert snapshot() == before


@pytest.mark.parametrize("force", [0.0, math.nan, math.inf])
def test_zero_or_nan_force_refused(scene, force):
    add_metarig()
    configure(scene)
    scene.stepbalance.force_n = force
    before = snapshot()
    with pytest.raises(RuntimeError, match=r"force_n must be a finite number > 0"):
        bpy.ops.stepbalance.bake()
    assert snapshot() == before


def _animate(obj) -> dict[str, list]:
    """Give the metarig an animator's action; returns data path -> key coordinates."""
    for f, ang in ((1, 0.0), (8, 0.4), (20, -0.3), (40, 0.2)):
        pb = obj.pose.bones["upper_arm.L"]
        pb.rotation_quaternion = (math.cos(ang / 2), math.sin(ang / 2), 0.0, 0.0)
        pb.keyframe_insert("rotation_quaternion", frame=f)
        fb = obj.pose.bones["f_index.01.L"]
        fb.rotation_quaternion = (math.cos(ang), 0.0, math.sin(ang), 0.0)
        fb.keyframe_insert("rotation_quaternion", frame=f)
    act = obj.animation_data.action
    return {f"{fc.data_path}[{fc.array_index}]": [tuple(k.co) for k in fc.keyframe_points]
            for fc in _fcurves(act)}  # fmt: skip


def _fcurves(act):
    return [fc for layer in act.layers for st in layer.strips for cb in st.channelbags
            for fc in cb.fcurves]  # fmt: skip


def test_animators_action_survives_and_plays_before_the_push(scene):
    obj = add_metarig()
    keys_before = _animate(obj)
    act_name = obj.animation_data.action.name
    scene.frame_set(5)
    pose_before = evaluated_heads(obj, ["forearm.L", "f_index.02.L"])
    configure(scene, start_frame=10)
    assert bpy.ops.stepbalance.bake() == {"FINISHED"}
    old = bpy.data.actions[act_name]
    keys_after = {f"{fc.data_path}[{fc.array_index}]": [tuple(k.co) for k in fc.keyframe_points]
                  for fc in _fcurves(old)}  # fmt: skip
    assert keys_after == keys_before
    tracks = {t.name: t for t in obj.animation_data.nla_tracks}
    assert any(s.action == old for t in tracks.values() for s in t.strips)
    # Before the push frame the animator's animation plays unchanged...
    scene.frame_set(5)
    assert np.allclose(evaluated_heads(obj, ["forearm.L", "f_index.02.L"]), pose_before, atol=1e-5)
    # ...and the unmapped finger keeps its animation during the bake (it is a leaf bone).
    fb = obj.pose.bones["f_index.01.L"]
    scene.frame_set(20)
    assert fb.rotation_quaternion[2] == pytest.approx(math.sin(-0.3), abs=1e-4)
    assert re.fullmatch(r"(balanced|stepped 1|(needs step|fell) at frame \d+)(, undecided)?",
                        scene.stepbalance.result_outcome)  # fmt: skip


def test_one_undo_step_restores_the_scene(scene):
    """One undo step restores the scene.

    In background mode operators called from Python do not push undo steps themselves (the
    window manager does that after an interactive run), so this test pushes the step the UI would
    push after the operator (``bl_options`` has ``UNDO``) and undoes it with ``ed.undo``.
    """
    obj = add_metarig()
    _animate(obj)
    configure(scene)
    bpy.ops.ed.undo_push(message="before bake")
    before = snapshot()
    act_name = obj.animation_data.action.name
    assert bpy.ops.stepbalance.bake() == {"FINISHED"}
    assert snapshot() != before
    assert "UNDO" in bpy.types.STEPBALANCE_OT_bake.bl_options
    bpy.ops.ed.undo_push(message="StepBalance bake")
    bpy.ops.ed.undo()
    assert snapshot() == before
    obj = bpy.data.objects["metarig"]
    assert obj.animation_data.action.name == act_name
    assert len(obj.animation_data.nla_tracks) == 0


def test_paper_subject_sets_ratio_and_stiffness_and_undoes(scene):
    """The panel's Paper Subject menu sets both stepping parameters of the subject chosen; one
    undo step puts back the animator's own values."""
    sb = scene.stepbalance
    sb.alpha_ratio, sb.leg_stiffness = 1.25, 20e3
    bpy.ops.ed.undo_push(message="before preset")
    assert bpy.ops.stepbalance.subject_preset(subject="3") == {"FINISHED"}
    sb = bpy.context.scene.stepbalance
    assert math.isclose(sb.alpha_ratio, 1.30, rel_tol=1e-6)
    assert math.isclose(sb.leg_stiffness, 12.7e3, rel_tol=1e-6)
    bpy.ops.ed.undo_push(message="Paper Subject")
    bpy.ops.ed.undo()
    sb = bpy.context.scene.stepbalance
    assert math.isclose(sb.alpha_ratio, 1.25, rel_tol=1e-6) and sb.leg_stiffness == 20e3
    with pytest.raises(TypeError, match='enum "5" not found'):
        bpy.ops.stepbalance.subject_preset(subject="5")


def test_step_markers_mark_each_step_and_replace_only_their_own(scene):
    """A stepping bake puts a timeline marker on each step's lift-off and contact, at the scene
    frames of the solver's; a re-bake replaces them (no duplicates; without markers it only
    removes them), the animator's own marker stays, and one undo step removes the bake's markers
    with the rest of it."""
    from stepbalance_addon.bake import bake_armature
    from stepbalance_addon.ui import settings_from_props

    obj = add_metarig()
    scene.timeline_markers.new("Beat", frame=3)
    configure(scene, force_n=300.0, duration_s=0.1, total_s=1.5, step_timing="immediate")
    fps = scene.render.fps / scene.render.fps_base
    for _ in range(2):
        res = bake_armature(scene, obj, settings_from_props(scene.stepbalance, obj))
        assert res.outcome == "stepped" and res.summary["steps"] >= 1
        want = {("Beat", 3)}
        for i, c in enumerate(res.summary["contacts"], 1):
            side = c["swing"].upper()
            for what, k in (("lift-off", c["lift_frame"]), ("contact", c["frame"])):
                want.add((f"SB metarig: step {i} {what} ({side})", 10 + round(k * 0.01 * fps)))
        assert {(mk.name, mk.frame) for mk in scene.timeline_markers} == want
        assert len(scene.timeline_markers) == len(want)
    # Baked again without markers, the superseded bake's markers go all the same.
    s = settings_from_props(scene.stepbalance, obj)
    s.markers = False
    assert bake_armature(scene, obj, s).markers == []
    assert [mk.name for mk in scene.timeline_markers] == ["Beat"]
    bpy.ops.ed.undo_push(message="before bake")
    before = snapshot()
    assert bpy.ops.stepbalance.bake() == {"FINISHED"}
    assert len(bpy.context.scene.timeline_markers) == len(want)
    bpy.ops.ed.undo_push(message="StepBalance bake")
    bpy.ops.ed.undo()
    assert snapshot() == before
    assert [mk.name for mk in bpy.context.scene.timeline_markers] == ["Beat"]


def test_needs_step_marker_where_the_feet_planted_bake_ends(scene):
    """Feet kept planted (timing off) against a push that needs a step: one marker, at the scene
    frame of the solver's needs_step_frame, the last baked frame."""
    from stepbalance_addon.bake import bake_armature
    from stepbalance_addon.ui import settings_from_props

    obj = add_metarig()
    configure(scene, force_n=300.0, duration_s=0.4, total_s=2.0, step_timing="off")
    res = bake_armature(scene, obj, settings_from_props(scene.stepbalance, obj))
    assert res.outcome == "needs_step"
    fps = scene.render.fps / scene.render.fps_base
    frame = 10 + round(res.summary["needs_step_frame"] * 0.01 * fps)
    assert [(mk.name, mk.frame) for mk in scene.timeline_markers] == [
        ("SB metarig: needs a step", frame)
    ]
    assert abs(frame - res.frame_end) <= 1


def test_stand_up_step_gets_its_own_markers(scene):
    """A summary with a stand-up step (the feet brought together after a lunge) gets markers
    for its lift-off and contact besides the balance step's, at the scene frames of the
    solver's."""
    from stepbalance_addon.bake import _step_markers

    obj = add_metarig()
    summary = {"outcome": "stepped",
               "contacts": [{"swing": "l", "lift_frame": 40, "frame": 70}],
               "stand_up_steps": [{"swing": "l", "lift_frame": 140, "frame": 190}]}  # fmt: skip
    names = _step_markers(scene, obj, summary, start=1, fps=24.0, dt=0.01)
    assert names == ["SB metarig: step 1 lift-off (L)", "SB metarig: step 1 contact (L)",
                     "SB metarig: stand-up lift-off (L)", "SB metarig: stand-up contact (L)"]  # fmt: skip
    frames = {mk.name: mk.frame for mk in scene.timeline_markers}
    assert frames["SB metarig: stand-up contact (L)"] == 1 + round(1.90 * 24)
