"""Properties, the sidebar panel (3D View > N > StepBalance) and the operators."""

import json
import textwrap
from typing import Any

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from . import bonemap as bm
from . import rig, verdict
from .bake import bake_armature
from .settings import BakeSettings
from .solver_api import PAPER_SUBJECTS, RUN_ON_MAX_S, RUN_ON_STEP_S, StepBalanceError

#: Characters a line of the panel's reason holds at its default width.
REASON_WIDTH = 44

_PRESET_ITEMS = [
    ("AUTO", "Auto-detect", "Stored/edited map, else the preset the bone names fit, else names"),
    ("RIGIFY_METARIG", "Rigify metarig", "Blender's human metarig (spine, thigh.L, ...)"),
    ("RIGIFY_GENERATED", "Rigify rig (FK)", "A generated Rigify rig, baked on its FK controls"),
    ("MIXAMO", "Mixamo", "mixamorig:Hips, mixamorig:LeftUpLeg, ..."),
    ("AUTO_RIG_PRO", "Auto-Rig Pro (FK)", "An Auto-Rig Pro rig, baked on its FK controls"),
    ("DETECT", "From bone names", "Match common names (Hips, thigh_l, UpperLeg.L, ...)"),
    ("CUSTOM", "Custom (edited)", "The map stored on the armature by Detect Bones, as edited"),
]
_SUBJECT_ITEMS = [
    (
        p.name,
        "Average" if p.name == "average" else f"Subject {p.name}",
        f"alpha_c/theta_c {p.alpha_ratio:.2f}, landing stiffness {p.leg_stiffness:.0f} N/m "
        "(Kudoh et al., Table 1 and Fig. 4)",
    )
    for p in PAPER_SUBJECTS.values()
]
_BODY_ITEMS = [(b, b.replace("_", " ").title(), f"Solver body {b}") for b in bm.BODIES]


def _is_armature(_self: Any, obj: Any) -> bool:
    return obj.type == "ARMATURE"


def _is_empty(_self: Any, obj: Any) -> bool:
    return obj.type == "EMPTY"


class StepBalanceBone(bpy.types.PropertyGroup):
    """One editable row of the bone map: which bone drives a solver body."""

    body: StringProperty(name="Body")  # type: ignore[valid-type]
    bone: StringProperty(name="Bone", description="Bone driving this solver body")  # type: ignore[valid-type]


