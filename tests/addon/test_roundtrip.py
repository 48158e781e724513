"""Blender's own evaluation of a bake reproduces the solver's joint positions."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import add_metarig, bpy, evaluated_heads, fresh_scene

from stepbalance_addon import bonemap as bm
from stepbalance_addon.bake import bake_armature
from stepbalance_addon.keys import keyed_paths
from stepbalance_addon.settings import BakeSettings

# A moderate push the feet-planted controller survives (feet stay planted): a long, fully
# balanced motion.
PUSH = {"force_n": 160.0, "duration_s": 0.3, "total_s": 1.2, "delay_s": 0.1, "step_timing": "off"}


def joint_bones(obj) -> dict[str, str]:
    """Body -> bone for bodies whose joint landmark is their bone's head (directly comparable)."""
    from stepbalance_addon import rig

    m = rig.bonemap_for(obj)
    return {b: bone for b, bone in m["bodies"].items()
            if m["landmarks"].get(bm.BODY_JOINT[b]) == f"{bone}:head"}  # fmt: skip


def check_roundtrip(obj, res, fps: float) -> tuple[float, float]:
    """(max joint error, max planted-ankle travel) in metres over every baked frame."""
    scene = bpy.context.scene
    jb = joint_bones(obj)
    assert {"thigh_l", "shank_l", "foot_l", "upper_arm_r", "forearm_r"} <= set(jb)
    m = res.motion
    names = list(jb)
    bidx = [m.body_names.index(b) for b in names]
    err = 0.0
    ankles = []
    for f in range(res.frame_start, res.frame_end + 1):
        scene.frame_set(f)
        got = np.array(evaluated_heads(obj, [jb[b] for b in names]))
        t = (f - res.frame_start) / fps
        want = np.array(
            [[np.interp(t, m.time, m.body_pos[:, i, k]) for k in range(3)] for i in bidx]
        )
        want_w = (res.solver_to_world @ np.column_stack([want, np.ones(len(want))]).T).T[:, :3]
        err = max(err, float(np.max(np.linalg.norm(got - want_w, axis=1))))
        ankles.append(got[names.index("foot_l")])
    ankles = np.array(ankles)
    travel = float(np.max(np.linalg.norm(ankles - ankles[0], axis=1)))
    return err, travel


def deformed_error(obj, res, fps: float, pairs: dict[str, str]) -> float:
    """Largest distance (m) over every baked frame between the head of each deforming bone of
    ``pairs`` (body -> bone) in Blender's evaluation and the solver's joint of its body: for
    rigs keyed on controls, whose deforming bones follow them through constraints."""
    m = res.motion
    err = 0.0
    for f in range(res.frame_start, res.frame_end + 1):
        bpy.context.scene.frame_set(f)
        got = np.array(evaluated_heads(obj, list(pairs.values())))
        t = (f - res.frame_start) / fps
        for g, body in zip(got, pairs, strict=True):
            i = m.body_names.index(body)
            w = [np.interp(t, m.time, m.body_pos[:, i, k]) for k in range(3)]
            err = max(err, float(np.linalg.norm(g - (res.solver_to_world @ [*w, 1.0])[:3])))
    return err


@pytest.fixture(scope="module")
def metarig_bake():
    fresh_scene(fps=30)
    obj = add_metarig()
    res = bake_armature(bpy.context.scene, obj, BakeSettings(start_frame=5, mass_kg=75, **PUSH))
    return obj, res


def test_metarig_roundtrip_within_1cm(metarig_bake):
    obj, res = metarig_bake
    assert res.frame_end - res.frame_start >= 20, "motion too short to be a meaningful check"
    err, travel = check_roundtrip(obj, res, 30.0)
    print(
        f"metarig: max joint error {1000 * err:.3f} mm, planted ankle travel {1000 * travel:.3f} mm"
    )
    assert err <= 0.01
    assert travel <= 0.002


def test_the_demos_rig_strip_is_the_baked_rig(metarig_bake):
    """``tools/demo.py``'s picture of the baked rig draws the bones the bake keyed, read back
    from Blender at the strip's times (between scene frames too) and put in the solver's world:
    each joint bone's head within 1 cm of its body there; the head and toes drawn, not the face
    and fingers."""
    import importlib.util

    from conftest import ROOT

    from solver.plot import strip_frames

    spec = importlib.util.spec_from_file_location("demo", ROOT / "tools" / "demo.py")
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    obj, res = metarig_bake
    m = res.motion
    frames = strip_frames(m)
    assert any(abs(m.time[k] * 30.0 - round(m.time[k] * 30.0)) > 0.1 for k in frames)
    bones, seg = demo.rig_segments(bpy.context.scene, obj, res, frames)
    assert seg.shape == (len(frames), len(bones), 2, 3)
    assert obj.pose.bones[bones[0]].parent is None
    assert {"spine.006", "toe.L", "toe.R"} <= set(bones)
    assert not {"face", "palm.01.L", "f_index.01.L"} & set(bones)
    for body, bone in joint_bones(obj).items():
        got = seg[:, bones.index(bone), 0]
        want = m.body_pos[frames, m.body_names.index(body)]
        assert np.max(np.linalg.norm(got - want, axis=1)) < 0.01, (body, bone)


