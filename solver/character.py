"""Build the character's MuJoCo model (MJCF, in code) from a :class:`~.skeleton.Skeleton`.

Topology (fixed; the skeleton supplies the geometry)::

    pelvis (free joint "root")
    ├── abdomen (lumbar: 3 hinges) ── thorax (thorax: 3) ─┬─ head (neck: 3)
    │                                                    ├─ upper_arm_l (shoulder_l: 3) ─ forearm_l (elbow_l: 1) ─ hand_l (welded)
    │                                                    └─ upper_arm_r ...
    ├── thigh_l (hip_l: 3) ── shank_l (knee_l: 1) ── foot_l (ankle_l: pitch, roll)
    └── thigh_r ...

Frames: every body frame is parallel to the world frame in the rest pose (``qpos0``) with its
origin at the joint centre; a 3-DOF joint is three hinges about the body's z, x and y axes, applied
in that order (intrinsic ZXY), so a body's rotation relative to its parent is
``Rz(q_z) Rx(q_x) Ry(q_y)``. Sign conventions in the default (legs down) rest pose: trunk and neck
``_y`` > 0 bends forward; hip ``_y`` < 0 flexes the hip (thigh forward); knee and elbow angles are
flexion (>= 0); ankle ``_y`` > 0 is plantar flexion (toes down). Hinge axes of the elbows and knees
are derived from the limb direction, so a T-pose rest is handled too.

Masses, centres of mass and inertias come from the de Leva (1996) table scaled to the skeleton's
mass and segment lengths. MuJoCo's own contact is disabled: ground contact is the controller's
business (planted feet are kinematic constraints, the ground reaction follows from the dynamics).
"""

from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from .anthropometry import segment_inertia
from .errors import InvalidInputError
from .skeleton import SIDES, Skeleton, default_skeleton

TIMESTEP_S = 0.01


@dataclass(frozen=True)
class _BodySpec:
    name: str
    parent: str | None
    joint: str  # landmark at the joint centre (the body frame's origin)
    group: str | None  # joint-group name, None for welded bodies
    kind: str  # "free", "ball3", "hinge_flex", "ankle", "weld"
    segment: str  # de Leva segment key
    seg_from: str
    seg_to: str


def _body_specs() -> list[_BodySpec]:
    specs = [
        _BodySpec("pelvis", None, "pelvis", "root", "free", "lower_trunk", "lumbar", "pelvis"),
        _BodySpec(
            "abdomen", "pelvis", "lumbar", "lumbar", "ball3", "middle_trunk", "thorax", "lumbar"
        ),
        _BodySpec(
            "thorax", "abdomen", "thorax", "thorax", "ball3", "upper_trunk", "neck", "thorax"
        ),
        _BodySpec("head", "thorax", "neck", "neck", "ball3", "head", "head_top", "neck"),
    ]
    for s in SIDES:
        specs += [
            _BodySpec(f"upper_arm_{s}", "thorax", f"shoulder_{s}", f"shoulder_{s}", "ball3",
                      "upper_arm", f"shoulder_{s}", f"elbow_{s}"),
            _BodySpec(f"forearm_{s}", f"upper_arm_{s}", f"elbow_{s}", f"elbow_{s}", "hinge_flex",
                      "forearm", f"elbow_{s}", f"wrist_{s}"),
            _BodySpec(f"hand_{s}", f"forearm_{s}", f"wrist_{s}", None, "weld",
                      "hand", f"wrist_{s}", f"hand_end_{s}"),
            _BodySpec(f"thigh_{s}", "pelvis", f"hip_{s}", f"hip_{s}", "ball3",
                      "thigh", f"hip_{s}", f"knee_{s}"),
            _BodySpec(f"shank_{s}", f"thigh_{s}", f"knee_{s}", f"knee_{s}", "hinge_flex",
                      "shank", f"knee_{s}", f"ankle_{s}"),
            _BodySpec(f"foot_{s}", f"shank_{s}", f"ankle_{s}", f"ankle_{s}", "ankle",
                      "foot", f"heel_{s}", f"toe_{s}"),
        ]  # fmt: skip
    return specs


BODY_SPECS = _body_specs()

# Anatomical ranges (rad) of the left side / axial joints about the rest-frame axes; the right
# side mirrors the x and z ranges. Shoulders are left wide because rigs rest in A- or T-poses.
_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "lumbar": {"z": (-0.5, 0.5), "x": (-0.45, 0.45), "y": (-0.4, 0.9)},
    "thorax": {"z": (-0.5, 0.5), "x": (-0.45, 0.45), "y": (-0.4, 0.9)},
    "neck": {"z": (-1.2, 1.2), "x": (-0.7, 0.7), "y": (-0.8, 0.9)},
    "shoulder": {"z": (-3.1, 3.1), "x": (-3.1, 3.1), "y": (-3.1, 3.1)},
    "hip": {"z": (-0.7, 0.7), "x": (-0.45, 0.9), "y": (-2.0, 0.45)},
    "elbow": {"flex": (0.0, 2.6)},
    "knee": {"flex": (0.0, 2.6)},
    # Roll (x): inversion (the sole turned inward: the left foot's x < 0) 0.5 rad (29 deg),
    # eversion 0.3 (17 deg); reported ranges run to 35 and 15-21 deg. A side step's stance and
    # swing ankles both invert (docs/measured.md, *The ankle's roll*).
    "ankle": {"y": (-0.6, 0.8), "x": (-0.5, 0.3)},
}
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def _joint_range(group: str, axis: str) -> tuple[float, float]:
    base, _, side = group.partition("_")
    lo, hi = _RANGES[base][axis]
    if side == "r" and axis in ("x", "z"):
        lo, hi = -hi, -lo
    return lo, hi