class StepBalanceSettings(bpy.types.PropertyGroup):
    """Scene-level bake settings and the last bake's result (see :class:`BakeSettings`)."""

    armature: PointerProperty(type=bpy.types.Object, poll=_is_armature, name="Armature",
                              description="Character to bake onto (empty: the active object)")  # type: ignore[valid-type]  # fmt: skip
    preset: EnumProperty(items=_PRESET_ITEMS, name="Rig", default="AUTO")  # type: ignore[valid-type]
    mass_kg: FloatProperty(name="Mass", default=70.0, min=1.0, max=1000.0, unit="MASS",
                           description="Body mass; segment masses follow de Leva (1996)")  # type: ignore[valid-type]  # fmt: skip
    force_n: FloatProperty(name="Force (N)", default=300.0, min=0.0, soft_max=2000.0,
                           description="Push magnitude in newtons")  # type: ignore[valid-type]  # fmt: skip
    direction_mode: EnumProperty(items=[("ANGLE", "Angle", "Heading relative to the character"),
                                        ("EMPTY", "Arrow Empty", "Along an Empty's +Z axis")],
                                 name="Direction", default="ANGLE")  # type: ignore[valid-type]  # fmt: skip
    direction_deg: FloatProperty(name="Heading (deg)", default=0.0, soft_min=-180, soft_max=180,
                                 description="0 = pushed forward (from behind), 90 = toward "
                                 "the character's left, 180 = backward")  # type: ignore[valid-type]  # fmt: skip
    direction_empty: PointerProperty(type=bpy.types.Object, poll=_is_empty, name="Arrow",
                                     description="Empty whose +Z axis is the push direction")  # type: ignore[valid-type]  # fmt: skip
    body: EnumProperty(items=_BODY_ITEMS, name="Pushed body", default="pelvis")  # type: ignore[valid-type]
    offset: FloatVectorProperty(name="Offset", size=3, default=(0.0, 0.0, 0.0), unit="LENGTH",
                                description="Point of application from the body's joint centre "
                                "(m): forward, left, up of the character")  # type: ignore[valid-type]  # fmt: skip
    start_frame: IntProperty(name="Start frame", default=1,
                             description="Frame the push starts; the bake starts here")  # type: ignore[valid-type]  # fmt: skip
    duration_s: FloatProperty(name="Duration (s)", default=0.4, min=0.0, soft_max=2.0)  # type: ignore[valid-type]
    delay_s: FloatProperty(name="Reaction delay (s)", default=0.2, min=0.0, soft_max=1.0)  # type: ignore[valid-type]
    step_timing: EnumProperty(items=[
        ("auto", "Auto", "Step when balance with planted feet is predicted to fail"),
        ("immediate", "Immediate", "Step right after the reaction delay"),
        ("off", "Off", "Keep the feet planted; the bake ends where a step would be needed"),
    ], name="Step timing")  # type: ignore[valid-type]  # fmt: skip
    alpha_ratio: FloatProperty(name="Step ratio", default=1.20, min=0.5, max=3.0, soft_min=1.0,
                               soft_max=1.4, description="Stepping angle over lean angle at "
                               "foot contact (paper: 1.20; larger steps farther)")  # type: ignore[valid-type]  # fmt: skip
    leg_stiffness: FloatProperty(name="Landing stiffness (N/m)", default=18.5e3, min=1e3,
                                 max=1e6, soft_min=1e4, soft_max=3e4, step=100,
                                 description="Spring constant of the landing leg (paper: "
                                 "18 500 N/m); softer sinks deeper on landing")  # type: ignore[valid-type]  # fmt: skip
    head_righting: FloatProperty(name="Head levelling", default=1.0, min=0.0, max=1.0,
                                 subtype="FACTOR", description="How much the neck levels the "
                                 "head while the trunk bends, feet planted and stepping (1: "
                                 "level; 0: the neck held straight, the head goes with the "
                                 "trunk)")  # type: ignore[valid-type]  # fmt: skip
    max_trunk_tilt_deg: FloatProperty(name="Max trunk tilt (deg)", default=60.0, min=1.0,
                                      max=180.0, soft_min=20.0, soft_max=90.0,
                                      description="While stepping the trunk leans at most this "
                                      "far from the vertical (180: no limit); lower keeps it "
                                      "more upright")  # type: ignore[valid-type]  # fmt: skip
    total_s: FloatProperty(name="Simulate (s)", default=3.0, min=0.1, soft_max=10.0,
                           description="Simulated time after the push start")  # type: ignore[valid-type]  # fmt: skip
    run_on: BoolProperty(name="Run on until decided", default=True,
                         description="If the motion ends mid-step or still falling, simulate "
                         f"longer ({RUN_ON_STEP_S:g} s at a time, up to {RUN_ON_MAX_S:g} s) "
                         "and bake that")  # type: ignore[valid-type]  # fmt: skip
    trails: BoolProperty(name="CoM/ZMP trails", default=True)  # type: ignore[valid-type]
    arrow: BoolProperty(name="Push arrow", default=True)  # type: ignore[valid-type]
    markers: BoolProperty(name="Step markers", default=True,
                          description="Timeline markers on each step's lift-off and foot "
                          "contact")  # type: ignore[valid-type]  # fmt: skip
    passive_fall: BoolProperty(name="Fall to the ground", default=True,
                               description="When the push falls, go on as the body's passive "
                               "fall to the ground (off: the bake ends where the balance gave "
                               "up)")  # type: ignore[valid-type]  # fmt: skip
    arm_clearance: BoolProperty(name="Arms clear of the body", default=True,
                                description="Keep the arms 1 cm clear of the trunk, head and "
                                "legs (off: an arm may swing through the body)")  # type: ignore[valid-type]  # fmt: skip
    stand_up: BoolProperty(name="Bring the feet together", default=True,
                           description="After a long step stand up out of the lunge, after a "
                           "wide side step close the stance (off: the bake ends in the lunge or "
                           "the wide stance)")  # type: ignore[valid-type]  # fmt: skip
    # last result
    result_outcome: StringProperty(name="Outcome")  # type: ignore[valid-type]
    result_margin_mm: FloatProperty(name="Min ZMP margin (mm)")  # type: ignore[valid-type]
    result_frames: StringProperty(name="Frames")  # type: ignore[valid-type]
    result_armature: StringProperty(name="Baked armature")  # type: ignore[valid-type]
    result_reason: StringProperty(name="Why")  # type: ignore[valid-type]


