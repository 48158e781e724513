"""Read an armature into the solver's terms: landmarks, the armature <-> solver frame, bone list.

Uses bpy objects but changes nothing in the scene: every check that can fail runs here, before a
bake writes anything.
"""

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import bonemap as bm
from . import frames
from .sole import measure_sole
from .solver_api import REQUIRED_LANDMARKS, InvalidInputError, Skeleton

STORED_MAP = "stepbalance_bonemap"  # object custom property: the bone map as JSON


@dataclass
class RigModel:
    """An armature measured for the solver.

    Attributes:
        obj: The armature object.
        bonemap: The (resolved) bone map used.
        skeleton: Landmarks (m, solver world) and mass.
        X: 4x4 similarity armature space -> solver world.
        bones: Every bone of the armature in hierarchy order (see :class:`frames.BoneInfo`),
            ``body`` indexing ``body_names``.
        body_names: Solver bodies, in the order of the solver's ``body_names``.
        root_bone: The bone mapped to ``pelvis`` (gets the root motion).
        sole_source: Where the soles (heel, toe, width) were measured: ``"bones"``, or the
            name of the mesh skinned to the feet (:mod:`.sole`).
    """

    obj: Any
    bonemap: dict[str, Any]
    skeleton: Skeleton
    X: np.ndarray
    bones: list[frames.BoneInfo]
    body_names: list[str]
    root_bone: str
    sole_source: str = "bones"

    @property
    def height_m(self) -> float:
        return self.skeleton.height_m

    def body_rest(self) -> np.ndarray:
        """(B, 3) rest origins (m, solver world) of the bodies in ``body_names`` order."""
        lm = self.skeleton.landmarks
        return np.array([lm[bm.BODY_JOINT[b]] for b in self.body_names])


def as_armature(obj: Any) -> Any:
    """``obj`` if it is an armature object, else an error that says what it is."""
    if obj is None:
        raise InvalidInputError(
            "no armature: select an armature or set it in the StepBalance panel"
        )
    if obj.type != "ARMATURE":
        raise InvalidInputError(
            f"StepBalance bakes onto an armature, but {obj.name!r} is a {obj.type.lower()}: "
            "select the character's armature"
        )
    return obj


def bonemap_for(obj: Any, preset: str = "AUTO") -> dict[str, Any]:
    """The bone map to use.

    ``AUTO``: the map stored on the object by Detect Bones (with the panel's per-body edits) if
    there is one, else the first preset whose bones all exist, else name-pattern detection.
    ``CUSTOM``: the stored map (an error if none). Otherwise the named preset or ``DETECT``.
    """
    names = [b.name for b in obj.data.bones]
    if preset in ("AUTO", "CUSTOM") and STORED_MAP in obj:
        m = json.loads(obj[STORED_MAP])
        for item in getattr(obj, "stepbalance_bones", ()):
            if item.body in m["bodies"] and item.bone != m["bodies"][item.body]:
                m = bm.rebind(m, item.body, item.bone)
        return m
    if preset == "CUSTOM":
        raise InvalidInputError(f"{obj.name!r} has no custom bone map: press Detect Bones first")
    if preset == "AUTO":
        key = bm.detect_preset(names)
        if key is not None:
            return bm.load_preset(key)
        preset = "DETECT"
    if preset == "DETECT":
        try:
            return bm.detect_by_names(names)
        except bm.BoneMapError as err:
            raise InvalidInputError(
                f"{obj.name!r}: no bone-map preset fits and name detection failed ({err})"
            ) from None
    return bm.load_preset(preset)