def test_metarig_bake_moves_the_body(metarig_bake):
    """The check above is only meaningful if the pose really changes during the bake."""
    _obj, res = metarig_bake
    head = res.motion.body_pos[:, res.motion.body_names.index("head")]
    assert np.max(np.linalg.norm(head - head[0], axis=1)) > 0.05


def armature_from_chain(name: str, chain: list, roll_seed: int | None = None) -> object:
    """A new armature object ``name`` in the scene, active and selected, with one bone per
    ``(bone, parent or None, head, tail)`` of ``chain`` (armature space; parents listed first),
    connected where the head sits on the parent's tail; with ``roll_seed`` each bone gets a
    random roll (imported rigs' bone axes point anywhere about the bone)."""
    rng = np.random.default_rng(roll_seed) if roll_seed is not None else None
    arm = bpy.data.armatures.new(f"{name} armature")
    obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    for bone, parent, head, tail in chain:
        eb = arm.edit_bones.new(bone)
        eb.head, eb.tail = head, tail
        if rng is not None:
            eb.roll = float(rng.uniform(-math.pi, math.pi))
        if parent:
            eb.parent = arm.edit_bones[parent]
            eb.use_connect = np.allclose(eb.parent.tail, eb.head)
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def build_mixamo(scale: float = 0.01, rot_z_deg: float = 180.0):
    """A Mixamo-named armature from the default character's landmarks, bones in centimetres,
    object at ``scale`` and rotated about Z, bones rolled at random (as an FBX import leaves
    it)."""
    from solver.skeleton import default_skeleton

    lm = {k: np.asarray(v) for k, v in default_skeleton().landmarks.items()}
    # solver (fwd, left, up) -> armature space facing +Y: (x, y, z) = (-left, fwd, up), in cm
    to_arm = lambda p: np.array([-p[1], p[0], p[2]]) / scale  # noqa: E731
    P = "mixamorig:"
    up = np.array([0.0, 0.0, 0.1])
    chain = [("Hips", None, lm["pelvis"], lm["lumbar"]),
             ("Spine", "Hips", lm["lumbar"], lm["thorax"]),
             ("Spine1", "Spine", lm["thorax"], (lm["thorax"] + lm["neck"]) / 2),
             ("Spine2", "Spine1", (lm["thorax"] + lm["neck"]) / 2, lm["neck"]),
             ("Neck", "Spine2", lm["neck"], lm["neck"] + up),
             ("Head", "Neck", lm["neck"] + up, lm["head_top"]),
             ("HeadTop_End", "Head", lm["head_top"], lm["head_top"] + up / 2)]  # fmt: skip
    for s, S in (("l", "Left"), ("r", "Right")):
        ball = lm[f"ankle_{s}"] + 0.7 * (lm[f"toe_{s}"] - lm[f"ankle_{s}"])
        ball[2] = 0.02
        chain += [(f"{S}Shoulder", "Spine2", lm["neck"] - up / 2, lm[f"shoulder_{s}"]),
                  (f"{S}Arm", f"{S}Shoulder", lm[f"shoulder_{s}"], lm[f"elbow_{s}"]),
                  (f"{S}ForeArm", f"{S}Arm", lm[f"elbow_{s}"], lm[f"wrist_{s}"]),
                  (f"{S}Hand", f"{S}ForeArm", lm[f"wrist_{s}"], lm[f"hand_end_{s}"]),
                  (f"{S}UpLeg", "Hips", lm[f"hip_{s}"], lm[f"knee_{s}"]),
                  (f"{S}Leg", f"{S}UpLeg", lm[f"knee_{s}"], lm[f"ankle_{s}"]),
                  (f"{S}Foot", f"{S}Leg", lm[f"ankle_{s}"], ball),
                  (f"{S}ToeBase", f"{S}Foot", ball, lm[f"toe_{s}"]),
                  (f"{S}Toe_End", f"{S}ToeBase", lm[f"toe_{s}"], lm[f"toe_{s}"] + [0.02, 0, 0])]  # fmt: skip
    chain = [(P + n, P + p if p else None, to_arm(h), to_arm(t)) for n, p, h, t in chain]
    obj = armature_from_chain("Mixamo", chain, roll_seed=7)
    obj.scale = (scale,) * 3
    obj.rotation_euler = (0.0, 0.0, math.radians(rot_z_deg))
    obj.location = (1.5, -2.0, 0.0)
    # Mixed rotation modes, as imported rigs have: Euler legs (two orders), quaternion elsewhere.
    for s in ("Left", "Right"):
        obj.pose.bones[f"{P}{s}UpLeg"].rotation_mode = "XYZ"
        obj.pose.bones[f"{P}{s}Leg"].rotation_mode = "ZXY"
        obj.pose.bones[f"{P}{s}ForeArm"].rotation_mode = "AXIS_ANGLE"
    bpy.context.view_layer.update()
    return obj