def settings_from_props(sb: Any, obj: Any) -> BakeSettings:
    """The panel's values as :class:`BakeSettings` (not yet validated)."""
    return BakeSettings(
        armature=obj.name if obj is not None else "",
        preset=sb.preset,
        mass_kg=sb.mass_kg,
        force_n=sb.force_n,
        direction_deg=sb.direction_deg,
        direction_empty=(
            sb.direction_empty.name if sb.direction_mode == "EMPTY" and sb.direction_empty else ""
        ),
        body=sb.body,
        offset_m=tuple(sb.offset),
        start_frame=sb.start_frame,
        duration_s=sb.duration_s,
        delay_s=sb.delay_s,
        step_timing=sb.step_timing,
        alpha_ratio=sb.alpha_ratio,
        leg_stiffness=sb.leg_stiffness,
        head_righting=sb.head_righting,
        max_trunk_tilt_deg=sb.max_trunk_tilt_deg,
        total_s=sb.total_s,
        trails=sb.trails,
        arrow=sb.arrow,
        markers=sb.markers,
        stand_up=sb.stand_up,
        passive_fall=sb.passive_fall,
        arm_clearance=sb.arm_clearance,
        run_on=sb.run_on,
    )


def store_result(sb: Any, obj: Any, res: Any) -> None:
    sb.result_outcome = verdict.outcome_line(res.outcome, res.summary, res.scene_frame)
    sb.result_reason = res.reason or ""
    m = res.summary.get("min_zmp_margin_m")
    sb.result_margin_mm = float("nan") if m is None else 1000.0 * float(m)
    sb.result_frames = f"{res.frame_start}-{res.frame_end}"
    sb.result_armature = obj.name


def _target(context: Any) -> Any:
    sb = context.scene.stepbalance
    return sb.armature if sb.armature is not None else context.active_object


class STEPBALANCE_OT_bake(bpy.types.Operator):  # noqa: N801 (Blender's naming convention)
    """Simulate the push and bake the recovery onto the armature (new action, NLA strip)"""

    bl_idname = "stepbalance.bake"
    bl_label = "Bake"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (read by Blender)

    def execute(self, context: Any) -> set[str]:
        sb = context.scene.stepbalance
        obj = _target(context)
        try:
            if obj is not None and context.mode != "OBJECT" and context.mode != "POSE":
                raise StepBalanceError("switch to Object or Pose mode before baking")
            res = bake_armature(context.scene, obj, settings_from_props(sb, obj))
        except (StepBalanceError, ValueError) as err:
            self.report({"ERROR"}, f"StepBalance: {err}")
            return {"CANCELLED"}
        store_result(sb, obj, res)
        t = res.timings
        self._say("INFO", f"StepBalance: {sb.result_outcome}, min ZMP margin "
                  f"{sb.result_margin_mm:.1f} mm, frames {sb.result_frames} (solver "
                  f"{t['solver']:.2f} s, keys {1000 * t['keys']:.0f} ms; soles from "
                  f"{res.sole_source})")  # fmt: skip
        if res.summary.get("run_on_s"):  # "Run on until decided" made the run longer
            self._say("INFO", f"StepBalance: simulated {res.summary['run_on_s']:g} s to see how "
                      "the push ends")  # fmt: skip
        if res.reason:  # why it fell or needs a step, in scene frames and the rig's bones
            self._say("WARNING", f"StepBalance: {sb.result_outcome}: {res.reason}")
        warning = res.summary.get("warning")
        if warning:  # e.g. the simulated time ended during a step
            self._say("WARNING", f"StepBalance: {warning}")
        return {"FINISHED"}

    def _say(self, level: str, text: str) -> None:
        """Print ``text`` (background runs have no status bar) and report it at ``level``."""
        print(text)
        self.report({level}, text)


class STEPBALANCE_OT_detect_bones(bpy.types.Operator):  # noqa: N801 (Blender's naming convention)
    """Fill the editable bone map from the rig preset (auto-detected from bone names)"""

    bl_idname = "stepbalance.detect_bones"
    bl_label = "Detect Bones"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (read by Blender)

    def execute(self, context: Any) -> set[str]:
        sb = context.scene.stepbalance
        try:
            obj = rig.as_armature(_target(context))
            preset = sb.preset if sb.preset not in ("AUTO", "CUSTOM") else "AUTO"
            if rig.STORED_MAP in obj and preset == "AUTO":
                del obj[rig.STORED_MAP]  # re-detect from scratch
            m = rig.bonemap_for(obj, preset)
        except (StepBalanceError, ValueError) as err:
            self.report({"ERROR"}, f"StepBalance: {err}")
            return {"CANCELLED"}
        obj[rig.STORED_MAP] = json.dumps(m)
        obj.stepbalance_bones.clear()
        for body in bm.BODIES:
            item = obj.stepbalance_bones.add()
            item.body, item.bone = body, m["bodies"].get(body) or ""
        missing = bm.missing_bones(m, [b.name for b in obj.data.bones])
        if missing:
            self.report({"WARNING"}, f"{m.get('name')}: missing bone(s) {', '.join(missing)}")
        else:
            self.report({"INFO"}, f"bone map: {m.get('name')}")
        return {"FINISHED"}


