"""Convert between the model's joint coordinates and per-body rotations.

Every body frame is parallel to the world in the rest pose, so a body's *local rotation* — its
orientation relative to its parent, both expressed in rest-pose (world-aligned) axes — is the
product of its hinges: ``Rz Rx Ry`` for 3-DOF joints, ``Ry Rx`` for the ankles, one rotation about
the flexion axis for elbows and knees, identity for the welded hands. The root's pose is its
position (m) and orientation in the world. This is the seam the Blender add-on uses to turn bone
rotations into ``qpos`` and back.
"""

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from .character import BODY_SPECS, Character
from .errors import InvalidInputError


def _hinge_dofs(character: Character, body: str) -> list[tuple[int, np.ndarray]]:
    """(qpos address, axis) of each hinge of ``body``, in application order."""
    m = character.model
    bid = character.body_id(body)
    out = []
    for j in range(m.body_jntadr[bid], m.body_jntadr[bid] + m.body_jntnum[bid]):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            out.append((int(m.jnt_qposadr[j]), m.jnt_axis[j].copy()))
    return out


def local_rotations(character: Character, qpos: np.ndarray) -> dict[str, Rotation]:
    """Body name -> local rotation for every non-root body of ``qpos``."""
    out = {}
    for sp in BODY_SPECS[1:]:
        r = Rotation.identity()
        for adr, axis in _hinge_dofs(character, sp.name):
            r = r * Rotation.from_rotvec(axis * qpos[adr])
        out[sp.name] = r
    return out


def qpos_from_pose(
    character: Character,
    root_position: np.ndarray,
    root_rotation: Rotation,
    rotations: dict[str, Rotation],
) -> np.ndarray:
    """Joint coordinates closest to the given root pose and body local rotations.

    Bodies missing from ``rotations`` keep their rest orientation. A rotation a joint cannot make
    exactly (an elbow twisted off its hinge axis, an ankle yaw) is projected onto the joint's
    degrees of freedom; angles are not clipped to the joint ranges.
    """
    m = character.model
    qpos = m.qpos0.copy()
    qpos[0:3] = root_position
    x, y, z, w = root_rotation.as_quat()
    qpos[3:7] = (w, x, y, z)
    for name, rot in rotations.items():
        hinges = _hinge_dofs(character, name)
        if not hinges:
            continue
        if len(hinges) == 3:  # z, x, y
            angles = rot.as_euler("ZXY")
        elif len(hinges) == 2:  # ankle: y, x (yaw dropped)
            angles = rot.as_euler("YXZ")[:2]
        else:
            axis = hinges[0][1]
            rv = rot.as_rotvec()
            angles = [float(rv @ axis)]
        for (adr, _), a in zip(hinges, angles, strict=True):
            qpos[adr] = a
    return qpos


def check_qpos(character: Character, qpos: np.ndarray) -> np.ndarray:
    """Validate a ``qpos`` vector's shape and values; returns it as a float array."""
    q = np.asarray(qpos, dtype=float)
    if q.shape != (character.model.nq,):
        raise InvalidInputError(f"qpos must have shape ({character.model.nq},), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InvalidInputError("qpos contains NaN or infinite values")
    return q