def test_mixamo_scaled_rotated_roundtrip():
    fresh_scene(fps=24)
    obj = build_mixamo()
    res = bake_armature(bpy.context.scene, obj, BakeSettings(start_frame=1, mass_kg=60, **PUSH))
    assert res.frame_end - res.frame_start >= 15
    # The push is "forward" for the character: facing -Y in the world after the 180 deg turn
    # (armature +Y). The CoM must have moved toward world -Y... i.e. along the rig's facing.
    com_w = (res.solver_to_world @ np.append(res.motion.com[-1] - res.motion.com[0], 0.0))[:3]
    assert com_w[1] < -0.005, f"CoM moved {com_w}: push direction not in the rig's frame"
    err, travel = check_roundtrip(obj, res, 24.0)
    print(
        f"mixamo: max joint error {1000 * err:.3f} mm, planted ankle travel {1000 * travel:.3f} mm"
    )
    assert err <= 0.01
    assert travel <= 0.002
    # Channels were written in each bone's own rotation mode.
    paths = keyed_paths(res.action)
    assert 'pose.bones["mixamorig:LeftUpLeg"].rotation_euler' in paths
    assert 'pose.bones["mixamorig:LeftForeArm"].rotation_axis_angle' in paths
    assert 'pose.bones["mixamorig:Spine"].rotation_quaternion' in paths
    assert 'pose.bones["mixamorig:LeftToe_End"].rotation_quaternion' not in paths  # unmapped leaf


def build_genesis():
    """A DAZ-Genesis-named armature (as the Diffeomorphic importer leaves one: metres, facing
    -Y) from the default character's landmarks: ``hip`` at the root with an unmapped ``pelvis``
    between it and the thighs, and every limb split into a bend and a twist bone (``lThighBend``,
    ``lThighTwist``, ``lShin``...), so the mapped bones' parents are often unmapped ones."""
    from solver.skeleton import default_skeleton

    lm = {k: np.asarray(v) for k, v in default_skeleton().landmarks.items()}
    # solver (fwd, left, up) -> armature space facing -Y: (x, y, z) = (left, -fwd, up)
    to_arm = lambda p: np.array([p[1], -p[0], p[2]])  # noqa: E731
    up = np.array([0.0, 0.0, 0.1])
    mid = lambda a, b: (lm[a] + lm[b]) / 2  # noqa: E731
    chain = [("hip", None, lm["pelvis"], lm["lumbar"]),
             ("pelvis", "hip", lm["pelvis"], lm["pelvis"] - up),
             ("abdomenLower", "hip", lm["lumbar"], mid("lumbar", "thorax")),
             ("abdomenUpper", "abdomenLower", mid("lumbar", "thorax"), lm["thorax"]),
             ("chestLower", "abdomenUpper", lm["thorax"], mid("thorax", "neck")),
             ("chestUpper", "chestLower", mid("thorax", "neck"), lm["neck"]),
             ("neckLower", "chestUpper", lm["neck"], lm["neck"] + up / 2),
             ("neckUpper", "neckLower", lm["neck"] + up / 2, lm["neck"] + up),
             ("head", "neckUpper", lm["neck"] + up, lm["head_top"])]  # fmt: skip
    for s in ("l", "r"):
        ball = lm[f"ankle_{s}"] + 0.7 * (lm[f"toe_{s}"] - lm[f"ankle_{s}"])
        ball[2] = 0.02
        chain += [(f"{s}Collar", "chestUpper", lm["neck"] - up / 2, lm[f"shoulder_{s}"]),
                  (f"{s}ShldrBend", f"{s}Collar", lm[f"shoulder_{s}"], mid(f"shoulder_{s}", f"elbow_{s}")),
                  (f"{s}ShldrTwist", f"{s}ShldrBend", mid(f"shoulder_{s}", f"elbow_{s}"), lm[f"elbow_{s}"]),
                  (f"{s}ForearmBend", f"{s}ShldrTwist", lm[f"elbow_{s}"], mid(f"elbow_{s}", f"wrist_{s}")),
                  (f"{s}ForearmTwist", f"{s}ForearmBend", mid(f"elbow_{s}", f"wrist_{s}"), lm[f"wrist_{s}"]),
                  (f"{s}Hand", f"{s}ForearmTwist", lm[f"wrist_{s}"], lm[f"hand_end_{s}"]),
                  (f"{s}ThighBend", "pelvis", lm[f"hip_{s}"], mid(f"hip_{s}", f"knee_{s}")),
                  (f"{s}ThighTwist", f"{s}ThighBend", mid(f"hip_{s}", f"knee_{s}"), lm[f"knee_{s}"]),
                  (f"{s}Shin", f"{s}ThighTwist", lm[f"knee_{s}"], lm[f"ankle_{s}"]),
                  (f"{s}Foot", f"{s}Shin", lm[f"ankle_{s}"], ball),
                  (f"{s}Toe", f"{s}Foot", ball, lm[f"toe_{s}"])]  # fmt: skip
    obj = armature_from_chain("Genesis 8", [(n, p, to_arm(h), to_arm(t)) for n, p, h, t in chain])
    for pb in obj.pose.bones:  # Diffeomorphic's rigs use Euler rotations
        pb.rotation_mode = "YZX"
    bpy.context.view_layer.update()
    return obj