@dataclass(frozen=True)
class Foot:
    """A foot's sole: a box whose bottom face is the contact patch.

    Attributes:
        side: ``"l"`` or ``"r"``.
        body: MuJoCo body id of the foot.
        site: Site id at the sole centre (the contact frame).
        corners_body: (4, 3) sole corners (m) in the foot body frame, counter-clockwise from above.
    """

    side: str
    body: int
    site: int
    corners_body: np.ndarray


@dataclass
class Character:
    """A character's MuJoCo model and the metadata the controllers need.

    Attributes:
        model: The compiled model (``model.opt.timestep`` is the control step).
        xml: The self-contained MJCF it was compiled from.
        skeleton: The description it was built from.
        groups: Joint-group name -> dof indices (``"root"`` is the free joint's 6 dofs).
        dof_names: Name of each dof (hinge joint names; ``root_*`` for the free joint).
        feet: ``"l"``/``"r"`` -> :class:`Foot`.
    """

    model: mujoco.MjModel
    xml: str
    skeleton: Skeleton
    groups: dict[str, list[int]]
    dof_names: list[str]
    feet: dict[str, Foot]
    body_names: list[str] = field(default_factory=list)

    @property
    def total_mass(self) -> float:
        return float(self.model.body_subtreemass[1])

    @property
    def nv(self) -> int:
        return self.model.nv

    def body_id(self, name: str) -> int:
        """Body id of ``name``, or an error that lists the valid names."""
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise InvalidInputError(
                f"unknown body {name!r}; valid bodies: {', '.join(self.body_names)}"
            )
        return bid

    def dofs(self, *group_prefixes: str) -> list[int]:
        """Dof indices of every group whose name starts with one of ``group_prefixes``."""
        out: list[int] = []
        for g, idx in self.groups.items():
            if any(g.startswith(p) for p in group_prefixes):
                out += idx
        return sorted(out)


def _fmt(v: np.ndarray | float) -> str:
    return " ".join(f"{x:.9g}" for x in np.ravel(v))


def _flex_axis(long_dir: np.ndarray, group: str) -> np.ndarray:
    """Flexion axis of an elbow or knee: orthogonal to the limb and to the facing direction."""
    fwd = np.array([1.0, 0.0, 0.0])
    axis = np.cross(fwd, long_dir) if group.startswith("knee") else np.cross(long_dir, fwd)
    n = np.linalg.norm(axis)
    if n < 1e-6:
        raise InvalidInputError(
            f"{group}: limb points along the facing direction; cannot place hinge"
        )
    return axis / n