class STEPBALANCE_OT_subject_preset(bpy.types.Operator):  # noqa: N801 (Blender's naming)
    """Set the step ratio and landing stiffness to one of the paper's subjects"""

    bl_idname = "stepbalance.subject_preset"
    bl_label = "Paper Subject"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012 (read by Blender)

    subject: EnumProperty(items=_SUBJECT_ITEMS, name="Subject")  # type: ignore[valid-type]

    def execute(self, context: Any) -> set[str]:
        sb = context.scene.stepbalance
        p = PAPER_SUBJECTS[self.subject]
        sb.alpha_ratio, sb.leg_stiffness = p.alpha_ratio, p.leg_stiffness
        self.report({"INFO"}, f"StepBalance: subject {p.name}: ratio {p.alpha_ratio:.2f}, "
                              f"stiffness {p.leg_stiffness:.0f} N/m")  # fmt: skip
        return {"FINISHED"}


class VIEW3D_PT_stepbalance(bpy.types.Panel):  # noqa: N801 (Blender's naming convention)
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "StepBalance"
    bl_label = "StepBalance"

    def draw(self, context: Any) -> None:
        sb = context.scene.stepbalance
        lay = self.layout
        lay.use_property_split = True
        lay.prop(sb, "armature")
        obj = _target(context)
        if obj is None or obj.type != "ARMATURE":
            lay.label(text="Select an armature", icon="ERROR")
            return
        col = lay.column(heading="Character")
        col.prop(sb, "preset")
        col.prop(sb, "mass_kg")
        try:
            h = rig.measure(obj, rig.bonemap_for(obj, sb.preset), sb.mass_kg,
                            list(bm.BODIES), skin=False).height_m  # fmt: skip
            col.label(text=f"Height from rig: {h:.2f} m")
        except (StepBalanceError, ValueError) as err:
            col.label(text=str(err)[:90], icon="ERROR")
        col.operator("stepbalance.detect_bones", icon="BONE_DATA")
        if len(obj.stepbalance_bones):
            box = col.box()
            for item in obj.stepbalance_bones:
                box.prop_search(item, "bone", obj.data, "bones", text=item.body)
        col = lay.column(heading="Push")
        col.prop(sb, "force_n")
        col.prop(sb, "direction_mode")
        if sb.direction_mode == "ANGLE":
            col.prop(sb, "direction_deg")
        else:
            col.prop(sb, "direction_empty")
        col.prop(sb, "body")
        col.prop(sb, "offset")
        col.prop(sb, "start_frame")
        col.prop(sb, "duration_s")
        col = lay.column(heading="Reaction")
        col.prop(sb, "delay_s")
        col.prop(sb, "step_timing")
        if sb.step_timing != "off":
            col.operator_menu_enum(
                "stepbalance.subject_preset", "subject", text="Paper subject", icon="PRESET"
            )
            col.prop(sb, "alpha_ratio")
            col.prop(sb, "leg_stiffness")
            col.prop(sb, "stand_up")
            col.prop(sb, "passive_fall")
            col.prop(sb, "max_trunk_tilt_deg")
        col.prop(sb, "head_righting")
        col.prop(sb, "arm_clearance")
        col.prop(sb, "total_s")
        col.prop(sb, "run_on")
        col.prop(sb, "arrow")
        col.prop(sb, "trails")
        col.prop(sb, "markers")
        lay.operator("stepbalance.bake", icon="ARMATURE_DATA")
        if sb.result_outcome:
            box = lay.box()
            box.label(text=f"{sb.result_armature}: {sb.result_outcome}", icon="INFO")
            box.label(text=f"Min ZMP margin: {sb.result_margin_mm:.1f} mm")
            box.label(text=f"Frames {sb.result_frames}")
            # Labels do not wrap: the reason in lines of a panel's width.
            for line in textwrap.wrap(sb.result_reason, REASON_WIDTH):
                box.label(text=line)


CLASSES = (
    StepBalanceBone,
    StepBalanceSettings,
    STEPBALANCE_OT_bake,
    STEPBALANCE_OT_detect_bones,
    STEPBALANCE_OT_subject_preset,
    VIEW3D_PT_stepbalance,
)


def register() -> None:
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.stepbalance = PointerProperty(type=StepBalanceSettings)
    bpy.types.Object.stepbalance_bones = CollectionProperty(type=StepBalanceBone)


def unregister() -> None:
    del bpy.types.Object.stepbalance_bones
    del bpy.types.Scene.stepbalance
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