def test_genesis_names_detected_and_roundtrip():
    """No preset fits a Genesis rig: the name detector maps its bend bones (``lThighBend``,
    ``lShldrBend``) and ``hip``, and the bake through the unmapped twist bones and ``pelvis``
    in between still puts every joint within 1 cm of the solver's, the planted ankle within
    2 mm."""
    fresh_scene(fps=24)
    obj = build_genesis()
    names = [b.name for b in obj.data.bones]
    assert bm.detect_preset(names) is None
    m = bm.detect_by_names(names)
    assert m["bodies"]["pelvis"] == "hip"
    assert (m["bodies"]["thigh_l"], m["bodies"]["shank_l"]) == ("lThighBend", "lShin")
    assert (m["bodies"]["upper_arm_r"], m["bodies"]["forearm_r"]) == ("rShldrBend", "rForearmBend")
    res = bake_armature(bpy.context.scene, obj, BakeSettings(start_frame=1, mass_kg=60, **PUSH))
    assert res.frame_end - res.frame_start >= 15
    err, travel = check_roundtrip(obj, res, 24.0)
    print(
        f"genesis: max joint error {1000 * err:.3f} mm, planted ankle travel {1000 * travel:.3f} mm"
    )
    assert err <= 0.01
    assert travel <= 0.002