def measure(
    obj: Any,
    bonemap: dict[str, Any],
    mass_kg: float,
    body_names: list[str],
    unit_scale: float = 1.0,
    skin: bool = True,
) -> RigModel:
    """Measure ``obj``'s rest pose with ``bonemap``; raises ``InvalidInputError`` naming any bone
    the map needs that the armature lacks. With ``skin``, the soles come from a mesh skinned to
    the feet where there is one (``RigModel.sole_source``); the panel's quick measure of the
    height leaves that out."""
    as_armature(obj)
    names = [b.name for b in obj.data.bones]
    missing = bm.missing_bones(bonemap, names)
    if missing:
        raise InvalidInputError(
            f"armature {obj.name!r} lacks bone(s) {', '.join(missing)} required by the bone map "
            f"{bonemap.get('name', '?')!r}"
        )
    A = np.array(obj.matrix_world)
    try:
        frames.similarity_parts(A, f"object {obj.name!r}")
    except ValueError as err:
        raise InvalidInputError(str(err)) from None
    bones = obj.data.bones

    def point(bone: str, end: str) -> np.ndarray:
        b = bones[bone]
        p = np.append(np.array(b.head_local if end == "head" else b.tail_local), 1.0)
        return (A @ p)[:3]

    has = names.__contains__
    ground_z = min(
        min(
            (A @ np.append(np.array(b.head_local), 1.0))[2],
            (A @ np.append(np.array(b.tail_local), 1))[2],
        )
        for b in bones
        if b.use_deform or not any(x.use_deform for x in bones)
    )
    lm_world = {}
    for name, expr in bonemap["landmarks"].items():
        lm_world[name] = bm.eval_landmark(bm.resolve_first(expr, has), point, ground_z)
    lacking = [n for n in REQUIRED_LANDMARKS if n not in lm_world]
    if lacking:
        raise InvalidInputError(
            f"bone map {bonemap.get('name', '?')!r} gives no landmark {', '.join(lacking)}"
        )
    S = frames.world_to_solver(lm_world["hip_l"], lm_world["hip_r"], lm_world["pelvis"], ground_z,
                               unit_scale)  # fmt: skip
    lm = {n: (S @ np.append(p, 1.0))[:3] for n, p in lm_world.items()}
    foot_len = np.linalg.norm(lm["toe_l"] - lm["heel_l"])
    foot_width = 0.35 * foot_len
    sole_source = "bones"
    if skin:
        soles = _skinned_soles(obj, bonemap, S, lm)
        if soles is not None:
            sole_source, widths = soles[0], []
            for s, (heel_x, toe_x, mid_y, width) in soles[1].items():
                lm[f"heel_{s}"] = np.array([heel_x, mid_y, 0.0])
                lm[f"toe_{s}"] = np.array([toe_x, mid_y, 0.0])
                widths.append(width)
            foot_width = float(np.mean(widths))
    skeleton = Skeleton(lm, mass_kg=mass_kg, foot_width_m=foot_width, name=obj.name)
    X = S @ A
    body_of = {bone: body_names.index(body) for body, bone in bonemap["bodies"].items() if bone}
    order = _hierarchy_order(obj)
    index = {b.name: i for i, b in enumerate(order)}
    infos = []
    for b in order:
        pb = obj.pose.bones[b.name]
        infos.append(
            frames.BoneInfo(
                name=b.name,
                parent=index[b.parent.name] if b.parent else -1,
                rest=np.array(b.matrix_local),
                body=body_of.get(b.name, -1),
                basis=np.array(pb.matrix_basis),
                connected=bool(b.use_connect),
            )
        )
    return RigModel(obj, bonemap, skeleton, X, infos, list(body_names), bonemap["bodies"]["pelvis"],
                    sole_source)  # fmt: skip


def _skinned_soles(
    obj: Any, bonemap: dict[str, Any], world_to_solver: np.ndarray, lm: dict[str, np.ndarray]
) -> tuple[str, dict[str, tuple[float, float, float, float]]] | None:
    """``(mesh name, {side: (heel_x, toe_x, mid_y, width)})`` (solver frame, m) from the first
    mesh skinned to ``obj`` (an Armature modifier on it) whose vertices weighted to each foot
    bone, to a deform bone at the same joint, or to the bones below them (toes) measure a sole
    for both feet (:func:`.sole.measure_sole`), or None. The mesh's own data is read, its bind
    pose, never its evaluated (posed) copy; nothing is changed."""
    import bpy

    foot_bones = {}
    bones = obj.data.bones
    for s in "lr":
        bone = bones.get(bonemap["bodies"].get(f"foot_{s}") or "")
        if bone is None:
            return None
        # The mapped bone may be a control (Rigify's foot_fk.L) while the skin is weighted to a
        # deform bone at the same joint (DEF-foot.L): every deform bone whose head is within 5 %
        # of the foot's length of the mapped one's, and the bones below them (toes).
        head, tol = np.array(bone.head_local), 0.05 * bone.length
        feet = [bone, *(b for b in bones if b.use_deform
                        and np.linalg.norm(np.array(b.head_local) - head) <= tol)]  # fmt: skip
        foot_bones[s] = {n for f in feet for n in (f.name, *(c.name for c in f.children_recursive))}
    skins = [o for o in bpy.data.objects if o.type == "MESH" and any(
        md.type == "ARMATURE" and md.object == obj for md in o.modifiers)]  # fmt: skip
    for mesh in skins:
        groups = {g.index: g.name for g in mesh.vertex_groups}
        to_solver = world_to_solver @ np.array(mesh.matrix_world)
        pts: dict[str, list] = {"l": [], "r": []}
        for v in mesh.data.vertices:
            names = {groups.get(g.group) for g in v.groups if g.weight >= 0.5}
            for s in "lr":  # once per foot, however many of its groups hold the vertex
                if names & foot_bones[s]:
                    pts[s].append(v.co[:])
        soles = {}
        for s in "lr":
            if not pts[s]:
                break
            p = np.c_[np.array(pts[s]), np.ones(len(pts[s]))] @ to_solver.T
            sole = measure_sole(p[:, :3], lm[f"ankle_{s}"])
            if sole is None:
                break
            soles[s] = sole
        if len(soles) == 2:
            return mesh.name, soles
    return None


def _hierarchy_order(obj: Any) -> list[Any]:
    out: list[Any] = []
    stack = [b for b in obj.data.bones if b.parent is None][::-1]
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(list(b.children)[::-1])
    return out


def evaluated_pose(obj: Any, depsgraph: Any, bones: list[frames.BoneInfo]) -> np.ndarray:
    """(nbones, 4, 4) armature-space pose matrices of the evaluated armature (current frame)."""
    ev = obj.evaluated_get(depsgraph)
    return np.array([np.array(ev.pose.bones[b.name].matrix) for b in bones])
