"""The bake: armature -> solver -> keyframes, shared by the operator, the CLI and batch runs.

Order matters for "bad input changes nothing": validation, measuring, reading the start pose and
the simulation all happen before the first write to ``bpy.data``.
"""

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

import bpy
import numpy as np
from scipy.spatial.transform import Rotation

from . import bonemap as bm
from . import frames, keys, rig, verdict
from .settings import BakeSettings
from .solver_api import (
    InvalidInputError,
    Motion,
    Push,
    build_character,
    qpos_from_pose,
    run_until_decided,
    simulate_module,
    stepping_module,
    thorax_tilt_from_deg,
)

HELPER_PROP = "stepbalance_helper"  # marks objects the add-on created (safe to replace)
TRACK_PREFIX = "StepBalance"


@dataclass
class BakeResult:
    """What a bake produced.

    Attributes:
        action: The new action (on its own slot, in an NLA strip from ``frame_start``).
        outcome: Solver verdict (``balanced``, ``needs_step``, ``stepped``, ``fell``).
        summary: The solver's summary dict.
        frame_start, frame_end: Baked scene frames (inclusive).
        motion: The solver's motion (100 Hz, solver world, shifted back to the start pose).
        solver_to_world: 4x4 similarity solver world -> Blender world.
        timings: Wall times (s): ``measure``, ``solver``, ``keys``, ``total``.
        keys: Number of keyframes written on the armature.
        helpers: Names of the helper objects made (push arrow, trails).
        markers: Names of the timeline markers put down (``BakeSettings.markers``).
        reason: Why the push fell or needs a step, in the scene's terms (its frames, the rig's
            bones: :func:`.verdict.explain`), or None.
        fps: The scene's frame rate the bake was written at.
        sole_source: Where the feet's soles were measured (``RigModel.sole_source``: ``bones``
            or the skinned mesh's name).
    """

    action: Any
    outcome: str
    summary: dict[str, Any]
    frame_start: int
    frame_end: int
    motion: Motion
    solver_to_world: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    keys: int = 0
    helpers: list[str] = field(default_factory=list)
    markers: list[str] = field(default_factory=list)
    reason: str | None = None
    fps: float = 24.0
    sole_source: str = "bones"

    def scene_frame(self, k: int) -> int:
        """The scene frame of the solver's frame ``k``."""
        return verdict.scene_frame(k, self.frame_start, self.motion.dt, self.fps)


def _scene_fps(scene: Any) -> float:
    return scene.render.fps / scene.render.fps_base


def _push_direction(scene: Any, s: BakeSettings, S: np.ndarray) -> float:
    """Push heading (deg, solver frame) from the angle or from the aimed Empty."""
    if not s.direction_empty:
        return s.direction_deg
    emp = scene.objects.get(s.direction_empty)
    if emp is None:
        raise InvalidInputError(f"direction Empty {s.direction_empty!r} is not in the scene")
    z_world = np.array(emp.matrix_world)[:3, 2]
    d = frames.similarity_parts(S)[1] @ z_world
    if math.hypot(d[0], d[1]) < 1e-6:
        raise InvalidInputError(
            f"direction Empty {emp.name!r} points straight up or down: aim it horizontally"
        )
    return math.degrees(math.atan2(d[1], d[0]))