def build_mjcf(skeleton: Skeleton) -> str:
    """The character's MJCF as a self-contained string."""
    lm = skeleton.landmarks
    specs = BODY_SPECS
    children: dict[str | None, list[_BodySpec]] = {}
    for sp in specs:
        children.setdefault(sp.parent, []).append(sp)

    def inertial(sp: _BodySpec) -> str:
        seg = segment_inertia(
            sp.segment, lm[sp.seg_from], lm[sp.seg_to], skeleton.mass_kg, skeleton.sex
        )
        I = seg.inertia_world
        full = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
        pos = seg.com_world - lm[sp.joint]
        return f'<inertial pos="{_fmt(pos)}" mass="{seg.mass:.9g}" fullinertia="{_fmt(full)}"/>'

    def joints(sp: _BodySpec) -> str:
        if sp.kind == "free":
            return '<freejoint name="root"/>'
        if sp.kind == "weld":
            return ""
        if sp.kind == "ball3":
            out = []
            for ax in ("z", "x", "y"):
                lo, hi = _joint_range(sp.group, ax)
                out.append(
                    f'<joint name="{sp.group}_{ax}" type="hinge" axis="{_fmt(_AXES[ax])}" '
                    f'range="{lo:.4g} {hi:.4g}"/>'
                )
            return "".join(out)
        if sp.kind == "hinge_flex":
            long_dir = lm[sp.seg_to] - lm[sp.seg_from]
            axis = _flex_axis(long_dir / np.linalg.norm(long_dir), sp.group)
            lo, hi = _RANGES[sp.group.split("_")[0]]["flex"]
            return f'<joint name="{sp.group}" type="hinge" axis="{_fmt(axis)}" range="{lo} {hi}"/>'
        if sp.kind == "ankle":
            out = []
            for ax in ("y", "x"):
                lo, hi = _joint_range(sp.group, ax)
                out.append(
                    f'<joint name="{sp.group}_{ax}" type="hinge" axis="{_fmt(_AXES[ax])}" '
                    f'range="{lo:.4g} {hi:.4g}"/>'
                )
            return "".join(out)
        raise AssertionError(sp.kind)

    def geoms(sp: _BodySpec) -> str:
        o = lm[sp.joint]
        if sp.segment == "foot":
            s = sp.name[-1]
            heel, toe = lm[f"heel_{s}"], lm[f"toe_{s}"]
            top = lm[f"ankle_{s}"][2]
            bottom = min(heel[2], toe[2])
            half = np.array([(toe[0] - heel[0]) / 2, skeleton.foot_width_m / 2, (top - bottom) / 2])
            centre = np.array([(toe[0] + heel[0]) / 2, (toe[1] + heel[1]) / 2, (top + bottom) / 2])
            sole = np.array([centre[0], centre[1], bottom]) - o
            corners = [
                (-1, -1), (1, -1), (1, 1), (-1, 1)
            ]  # fmt: skip
            sites = "".join(
                f'<site name="{sp.name}_corner{i}" pos="'
                f'{_fmt(sole + np.array([cx * half[0], cy * half[1], 0.0]))}" size="0.005"/>'
                for i, (cx, cy) in enumerate(corners)
            )
            return (
                f'<geom name="{sp.name}_sole" type="box" pos="{_fmt(centre - o)}" size="{_fmt(half)}"/>'
                f'<site name="{sp.name}_sole" pos="{_fmt(sole)}" size="0.01"/>' + sites
            )
        a, b = lm[sp.seg_from] - o, lm[sp.seg_to] - o
        radius = (
            {"lower_trunk": 0.1, "middle_trunk": 0.1, "upper_trunk": 0.11, "head": 0.09}.get(
                sp.segment, 0.04
            )
            * skeleton.height_m
            / 1.7
        )
        if sp.segment == "head":
            # The head's capsule spans the neck to the crown, its caps included: from the
            # landmarks themselves it reached 9 cm above the crown and 9 cm below the neck, to
            # the shoulders' height, where a raised upper arm met it.
            u = (b - a) / np.linalg.norm(b - a)
            inset = min(radius, 0.5 * float(np.linalg.norm(b - a)) - 1e-3)
            a, b = a + inset * u, b - inset * u
        return (
            f'<geom name="{sp.name}_geom" type="capsule" fromto="{_fmt(a)} {_fmt(b)}" '
            f'size="{radius:.4g}"/>'
        )

    def body(sp: _BodySpec) -> str:
        parent_origin = lm[specs_by_name[sp.parent].joint] if sp.parent else np.zeros(3)
        pos = lm[sp.joint] - parent_origin
        inner = inertial(sp) + joints(sp) + geoms(sp)
        inner += "".join(body(c) for c in children.get(sp.name, []))
        return f'<body name="{sp.name}" pos="{_fmt(pos)}">{inner}</body>'

    specs_by_name = {sp.name: sp for sp in specs}
    world = "".join(body(c) for c in children[None])
    name = quoteattr(skeleton.name)
    return (
        f"<mujoco model={name}>"
        '<compiler angle="radian" inertiafromgeom="false" autolimits="true"/>'
        f'<option timestep="{TIMESTEP_S}" gravity="0 0 -9.81"><flag contact="disable"/></option>'
        '<default><geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/></default>'
        '<worldbody><geom name="ground" type="plane" size="5 5 0.1" rgba="0.3 0.35 0.3 1"/>'
        f"{world}</worldbody></mujoco>"
    )


def build_character(skeleton: Skeleton) -> Character:
    """Compile the character described by ``skeleton``."""
    xml = build_mjcf(skeleton)
    return character_from_xml(xml, skeleton)


def character_from_xml(xml: str, skeleton: Skeleton) -> Character:
    """Wrap an MJCF produced by :func:`build_mjcf` (e.g. read back from a motion file)."""
    model = mujoco.MjModel.from_xml_string(xml)
    groups: dict[str, list[int]] = {"root": list(range(6))}
    dof_names = ["root_x", "root_y", "root_z", "root_rx", "root_ry", "root_rz"]
    for j in range(1, model.njnt):
        jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        dof = int(model.jnt_dofadr[j])
        group = jname.rsplit("_", 1)[0] if jname.endswith(("_x", "_y", "_z")) else jname
        groups.setdefault(group, []).append(dof)
        dof_names.append(jname)
    feet = {}
    for s in SIDES:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"foot_{s}")
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"foot_{s}_sole")
        corners = np.array(
            [
                model.site_pos[
                    mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"foot_{s}_corner{i}")
                ]
                for i in range(4)
            ]
        )
        feet[s] = Foot(s, bid, site, corners)
    body_names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)
    ]
    return Character(model, xml, skeleton, groups, dof_names, feet, body_names)


def default_character() -> Character:
    """The bundled 1.70 m, 60 kg default character."""
    return build_character(default_skeleton())
