"""Bone maps: which bone drives each solver body, and how each landmark is read off the bones.

Pure Python (no bpy), so the detection logic is unit-tested without Blender.

A bone map is a dict (the JSON files ``rigs/bonemap_*.json``)::

    {"name": "...", "bodies": {"pelvis": "spine", "thigh_l": "thigh.L", ...},
     "landmarks": {"knee_l": "shin.L:head", "pelvis": {"mid": ["thigh.L:head", "thigh.R:head"]},
                   "toe_l": {"ground": "toe.L:tail"}, ...}}

Landmark expressions (evaluated on the rest pose, in Blender world space):

- ``"BONE:head"`` / ``"BONE:tail"``: a bone's rest head or tail.
- ``{"mid": [e1, e2, ...]}``: the mean of several expressions.
- ``{"lerp": [e1, e2, t]}``: ``e1 + t (e2 - e1)`` (``t`` may exceed 1: extrapolation).
- ``{"ground": e}``: ``e`` dropped vertically onto the ground (the lowest rest bone point).
- ``{"first": [e1, e2, ...]}``: the first expression whose bones all exist.
"""

import json
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

#: Solver bodies and the landmark at each body's joint centre (the body frame's origin).
BODY_JOINT = {
    "pelvis": "pelvis",
    "abdomen": "lumbar",
    "thorax": "thorax",
    "head": "neck",
    **{
        f"{b}_{s}": f"{j}_{s}"
        for s in ("l", "r")
        for b, j in (
            ("upper_arm", "shoulder"),
            ("forearm", "elbow"),
            ("hand", "wrist"),
            ("thigh", "hip"),
            ("shank", "knee"),
            ("foot", "ankle"),
        )
    },
}
BODIES = tuple(BODY_JOINT)
#: Bodies a bake cannot do without (legs carry the balance; the trunk carries the root motion).
REQUIRED_BODIES = ("pelvis", "thigh_l", "shank_l", "foot_l", "thigh_r", "shank_r", "foot_r")

RIGS_DIR = Path(__file__).resolve().parent.parent / "rigs"
PRESET_FILES = {
    "RIGIFY_METARIG": "bonemap_rigify_metarig.json",
    "RIGIFY_GENERATED": "bonemap_rigify_generated.json",
    "MIXAMO": "bonemap_mixamo.json",
    "AUTO_RIG_PRO": "bonemap_auto_rig_pro.json",
}

Expr = str | dict[str, Any]


class BoneMapError(ValueError):
    """A bone map does not fit the armature; the message names the missing bone(s)."""


def load_preset(key: str) -> dict[str, Any]:
    """Load one of :data:`PRESET_FILES` by key."""
    with open(RIGS_DIR / PRESET_FILES[key], encoding="utf-8") as f:
        return json.load(f)


def expr_bones(expr: Expr) -> list[str]:
    """Every bone an expression refers to (for ``first``, only the first alternative's)."""
    if isinstance(expr, str):
        return [expr.rsplit(":", 1)[0]]
    if "first" in expr:
        return expr_bones(expr["first"][0])
    if "ground" in expr:
        return expr_bones(expr["ground"])
    key = "mid" if "mid" in expr else "lerp"
    return [b for e in expr[key] if not isinstance(e, int | float) for b in expr_bones(e)]


def resolve_first(expr: Expr, has_bone: Callable[[str], bool]) -> Expr:
    """``expr`` with every ``first`` replaced by its first alternative whose bones exist."""
    if isinstance(expr, str):
        return expr
    if "first" in expr:
        for alt in expr["first"]:
            alt = resolve_first(alt, has_bone)
            if all(has_bone(b) for b in expr_bones(alt)):
                return alt
        return resolve_first(expr["first"][0], has_bone)
    if "ground" in expr:
        return {"ground": resolve_first(expr["ground"], has_bone)}
    key = "mid" if "mid" in expr else "lerp"
    return {
        key: [e if isinstance(e, int | float) else resolve_first(e, has_bone) for e in expr[key]]
    }