def build_auto_rig_pro():
    """An armature named and wired like an Auto-Rig Pro rig (metres, facing -Y), from the
    default character's landmarks: FK controls ``c_thigh_fk.l``, ``c_leg_fk.l``, ``c_arm_fk.l``...
    under ``c_traj`` / ``c_root_master.x`` / ``c_root.x`` with ``c_thigh_b.l`` and
    ``c_shoulder.l`` in between, and deforming bones (``thigh_stretch.l``, ``leg_stretch.l``,
    ``foot.l``, ``arm_stretch.l``...) that copy either an IK chain or the FK controls, the FK
    constraint's influence driven by ``ik_fk_switch`` on ``c_foot_ik.l`` / ``c_hand_ik.l``
    (1 FK, 0 IK), as Auto-Rig Pro drives them. The switches start at 0 (IK), so keys on the FK
    controls move the deforming bones only if the bake switches the limbs to FK."""
    from solver.skeleton import default_skeleton

    lm = {k: np.asarray(v) for k, v in default_skeleton().landmarks.items()}
    to_arm = lambda p: np.array([p[1], -p[0], p[2]])  # noqa: E731  (solver -> facing -Y)
    up = np.array([0.0, 0.0, 0.1])
    fwd = np.array([0.1, 0.0, 0.0])
    mid = lambda a, b: (lm[a] + lm[b]) / 2  # noqa: E731
    chain = [("c_traj", None, np.zeros(3), fwd * 3),
             ("c_root_master.x", "c_traj", lm["pelvis"], lm["pelvis"] + up),
             ("c_root.x", "c_root_master.x", lm["pelvis"], lm["lumbar"]),
             ("c_spine_01.x", "c_root_master.x", lm["lumbar"], lm["thorax"]),
             ("c_spine_02.x", "c_spine_01.x", lm["thorax"], mid("thorax", "neck")),
             ("c_spine_03.x", "c_spine_02.x", mid("thorax", "neck"), lm["neck"]),
             ("c_neck.x", "c_spine_03.x", lm["neck"], lm["neck"] + up),
             ("c_head.x", "c_neck.x", lm["neck"] + up, lm["head_top"])]  # fmt: skip
    limbs = {}  # deforming bone -> (FK control, IK stand-in, switch bone)
    for s in ("l", "r"):
        ball = lm[f"ankle_{s}"] + 0.7 * (lm[f"toe_{s}"] - lm[f"ankle_{s}"])
        ball[2] = 0.02
        leg = [("thigh", f"hip_{s}", f"knee_{s}"), ("leg", f"knee_{s}", f"ankle_{s}")]
        arm = [("arm", f"shoulder_{s}", f"elbow_{s}"), ("forearm", f"elbow_{s}", f"wrist_{s}")]
        chain += [(f"c_thigh_b.{s}", "c_root.x", lm[f"hip_{s}"] + up / 2, lm[f"hip_{s}"]),
                  (f"c_thigh_fk.{s}", f"c_thigh_b.{s}", lm[f"hip_{s}"], lm[f"knee_{s}"]),
                  (f"c_leg_fk.{s}", f"c_thigh_fk.{s}", lm[f"knee_{s}"], lm[f"ankle_{s}"]),
                  (f"c_foot_fk.{s}", f"c_leg_fk.{s}", lm[f"ankle_{s}"], ball),
                  (f"c_toes_fk.{s}", f"c_foot_fk.{s}", ball, lm[f"toe_{s}"]),
                  (f"c_shoulder.{s}", "c_spine_03.x", lm["neck"] - up / 2, lm[f"shoulder_{s}"]),
                  (f"c_arm_fk.{s}", f"c_shoulder.{s}", lm[f"shoulder_{s}"], lm[f"elbow_{s}"]),
                  (f"c_forearm_fk.{s}", f"c_arm_fk.{s}", lm[f"elbow_{s}"], lm[f"wrist_{s}"]),
                  (f"c_hand_fk.{s}", f"c_forearm_fk.{s}", lm[f"wrist_{s}"], lm[f"hand_end_{s}"]),
                  (f"c_foot_ik.{s}", "c_traj", lm[f"ankle_{s}"], lm[f"ankle_{s}"] + fwd),
                  (f"c_hand_ik.{s}", "c_traj", lm[f"wrist_{s}"], lm[f"hand_end_{s}"])]  # fmt: skip
        bones = [(n, a, b, f"c_foot_ik.{s}") for n, a, b in leg]
        bones += [(n, a, b, f"c_hand_ik.{s}") for n, a, b in arm]
        for name, a, b, switch in bones:
            chain += [(f"{name}_stretch.{s}", None, lm[a], lm[b]),
                      (f"{name}_ik.{s}", "c_root.x", lm[a], lm[b])]  # fmt: skip
            limbs[f"{name}_stretch.{s}"] = (f"c_{name}_fk.{s}", f"{name}_ik.{s}", switch)
        chain += [(f"foot.{s}", None, lm[f"ankle_{s}"], ball)]
        limbs[f"foot.{s}"] = (f"c_foot_fk.{s}", f"c_foot_ik.{s}", f"c_foot_ik.{s}")
    obj = armature_from_chain("ARP rig", [(n, p, to_arm(h), to_arm(t)) for n, p, h, t in chain])
    for s in ("l", "r"):
        for ctl in (f"c_foot_ik.{s}", f"c_hand_ik.{s}"):
            obj.pose.bones[ctl]["ik_fk_switch"] = 0.0
    for deform, (fk, ik, switch) in limbs.items():
        pb = obj.pose.bones[deform]
        for target, expr in ((ik, "1 - var"), (fk, "var")):
            con = pb.constraints.new("COPY_TRANSFORMS")
            con.target, con.subtarget = obj, target
            drv = con.driver_add("influence").driver
            drv.type, drv.expression = "SCRIPTED", expr
            var = drv.variables.new()
            var.name, var.type = "var", "SINGLE_PROP"
            var.targets[0].id = obj
            var.targets[0].data_path = f'pose.bones["{switch}"]["ik_fk_switch"]'
    for pb in obj.pose.bones:  # Auto-Rig Pro's controls use Euler rotations
        pb.rotation_mode = "XYZ"
    bpy.context.view_layer.update()
    return obj