def _start_qpos(character: Any, model: rig.RigModel, pose: np.ndarray) -> np.ndarray:
    """Joint coordinates of the armature's pose (``pose``: (nbones,4,4) armature space)."""
    names = model.body_names
    rest = model.body_rest()
    rot, pos = frames.body_motion_from_pose(model.bones, pose, model.X, rest, len(names))
    mapped = {model.bones[j].body for j in range(len(model.bones)) if model.bones[j].body >= 0}
    parent = {"pelvis": None, "abdomen": "pelvis", "thorax": "abdomen", "head": "thorax"}
    for s in "lr":
        parent |= {f"upper_arm_{s}": "thorax", f"forearm_{s}": f"upper_arm_{s}",
                   f"hand_{s}": f"forearm_{s}", f"thigh_{s}": "pelvis",
                   f"shank_{s}": f"thigh_{s}", f"foot_{s}": f"shank_{s}"}  # fmt: skip
    world: dict[str, np.ndarray] = {}
    local = {}
    for i, b in enumerate(names):  # BODIES order lists parents first
        p = parent[b]
        world[b] = rot[i] if i in mapped or p is None else world[p]  # unmapped: follow parent
        if p is not None:
            local[b] = Rotation.from_matrix(world[p].T @ world[b])
    ip = names.index("pelvis")
    return qpos_from_pose(character, pos[ip], Rotation.from_matrix(world["pelvis"]), local)


def prepare(scene: Any, obj: Any, s: BakeSettings) -> tuple[rig.RigModel, Any, Push, np.ndarray]:
    """Validate, measure the rig and read its start pose; writes nothing."""
    s.validate()
    obj = rig.as_armature(obj)
    ad = obj.animation_data
    if ad is not None and ad.use_tweak_mode:
        raise InvalidInputError(f"{obj.name!r} is in NLA tweak mode: exit it (Tab) before baking")
    bonemap = rig.bonemap_for(obj, s.preset)
    unit = scene.unit_settings.scale_length if scene.unit_settings.system != "NONE" else 1.0
    model = rig.measure(obj, bonemap, s.mass_kg, list(bm.BODIES), unit_scale=unit)
    if s.body not in bm.BODIES:
        raise InvalidInputError(f"push body {s.body!r} is not one of {', '.join(bm.BODIES)}")
    character = build_character(model.skeleton)
    S = model.X @ frames.invert_similarity(np.array(obj.matrix_world))
    heading = _push_direction(scene, s, S)
    push = Push.from_heading(s.force_n, heading, body=s.body, start_s=0.0,
                             duration_s=s.duration_s, point_body=tuple(s.offset_m))  # fmt: skip
    frame, sub = scene.frame_current, scene.frame_subframe
    try:
        scene.frame_set(s.start_frame)
        pose = rig.evaluated_pose(obj, bpy.context.evaluated_depsgraph_get(), model.bones)
    finally:
        scene.frame_set(frame, subframe=sub)
    q0 = _start_qpos(character, model, pose)
    # Unmapped bones are held at their pose of the push frame in the maths (and keyed so when
    # they carry mapped bones, see write_bake).
    basis0 = frames.pose_to_basis(model.bones, pose[None])[0]
    for j, b in enumerate(model.bones):
        if b.body < 0:
            b.basis = basis0[j]
    return model, character, push, q0


def run_solver(character: Any, push: Push, s: BakeSettings, q0: np.ndarray) -> Any:
    """Run the solver: feet-planted balance, or balance with stepping per ``s.step_timing``;
    with ``s.run_on``, run again longer while the motion ends undecided (the solver's
    ``run_until_decided``: ``RUN_ON_STEP_S`` more each time, up to ``RUN_ON_MAX_S``; a run made
    longer says so in its summary, ``run_on_s``)."""
    if not s.run_on:
        return _solve(character, push, s, q0, s.total_s)
    return run_until_decided(lambda total: _solve(character, push, s, q0, total), s.total_s)


def _solve(character: Any, push: Push, s: BakeSettings, q0: np.ndarray, total_s: float) -> Any:
    sim = simulate_module()
    config = sim.SimulationConfig(total_s=total_s, delay_s=s.delay_s)
    config.balance.head_righting = s.head_righting
    config.balance.arm_clearance = s.arm_clearance
    if s.step_timing == "off":
        return sim.simulate(character, push, config, initial_qpos=q0)
    stepping = stepping_module()
    tilt = thorax_tilt_from_deg(s.max_trunk_tilt_deg)
    step = stepping.StepConfig(timing=s.step_timing, alpha_ratio=s.alpha_ratio,
                               leg_stiffness=s.leg_stiffness, stand_up_step=s.stand_up,
                               thorax_tilt_max=tilt, passive_fall=s.passive_fall)  # fmt: skip
    return stepping.simulate_stepping(character, push, config, step, initial_qpos=q0)