def missing_bones(bonemap: dict[str, Any], bone_names: Iterable[str]) -> list[str]:
    """Bones the map needs that the armature lacks, in map order, without duplicates."""
    names = set(bone_names)
    need: list[str] = []
    for body in REQUIRED_BODIES:
        if not bonemap["bodies"].get(body):
            need.append(f"<no bone for body {body!r}>")
    for bone in bonemap["bodies"].values():
        if bone and bone not in names and bone not in need:
            need.append(bone)
    for expr in bonemap["landmarks"].values():
        for bone in expr_bones(resolve_first(expr, names.__contains__)):
            if bone not in names and bone not in need:
                need.append(bone)
    return need


def eval_landmark(
    expr: Expr, point: Callable[[str, str], np.ndarray], ground_z: float
) -> np.ndarray:
    """Evaluate an expression; ``point(bone, "head"|"tail")`` gives a rest position."""
    if isinstance(expr, str):
        bone, _, end = expr.rpartition(":")
        if end not in ("head", "tail"):
            raise BoneMapError(f"landmark expression {expr!r} must end in ':head' or ':tail'")
        return np.asarray(point(bone, end), dtype=float)
    if "ground" in expr:
        p = eval_landmark(expr["ground"], point, ground_z).copy()
        p[2] = ground_z
        return p
    if "mid" in expr:
        return np.mean([eval_landmark(e, point, ground_z) for e in expr["mid"]], axis=0)
    if "lerp" in expr:
        a, b, t = expr["lerp"]
        pa, pb = eval_landmark(a, point, ground_z), eval_landmark(b, point, ground_z)
        return pa + float(t) * (pb - pa)
    raise BoneMapError(f"unknown landmark expression {expr!r}")


def detect_preset(bone_names: Iterable[str]) -> str | None:
    """Key of the first preset whose required bones all exist, else ``None``."""
    names = set(bone_names)
    for key in ("RIGIFY_GENERATED", "RIGIFY_METARIG", "MIXAMO", "AUTO_RIG_PRO"):
        if not missing_bones(load_preset(key), names):
            return key
    return None


# --- name-pattern detector for rigs without a preset ---------------------------------------

_ROLE_PATTERNS: dict[str, tuple[str, ...]] = {
    # role -> regexes matched against the normalised, side-stripped name (first match wins)
    "pelvis": (r"^(hips?|pelvis|root_?hips?)$",),
    "abdomen": (r"^(spine|spine_?0*1|lowerback|abdomen|abdomen_?lower)$",),
    "thorax": (r"^(spine_?0*2|spine1|chest|chest_?lower|upperback|thorax)$",),
    "neck": (r"^(neck|neck_?0*1|neck_?lower|neck_?twist_?0*1)$",),
    "headbone": (r"^head$",),
    "upper_arm": (r"^(upper_?arm|arm|up_?arm|shldr)$",),
    "forearm": (r"^(fore_?arm|lower_?arm|elbow)$",),
    "hand": (r"^(hand|wrist)$",),
    "thigh": (r"^(thigh|up_?leg|upper_?leg|femur)$",),
    "shank": (r"^(shin|calf|leg|lower_?leg|knee)$",),
    "foot": (r"^(foot|ankle)$",),
    "toe": (r"^(toe_?base|toes?|toe_?0|ball)$",),
}
_SIDE_RE = (
    (re.compile(r"^(left[_.]?|l[_.])(?=[a-z])"), re.compile(r"^(right[_.]?|r[_.])(?=[a-z])")),
    (re.compile(r"[_.](left|l)$"), re.compile(r"[_.](right|r)$")),
)


def _normalise(name: str) -> tuple[str, str | None]:
    """(role-comparable name, side "l"/"r"/None) of a bone name: prefix, case and side stripped."""
    n = name.rsplit(":", 1)[-1]  # "mixamorig:LeftArm" -> "LeftArm"
    n = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", n).lower().replace(" ", "_")  # camelCase
    # Prefixes of rig families; VRoid marks the centre line (J_Bip_C_Hips) as sides are marked.
    n = re.sub(r"^(def|org|bip0*1|cc_base|mixamorig\d*|j_bip_c|j_bip)[_.-]", "", n)
    # DAZ Genesis splits a limb into a bend and a twist bone: the bend bone carries the joint.
    n = re.sub(r"_bend$", "", n)
    for left, right in _SIDE_RE:
        if left.search(n):
            return left.sub("", n).strip("_."), "l"
        if right.search(n):
            return right.sub("", n).strip("_."), "r"
    return n.strip("_."), None