def test_auto_rig_pro_rig_bakes_onto_fk_controls():
    """An Auto-Rig-Pro-named rig gets its preset; a stepping bake keys the FK controls and
    switches the limbs to FK in the baked strip, and the deforming bones (which copy the FK
    controls only when switched) follow the solver within 1 cm at every frame."""
    fresh_scene(fps=24)
    obj = build_auto_rig_pro()
    assert bm.detect_preset([b.name for b in obj.data.bones]) == "AUTO_RIG_PRO"
    s = BakeSettings(start_frame=1, mass_kg=60, force_n=300.0, duration_s=0.1, total_s=1.5,
                     step_timing="immediate")  # fmt: skip
    res = bake_armature(bpy.context.scene, obj, s)
    assert res.outcome == "stepped", res.summary.get("reason")
    err = deformed_error(obj, res, 24.0, {
        "thigh_l": "thigh_stretch.l", "shank_l": "leg_stretch.l", "foot_r": "foot.r",
        "shank_r": "leg_stretch.r", "upper_arm_l": "arm_stretch.l", "forearm_r": "forearm_stretch.r",
    })  # fmt: skip
    print(f"auto-rig pro: max joint error {1000 * err:.3f} mm over {res.frame_end} frames")
    assert err <= 0.01
    for ctl in ("c_foot_ik.l", "c_foot_ik.r", "c_hand_ik.l", "c_hand_ik.r"):
        assert obj.pose.bones[ctl]["ik_fk_switch"] == pytest.approx(1.0)
    paths = keyed_paths(res.action)
    assert 'pose.bones["c_foot_ik.l"]["ik_fk_switch"]' in paths
    assert 'pose.bones["c_thigh_fk.l"].rotation_euler' in paths
    assert 'pose.bones["c_root_master.x"].location' in paths
    assert not any(p.startswith('pose.bones["thigh_stretch.l"]') for p in paths)


def test_rigify_generated_rig_bakes_onto_fk_controls():
    """Generated Rigify rig: keys on the FK controls (limbs switched to FK); the deforming bones
    Blender evaluates must follow the solver within 1 cm."""
    fresh_scene(fps=24)
    add_metarig()
    bpy.ops.pose.rigify_generate()
    obj = bpy.context.object
    res = bake_armature(bpy.context.scene, obj, BakeSettings(start_frame=1, **PUSH))
    err = deformed_error(obj, res, 24.0, {
        "thigh_l": "DEF-thigh.L", "shank_l": "DEF-shin.L", "foot_r": "DEF-foot.R",
        "forearm_r": "DEF-forearm.R", "upper_arm_l": "DEF-upper_arm.L",
    })  # fmt: skip
    print(f"rigify generated: max joint error {1000 * err:.3f} mm")
    assert res.frame_end - res.frame_start >= 15
    assert err <= 0.01
    assert obj.pose.bones["thigh_parent.L"]["IK_FK"] == pytest.approx(1.0)


def test_stepping_bake_roundtrip():
    """The paper's Fig. 9 push with an immediate step, baked onto the metarig: the step lands,
    and Blender's evaluation still follows the solver within 1 cm at every baked frame."""
    fresh_scene(fps=30)
    obj = add_metarig()
    s = BakeSettings(start_frame=1, mass_kg=60, force_n=300.0, duration_s=0.1, total_s=1.5,
                     step_timing="immediate")  # fmt: skip
    res = bake_armature(bpy.context.scene, obj, s)
    assert res.outcome == "stepped", res.summary.get("reason")
    assert res.summary["steps"] >= 1
    support = res.motion.support
    assert not support.all(), "a foot must leave the ground"
    err, _travel = check_roundtrip(obj, res, 30.0)
    print(f"metarig stepping bake: max joint error {1000 * err:.3f} mm")
    assert err <= 0.01


def test_stand_up_step_bake_roundtrip():
    """A push that leaves a lunge (forward 250 N x 0.2 s on a 60 kg metarig) bakes its balance
    step and then the stand-up step that brings the feet together: the baked feet end side by
    side, the bake follows the solver within 1 cm at every frame, and both steps have markers."""
    fresh_scene(fps=30)
    obj = add_metarig()
    s = BakeSettings(start_frame=1, mass_kg=60, force_n=250.0, duration_s=0.2, total_s=4.5)
    res = bake_armature(bpy.context.scene, obj, s)
    assert res.outcome == "stepped" and res.summary["steps"] == 1
    (up,) = res.summary["stand_up_steps"]
    assert "SB metarig: stand-up contact (L)" in res.markers
    err, _travel = check_roundtrip(obj, res, 30.0)
    print(f"metarig stand-up bake: max joint error {1000 * err:.3f} mm")
    assert err <= 0.01
    feet = np.array(evaluated_heads(obj, ["foot.L", "foot.R"]))  # at the last baked frame
    assert np.linalg.norm(feet[0, :2] - feet[1, :2]) < 0.3 < up["step_length_m"]
    # The panel's "Bring the feet together" off: the bake ends in the lunge.
    fresh_scene(fps=30)
    obj = add_metarig()
    res = bake_armature(bpy.context.scene, obj, dataclasses.replace(s, stand_up=False))
    assert res.summary["stand_up_steps"] == []
    assert res.summary["step_config"]["stand_up_step"] is False
    bpy.context.scene.frame_set(res.frame_end)
    feet = np.array(evaluated_heads(obj, ["foot.L", "foot.R"]))
    assert np.linalg.norm(feet[0, :2] - feet[1, :2]) > 0.5