def bake_armature(scene: Any, obj: Any, s: BakeSettings) -> BakeResult:
    """Simulate ``s``'s push on ``obj`` and bake it; raises ``StepBalanceError`` on bad input
    (before anything in the scene changed)."""
    t0 = time.perf_counter()
    model, character, push, q0 = prepare(scene, obj, s)
    t1 = time.perf_counter()
    res = run_solver(character, push, s, q0)
    t2 = time.perf_counter()
    m = res.motion
    if len(m.time) < 2:
        raise InvalidInputError(f"the solver returned no motion ({res.outcome})")
    # The solver drops the start pose onto z = 0; undo that so the bake continues the animation.
    shift = q0[:3] - m.qpos[0, :3]
    m = dataclasses.replace(
        m, body_pos=m.body_pos + shift, com=m.com + shift, zmp=m.zmp + shift,
        push_point=m.push_point + shift,
    )  # fmt: skip
    result = write_bake(scene, obj, model, m, res.outcome, dict(res.summary), s)
    t3 = time.perf_counter()
    result.timings = {"measure": t1 - t0, "solver": t2 - t1, "keys": result.timings["keys"],
                      "total": t3 - t0}  # fmt: skip
    return result


def write_bake(
    scene: Any,
    obj: Any,
    model: rig.RigModel,
    m: Motion,
    outcome: str,
    summary: dict[str, Any],
    s: BakeSettings,
) -> BakeResult:
    """Resample ``m`` to the scene's fps and write the action, NLA strips and helpers."""
    fps = _scene_fps(scene)
    t = frames.frame_times(float(m.time[-1]), fps)
    fr = s.start_frame + np.arange(len(t), dtype=float)
    idx = [m.body_names.index(b) for b in model.body_names]
    P = frames.resample_linear(m.time, m.body_pos[:, idx], t)
    R = frames.quat_wxyz_to_matrix(frames.resample_quat(m.time, m.body_quat[:, idx], t))
    tk = time.perf_counter()
    pose = frames.bone_pose_matrices(model.bones, model.X, R, P, model.body_rest())
    basis = frames.pose_to_basis(model.bones, pose)
    # Unmapped ancestors of mapped bones (a shoulder between chest and upper arm, a root control
    # above the hips) are keyed too, held at their push-frame pose: otherwise their own animation
    # underneath would carry the mapped bones away from the solver's motion. Leaves (fingers,
    # face, toes) are left alone.
    carrier = [False] * len(model.bones)
    for b in model.bones:
        if b.body >= 0:
            p = b.parent
            while p >= 0 and model.bones[p].body < 0:
                carrier[p] = True
                p = model.bones[p].parent
    keyed = [j for j, b in enumerate(model.bones) if b.body >= 0 or carrier[j]]
    n = len(t)
    rots = Rotation.from_matrix(basis[:, keyed, :3, :3].transpose(1, 0, 2, 3).reshape(-1, 3, 3))
    channels: list[keys.Channel] = []
    for kk, j in enumerate(keyed):
        b = model.bones[j]
        pb = obj.pose.bones[b.name]
        path = f'pose.bones["{bpy.utils.escape_identifier(b.name)}"].'
        if not b.connected:
            for i in range(3):
                channels.append(keys.Channel(path + "location", i, basis[:, j, i, 3], b.name))
        suffix, vals = frames.rotation_channels(rots[kk * n : (kk + 1) * n], pb.rotation_mode)
        channels += [
            keys.Channel(path + suffix, i, vals[:, i], b.name) for i in range(vals.shape[1])
        ]
    # Rig switches a preset needs during the bake (Rigify limbs to FK), keyed constant in the
    # baked strip so the animator's own setting still plays before the push frame.
    for bone, props in model.bonemap.get("bone_properties", {}).items():
        if bone in obj.pose.bones:
            path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"]'
            for prop, value in props.items():
                vals = np.full(len(t), float(value))
                channels.append(keys.Channel(f'{path}["{prop}"]', 0, vals, bone, constant=True))
    label = f"{outcome}" + (f" {summary.get('steps')} steps" if summary.get("steps") else "")
    act, slot, cbag = keys.new_action(f"SB_{obj.name}_{s.force_n:g}N", obj)
    nkeys = keys.write_channels(cbag, fr, channels)
    act["stepbalance_summary"] = json.dumps(summary, default=str)
    _assign_nla(obj, act, slot, s.start_frame, label)
    keys_s = time.perf_counter() - tk
    S = model.X @ frames.invert_similarity(np.array(obj.matrix_world))
    to_world = frames.invert_similarity(S)
    helpers: list[str] = []
    if s.arrow:
        helpers.append(_push_arrow(scene, obj, m, t, fr, to_world, s))
    if s.trails:
        for key, label_ in (("com", "CoM"), ("zmp", "ZMP")):
            pts = frames.resample_linear(m.time, getattr(m, key), t)
            helpers.append(_trail(scene, obj, label_, pts, to_world))
    marks = _step_markers(scene, obj, summary, s.start_frame, fps, m.dt, place=s.markers)
    reason = summary.get("reason")
    if reason:
        reason = verdict.explain(str(reason), model.bonemap.get("bodies", {}), s.start_frame, fps)
    return BakeResult(act, outcome, summary, int(fr[0]), int(fr[-1]), m, to_world,
                      {"keys": keys_s}, nkeys, helpers, marks, reason, fps,
                      model.sole_source)  # fmt: skip