def detect_by_names(bone_names: Iterable[str]) -> dict[str, Any]:
    """Build a bone map from name patterns: Mixamo without its prefix, Unreal, Character
    Creator (``CC_Base_``), VRoid/VRM (``J_Bip_``), DAZ Genesis (``lThighBend``), 3ds Max Biped
    (``Bip01 L Thigh``), BVH-style and generic ``_L``/``.L`` names.

    Joints are bone heads; limb ends are tails; toe and heel are dropped onto the ground, the heel
    extrapolated behind the ankle from the toe (a foot without a heel bone). Raises
    :class:`BoneMapError` listing the roles no bone matched.
    """
    roles: dict[tuple[str, str | None], str] = {}
    for name in bone_names:
        base, side = _normalise(name)
        for role, pats in _ROLE_PATTERNS.items():
            if (role, side) not in roles and any(re.match(p, base) for p in pats):
                roles[(role, side)] = name
                break
    need = [("pelvis", None)] + [(r, s) for r in ("thigh", "shank", "foot") for s in ("l", "r")]
    lacking = [f"{r}{'_' + s if s else ''}" for r, s in need if (r, s) not in roles]
    if lacking:
        raise BoneMapError(f"no bone matches the role(s): {', '.join(lacking)}")

    def get(role: str, side: str | None = None) -> str | None:
        return roles.get((role, side))

    bodies: dict[str, str] = {"pelvis": get("pelvis")}  # type: ignore[dict-item]
    abdomen = get("abdomen") or get("thorax")
    thorax = get("thorax") or abdomen
    neck = get("neck") or get("headbone")
    lm: dict[str, Expr] = {}
    for s in ("l", "r"):
        for body, role in (("thigh", "thigh"), ("shank", "shank"), ("foot", "foot"),
                           ("upper_arm", "upper_arm"), ("forearm", "forearm"), ("hand", "hand")):  # fmt: skip
            if get(role, s):
                bodies[f"{body}_{s}"] = get(role, s)  # type: ignore[assignment]
        foot = get("foot", s)
        toe = f"{get('toe', s)}:tail" if get("toe", s) else f"{foot}:tail"
        lm |= {
            f"hip_{s}": f"{get('thigh', s)}:head",
            f"knee_{s}": f"{get('shank', s)}:head",
            f"ankle_{s}": f"{foot}:head",
            f"toe_{s}": {"ground": toe},
            f"heel_{s}": {"ground": {"lerp": [toe, f"{foot}:head", 1.3]}},
        }
        ua, fa, hand = get("upper_arm", s), get("forearm", s), get("hand", s)
        if ua and fa and hand:
            lm |= {
                f"shoulder_{s}": f"{ua}:head",
                f"elbow_{s}": f"{fa}:head",
                f"wrist_{s}": f"{hand}:head",
                f"hand_end_{s}": f"{hand}:tail",
            }
    if abdomen and thorax and neck and abdomen != thorax:
        bodies |= {"abdomen": abdomen, "thorax": thorax, "head": neck}
        lm |= {"lumbar": f"{abdomen}:head", "thorax": f"{thorax}:head", "neck": f"{neck}:head"}
        top = get("headbone") or neck
        lm["head_top"] = f"{top}:tail"
    lm["pelvis"] = {"mid": [f"{get('thigh', 'l')}:head", f"{get('thigh', 'r')}:head"]}
    return {"name": "Detected from bone names", "bodies": bodies, "landmarks": lm}


def rebind(bonemap: dict[str, Any], body: str, bone: str) -> dict[str, Any]:
    """A copy of ``bonemap`` with ``body`` driven by ``bone``; landmark expressions that read the
    old bone read the new one instead (so an edited map stays self-consistent)."""
    old = bonemap["bodies"].get(body)
    out = json.loads(json.dumps(bonemap))
    out["bodies"][body] = bone
    if not old or old == bone:
        return out

    def sub(e: Any) -> Any:
        if isinstance(e, str):
            name, sep, end = e.rpartition(":")
            return f"{bone}{sep}{end}" if name == old else e
        if isinstance(e, list):
            return [sub(x) for x in e]
        if isinstance(e, dict):
            return {k: sub(v) for k, v in e.items()}
        return e

    out["landmarks"] = {k: sub(v) for k, v in out["landmarks"].items()}
    out["name"] = f"{bonemap.get('name', 'map')} (edited)"
    return out