def test_closing_step_bake_roundtrip():
    """A side push (left 200 N x 0.2 s on a 60 kg metarig) bakes its side step and then the
    closing step that brings the trailing foot beside the landed one: the baked feet end at
    about the standing width, the bake follows the solver within 1 cm, and the closing step
    has its markers."""
    fresh_scene(fps=30)
    obj = add_metarig()
    s = BakeSettings(start_frame=1, mass_kg=60, force_n=200.0, direction_deg=90.0,
                     duration_s=0.2, total_s=3.0)  # fmt: skip
    res = bake_armature(bpy.context.scene, obj, s)
    assert res.outcome == "stepped" and res.summary["steps"] == 1
    (up,) = res.summary["stand_up_steps"]
    assert up["closing"]
    assert "SB metarig: stand-up lift-off (R)" in res.markers
    err, _travel = check_roundtrip(obj, res, 30.0)
    print(f"metarig closing-step bake: max joint error {1000 * err:.3f} mm")
    assert err <= 0.01
    bpy.context.scene.frame_set(res.frame_end)
    feet = np.array(evaluated_heads(obj, ["foot.L", "foot.R"]))
    assert np.linalg.norm(feet[0, :2] - feet[1, :2]) < 0.3 < up["step_length_m"]


def _bake_push_on_metarig(outcome: str, **settings):
    """Bake 300 N x 0.1 s onto a fresh 60 kg metarig with ``settings``; its result, whose
    outcome must be ``outcome``."""
    fresh_scene(fps=30)
    obj = add_metarig()
    s = BakeSettings(start_frame=1, mass_kg=60, force_n=300.0, duration_s=0.1, **settings)
    res = bake_armature(bpy.context.scene, obj, s)
    assert res.outcome == outcome, res.summary.get("reason")
    return res


def test_head_levelling_reaches_the_solver():
    """The panel's head levelling (``head_righting``) reaches the feet-planted solver: the
    same balanced push baked with the neck levelling the head and held straight, the head tilts
    far less from the vertical with it."""
    from solver.validate import tilt_from_vertical_deg

    tilt = {}
    for g in (0.0, 1.0):
        m = _bake_push_on_metarig("balanced", total_s=2.0, step_timing="off",
                                  head_righting=g).motion  # fmt: skip
        tilt[g] = float(tilt_from_vertical_deg(m, "head").max())
    assert tilt[1.0] < 0.7 * tilt[0.0], tilt


def test_max_trunk_tilt_reaches_the_solver():
    """The panel's *Max trunk tilt* (``max_trunk_tilt_deg``) reaches the stepping solver's
    thorax bound (``StepConfig.thorax_tilt_max``): the same push (300 N x 0.3 s, auto) baked
    with the trunk held within 20 deg and without a bound (180), the thorax leans no more than
    20 deg while stepping with it, 35 without. Held within 10 deg the swing has no valid
    motion: the bake says it fell, and that the frame had one without the bound, naming the
    thorax's bone and the panel's setting."""
    from solver.validate import tilt_from_vertical_deg

    tilt = {}
    for cap in (20.0, 180.0, 10.0):
        fresh_scene(fps=30)
        obj = add_metarig()
        s = BakeSettings(start_frame=1, mass_kg=60, force_n=300.0, duration_s=0.3, total_s=2.0,
                         max_trunk_tilt_deg=cap)  # fmt: skip
        res = bake_armature(bpy.context.scene, obj, s)
        if cap == 10.0:
            assert res.outcome == "fell", res.summary.get("reason")
            assert (
                "this frame is solvable without the thorax's (spine.002) tilt bound "
                "(10 deg, the panel's Max trunk tilt)"
            ) in res.reason
            continue
        assert res.outcome == "stepped", res.summary.get("reason")
        k = res.summary["contacts"][0]["lift_frame"]
        tilt[cap] = float(tilt_from_vertical_deg(res.motion, "thorax")[k:].max())
    assert tilt[20.0] <= 20.05 and tilt[180.0] > 30.0, tilt