def _step_markers(
    scene: Any,
    obj: Any,
    summary: dict[str, Any],
    start: int,
    fps: float,
    dt: float,
    place: bool = True,
) -> list[str]:
    """Timeline markers ``SB <armature>: step N lift-off (L)``, ``... step N contact (L)``,
    ``... stand-up lift-off (L)`` and ``... stand-up contact (L)`` (the feet brought together
    after a lunge or a wide side step), ``... fell`` and ``... needs a step`` at the scene
    frames of the solver's frames (``dt`` s apart, the first at scene frame ``start``,
    ``fps``). The armature's earlier markers go first, whether or not new ones are placed
    (``place``): they marked a superseded bake."""
    prefix = f"SB {obj.name}: "
    tm = scene.timeline_markers
    for mk in [mk for mk in tm if mk.name.startswith(prefix)]:
        tm.remove(mk)
    if not place:
        return []

    def frame(k: int) -> int:
        return verdict.scene_frame(k, start, dt, fps)

    events = []
    for i, c in enumerate(summary.get("contacts", []), 1):
        side = c["swing"].upper()
        events += [(f"step {i} lift-off ({side})", c["lift_frame"]),
                   (f"step {i} contact ({side})", c["frame"])]  # fmt: skip
    for c in summary.get("stand_up_steps", []):
        side = c["swing"].upper()
        events += [(f"stand-up lift-off ({side})", c["lift_frame"]),
                   (f"stand-up contact ({side})", c["frame"])]  # fmt: skip
    if summary.get("outcome") == "fell" and summary.get("fell_frame") is not None:
        events.append(("fell", summary["fell_frame"]))
    if summary.get("outcome") == "needs_step":  # feet planted (timing off): where it would step
        events.append(("needs a step", summary["needs_step_frame"]))
    return [tm.new(prefix + what, frame=frame(int(k))).name for what, k in events]


def _assign_nla(obj: Any, act: Any, slot: Any, start: int, label: str) -> None:
    """Keep the animator's action (pushed down to an NLA track, all keys intact) and lay the bake
    on a track above it, from the push frame on, holding its last pose afterwards."""
    ad = obj.animation_data or obj.animation_data_create()
    if ad.action is not None:
        old, old_slot = ad.action, ad.action_slot
        tr = ad.nla_tracks.new()
        tr.name = f"Original: {old.name}"
        st = tr.strips.new(old.name, math.floor(old.frame_range[0]), old)
        if old_slot is not None:
            st.action_slot = old_slot
        ad.action = None
    for tr in ad.nla_tracks:
        if tr.name.startswith(TRACK_PREFIX):
            tr.mute = True  # earlier bakes stay available, but only the newest plays
    tr = ad.nla_tracks.new()
    tr.name = f"{TRACK_PREFIX}: {label}"
    st = tr.strips.new(act.name, int(start), act)
    st.action_slot = slot
    st.blend_type = "REPLACE"
    st.extrapolation = "HOLD_FORWARD"


def _helper_object(scene: Any, arm: Any, name: str, data: Any) -> Any:
    old = bpy.data.objects.get(name)
    if old is not None and old.get(HELPER_PROP) == arm.name:
        bpy.data.objects.remove(old)
    ob = bpy.data.objects.new(name, data)
    ob[HELPER_PROP] = arm.name
    coll = bpy.data.collections.get("StepBalance")
    if coll is None:
        coll = bpy.data.collections.new("StepBalance")
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    coll.objects.link(ob)
    return ob


def _push_arrow(
    scene: bpy.types.Scene,
    arm: bpy.types.Object,
    m: Motion,
    t: np.ndarray,
    fr: np.ndarray,
    to_world: np.ndarray,
    s: BakeSettings,
) -> str:
    """An arrow Empty whose tip touches the push point, visible only during the push."""
    f = frames.resample_linear(m.time, m.push_force, t)
    p = frames.resample_linear(m.time, m.push_point, t)
    mag = np.linalg.norm(f, axis=1)
    on = mag > 1e-9
    k, Rw, _t = frames.similarity_parts(to_world)
    direction = np.asarray(Push.from_heading(1.0, 0.0).force_world)  # placeholder if never on
    if on.any():
        direction = f[on][0] / mag[on][0]
    d_world = Rw @ direction
    length = 0.3 + 0.7 * min(s.force_n / 500.0, 1.0)  # m: readable, grows with the force
    tip = (to_world @ np.column_stack([p, np.ones(len(p))]).T).T[:, :3]
    base = tip - d_world * length / k
    ob = _helper_object(scene, arm, f"SB Push {arm.name}", None)
    ob.empty_display_type = "SINGLE_ARROW"
    ob.empty_display_size = length / k
    ob.rotation_mode = "QUATERNION"
    q = Rotation.align_vectors([d_world], [[0.0, 0.0, 1.0]])[0].as_quat()
    ob.rotation_quaternion = (q[3], q[0], q[1], q[2])
    hidden = (~on).astype(float)
    act, _slot, cbag = keys.new_action(f"SB_Push_{arm.name}", ob)
    chans = [keys.Channel("location", i, base[:, i], "Push") for i in range(3)]
    chans += [keys.Channel(pth, 0, hidden, "Push", constant=True)
              for pth in ("hide_viewport", "hide_render")]  # fmt: skip
    keys.write_channels(cbag, fr, chans)
    ad = ob.animation_data_create()
    ad.action = act
    ad.action_slot = act.slots[0]
    return ob.name


def _trail(
    scene: bpy.types.Scene, arm: bpy.types.Object, label: str, pts: np.ndarray, to_world: np.ndarray
) -> str:
    """A poly curve through the baked frames' CoM or ZMP (Blender world)."""
    cu = bpy.data.curves.new(f"SB {label} {arm.name}", "CURVE")
    cu.dimensions = "3D"
    sp = cu.splines.new("POLY")
    sp.points.add(len(pts) - 1)
    w = (to_world @ np.column_stack([pts, np.ones(len(pts))]).T).T
    sp.points.foreach_set("co", w.astype(np.float32).ravel())
    ob = _helper_object(scene, arm, f"SB {label} {arm.name}", cu)
    return ob.name