def test_a_fall_is_baked_to_the_ground():
    """A push the body cannot recover from (forward 600 N x 0.2 s on the 60 kg metarig) is
    baked past the frame where the balance gave up, through the passive fall, to the end of
    the simulated time: the baked bones follow the solver's joints there too (the round trip),
    and at the last frame the hips lie near the ground. With *Fall to the ground* off the
    bake ends at the fall's frame, as before."""
    ends = {}
    for passive in (True, False):
        fresh_scene(fps=30)
        obj = add_metarig()
        s = BakeSettings(start_frame=1, mass_kg=60, force_n=600.0, duration_s=0.2,
                         total_s=2.5, passive_fall=passive)  # fmt: skip
        res = bake_armature(bpy.context.scene, obj, s)
        assert res.outcome == "fell", res.summary.get("reason")
        ends[passive] = res.frame_end
        if passive:
            k = res.summary["fell_frame"]
            assert set(res.motion.phase[k:]) == {"fall"}
            err, _travel = check_roundtrip(obj, res, 30.0)
            assert err <= 0.01
            bpy.context.scene.frame_set(res.frame_end)
            (hip,) = evaluated_heads(obj, [joint_bones(obj)["thigh_l"]])
            assert hip[2] < 0.4, hip  # standing: about 0.9 m
    assert ends[True] > ends[False] + 30  # the fall adds more than a second of frames


def test_a_fall_is_baked_to_the_ground_on_a_generated_rigify_rig():
    """The same fall on a generated Rigify rig: through the fall too (the body lying, its
    joints far from a standing pose) the deforming bones Blender evaluates follow the solver
    within 1 cm, keyed on the FK controls."""
    fresh_scene(fps=24)
    add_metarig()
    bpy.ops.pose.rigify_generate()
    obj = bpy.context.object
    s = BakeSettings(start_frame=1, mass_kg=60, force_n=600.0, duration_s=0.2, total_s=2.5)
    res = bake_armature(bpy.context.scene, obj, s)
    assert res.outcome == "fell", res.summary.get("reason")
    assert "fall" in set(res.motion.phase)
    err = deformed_error(obj, res, 24.0, {
        "thigh_l": "DEF-thigh.L", "shank_l": "DEF-shin.L", "foot_r": "DEF-foot.R",
        "forearm_r": "DEF-forearm.R", "upper_arm_l": "DEF-upper_arm.L",
    })  # fmt: skip
    print(f"rigify generated fall: max joint error {1000 * err:.3f} mm")
    assert err <= 0.01


def test_a_fall_is_baked_to_the_ground_on_a_scaled_rotated_mixamo_rig():
    """The same fall on the Mixamo-style rig (scaled, turned 180 deg, Euler, quaternion and
    axis-angle bones): the baked joints follow the solver within 1 cm through the fall."""
    fresh_scene(fps=24)
    obj = build_mixamo()
    s = BakeSettings(start_frame=1, mass_kg=60, force_n=600.0, duration_s=0.2, total_s=2.5)
    res = bake_armature(bpy.context.scene, obj, s)
    assert res.outcome == "fell", res.summary.get("reason")
    assert "fall" in set(res.motion.phase)
    err, _travel = check_roundtrip(obj, res, 24.0)
    print(f"mixamo fall: max joint error {1000 * err:.3f} mm")
    assert err <= 0.01


def test_landing_stiffness_reaches_the_solver():
    """The panel's landing stiffness (``leg_stiffness``, k_b) reaches the stepping solver: the
    same immediate step baked with a soft and a stiff landing leg, the soft one's CoM sinks
    deeper in the 0.3 s after the contact."""
    sinks = {}
    for k_b in (12e3, 30e3):
        res = _bake_push_on_metarig("stepped", total_s=1.5, step_timing="immediate",
                                    leg_stiffness=k_b)  # fmt: skip
        k = res.summary["contacts"][0]["frame"]
        z = res.motion.com[k : k + 31, 2]
        sinks[k_b] = float(z[0] - z.min())
    assert sinks[12e3] > sinks[30e3] + 0.005, sinks


def test_the_arms_clear_the_body_unless_told_not_to():
    """Left 300 N x 0.1 s on the 60 kg metarig, absorbed feet planted: the trunk bends onto the
    hanging arm. With *Arms clear of the body* (the default) the baked motion keeps the arms
    out of the trunk, head, legs and each other; off, an arm goes into the body."""
    from solver.validate import check_motion

    gaps = {}
    for clear in (True, False):
        fresh_scene(fps=30)
        obj = add_metarig()
        s = BakeSettings(start_frame=1, mass_kg=60, force_n=300.0, direction_deg=90.0,
                         duration_s=0.1, total_s=2.0, arm_clearance=clear)  # fmt: skip
        res = bake_armature(bpy.context.scene, obj, s)
        assert res.outcome == "balanced", res.summary.get("reason")
        gaps[clear] = check_motion(res.motion).min_arm_clearance
    assert gaps[True] > 0.0 and gaps[False] < -0.02, gaps
