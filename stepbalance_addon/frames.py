"""Frame conversions between the solver world and a Blender armature, in numpy (no bpy).

Spaces:

- *solver world*: metres, Z up, ground z = 0, the character facing +X with its left toward +Y.
- *Blender world*: the scene's world space (Blender units; ``unit_scale`` metres per unit).
- *armature space*: the armature object's local space (``Bone.matrix_local``, ``PoseBone.matrix``),
  mapped to Blender world by the object's ``matrix_world`` (e.g. an FBX import at scale 0.01,
  rotated 180 degrees about Z).

The map armature space -> solver world is a similarity ``X = S @ A`` (uniform scale, rotation,
translation): ``A`` the object's world matrix and ``S`` the fixed world -> solver map found from the
rest-pose landmarks (facing from the hips, origin on the ground below the pelvis).
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

UP = np.array([0.0, 0.0, 1.0])


def similarity_parts(M: np.ndarray, what: str = "matrix") -> tuple[float, np.ndarray, np.ndarray]:
    """(uniform scale, rotation 3x3, translation) of a 4x4 similarity; refuses shear/non-uniform."""
    L = np.asarray(M, float)[:3, :3]
    scales = np.linalg.norm(L, axis=0)
    k = float(scales.mean())
    if k <= 0 or np.ptp(scales) > 1e-4 * k:
        raise ValueError(
            f"{what} has non-uniform scale {tuple(round(s, 5) for s in scales)}: "
            "apply the scale (Ctrl+A > Scale) or make it uniform"
        )
    R = L / k
    if np.linalg.det(R) < 0:
        raise ValueError(f"{what} is mirrored (negative scale): apply the scale first")
    return k, R, np.asarray(M, float)[:3, 3].copy()


def compose(k: float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 matrix ``p -> k R p + t``."""
    M = np.eye(4)
    M[:3, :3] = k * R
    M[:3, 3] = t
    return M


def world_to_solver(
    hip_l: np.ndarray, hip_r: np.ndarray, pelvis: np.ndarray, ground_z: float, unit_scale: float
) -> np.ndarray:
    """4x4 similarity Blender world -> solver world from rest-pose points (Blender world).

    Facing: the character's left is ``hip_l - hip_r`` projected on the ground plane, forward is
    ``left x up``. The solver origin is the ground point under the pelvis. Blender world must be Z
    up (the character stands on the XY plane); ``unit_scale`` is metres per Blender unit.
    """
    left = np.asarray(hip_l, float) - np.asarray(hip_r, float)
    left[2] = 0.0
    n = np.linalg.norm(left)
    if n < 1e-9:
        raise ValueError("the hips are on top of each other: cannot tell which way the rig faces")
    left /= n
    fwd = np.cross(left, UP)
    # Rows are the solver axes expressed in Blender world: R maps world vectors to solver vectors.
    R = np.vstack([fwd, left, UP])
    origin = np.array([pelvis[0], pelvis[1], ground_z], float)
    return compose(unit_scale, R, -unit_scale * R @ origin)


def invert_similarity(M: np.ndarray) -> np.ndarray:
    k, R, t = similarity_parts(M)
    return compose(1.0 / k, R.T, -(R.T @ t) / k)


def rigid(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(..., 4, 4) rigid transforms from (..., 3, 3) rotations and (..., 3) translations."""
    shape = R.shape[:-2]
    M = np.zeros((*shape, 4, 4))
    M[..., :3, :3] = R
    M[..., :3, 3] = p
    M[..., 3, 3] = 1.0
    return M


def rigid_inv(M: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4) (cheaper and exacter than a general inverse)."""
    out = np.zeros_like(M)
    Rt = np.swapaxes(M[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, M[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def needed_bones(bones: list["BoneInfo"]) -> np.ndarray:
    """Mask of mapped bones and their ancestors: the only bones whose pose the bake needs."""
    need = np.zeros(len(bones), dtype=bool)
    for j, b in enumerate(bones):
        if b.body >= 0:
            k = j
            while k >= 0 and not need[k]:
                need[k] = True
                k = bones[k].parent
    return need


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions w x y z -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, float)
    flat = q.reshape(-1, 4)
    return Rotation.from_quat(flat[:, [1, 2, 3, 0]]).as_matrix().reshape((*q.shape[:-1], 3, 3))


# --- resampling -----------------------------------------------------------------------------


def frame_times(duration_s: float, fps: float) -> np.ndarray:
    """Times (s, from the bake's first frame) of every whole scene frame within ``duration_s``."""
    n = int(np.floor(duration_s * fps + 1e-6)) + 1
    return np.arange(n) / fps


def resample_linear(time: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` (T, ...) sampled at ``time`` (T,) onto ``t`` (N,)."""
    t = np.clip(t, time[0], time[-1])
    i = np.clip(np.searchsorted(time, t, side="right") - 1, 0, len(time) - 2)
    w = ((t - time[i]) / (time[i + 1] - time[i])).reshape((-1,) + (1,) * (values.ndim - 1))
    return values[i] * (1.0 - w) + values[i + 1] * w


def resample_quat(time: np.ndarray, quat: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised-lerp resampling of unit quaternions (T, ..., 4); hemisphere-consistent.

    At 100 Hz neighbouring samples differ by well under a degree, where nlerp and slerp agree to
    ~1e-6 rad, so the cheaper nlerp is used.
    """
    q = np.array(quat, float)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    r = resample_linear(time, q, t)
    return r / np.linalg.norm(r, axis=-1, keepdims=True)


# --- bones ----------------------------------------------------------------------------------


@dataclass
class BoneInfo:
    """What the pose maths needs of one bone (all matrices in armature space).

    Attributes:
        name: Bone name.
        parent: Index of the parent in the same list (parents come first), or -1.
        rest: ``Bone.matrix_local`` (4x4, unscaled rest matrix).
        body: Index of the solver body driving the bone, or -1 for an unmapped bone.
        basis: The bone's current ``matrix_basis`` (kept for unmapped bones during the bake).
        connected: ``use_connect``: location channels are ignored by Blender.
    """

    name: str
    parent: int
    rest: np.ndarray
    body: int
    basis: np.ndarray
    connected: bool


def bone_pose_matrices(
    bones: list[BoneInfo],
    X: np.ndarray,
    body_rot: np.ndarray,
    body_pos: np.ndarray,
    body_rest: np.ndarray,
) -> np.ndarray:
    """Armature-space pose matrices (N, nbones, 4, 4) of every bone for N frames.

    A mapped bone moves rigidly with its body: in the solver world the body's motion since the
    rest pose is ``G = T(p) R T(-p_rest)`` (body frames are world-aligned at rest), so the bone's
    pose is ``X^-1 G X rest``. Unmapped bones keep their basis relative to their parent.

    Args:
        bones: In hierarchy order (parents first).
        X: Similarity armature space -> solver world (4x4).
        body_rot: (N, B, 3, 3) body world rotations (solver world).
        body_pos: (N, B, 3) body origins (m, solver world).
        body_rest: (B, 3) body origins at rest (m, solver world).
    """
    Xi = invert_similarity(X)
    N = body_rot.shape[0]
    G = rigid(body_rot, body_pos - np.einsum("nbij,bj->nbi", body_rot, body_rest))
    need = needed_bones(bones)
    out = np.zeros((N, len(bones), 4, 4))
    for j, b in enumerate(bones):
        if not need[j]:
            continue  # leaves below unmapped bones: not keyed, not needed
        if b.body >= 0:
            out[:, j] = Xi @ G[:, b.body] @ X @ b.rest
        elif b.parent >= 0:
            rel = rigid_inv(bones[b.parent].rest) @ b.rest
            out[:, j] = out[:, b.parent] @ (rel @ b.basis)
        else:
            out[:, j] = b.rest @ b.basis
    return out


def pose_to_basis(bones: list[BoneInfo], pose: np.ndarray) -> np.ndarray:
    """``matrix_basis`` (N, nbones, 4, 4) giving the armature-space ``pose`` matrices.

    Assumes Blender's default inheritance (inherit rotation, full scale, local location):
    ``pose = pose_parent @ (rest_parent^-1 rest) @ basis``. Only bones of
    :func:`needed_bones` are computed (the others are left zero).
    """
    basis = np.zeros_like(pose)
    for j in np.flatnonzero(needed_bones(bones)):
        b = bones[j]
        if b.parent >= 0:
            rel = rigid_inv(bones[b.parent].rest) @ b.rest
            basis[:, j] = rigid_inv(rel) @ rigid_inv(pose[:, b.parent]) @ pose[:, j]
        else:
            basis[:, j] = rigid_inv(b.rest) @ pose[:, j]
    return basis


def body_motion_from_pose(
    bones: list[BoneInfo], pose: np.ndarray, X: np.ndarray, body_rest: np.ndarray, nbodies: int
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`bone_pose_matrices` for one frame: (B,3,3) rotations, (B,3) origins.

    ``pose`` is (nbones, 4, 4) armature-space pose matrices; bodies without a bone get identity at
    their rest origin (the caller fills them from their parents if it needs to).
    """
    Xi = invert_similarity(X)
    rot = np.tile(np.eye(3), (nbodies, 1, 1))
    pos = np.array(body_rest, float)
    for j, b in enumerate(bones):
        if b.body >= 0:
            G = X @ pose[j] @ np.linalg.inv(b.rest) @ Xi
            rot[b.body] = G[:3, :3]
            pos[b.body] = G[:3, :3] @ body_rest[b.body] + G[:3, 3]
    return rot, pos


# --- channels -------------------------------------------------------------------------------


def continuous_quat(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so consecutive quaternions (N, ..., 4) lie in one hemisphere."""
    q = np.array(q, float)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    return q


def rotation_channels(R: np.ndarray | Rotation, mode: str) -> tuple[str, np.ndarray]:
    """(data path suffix, (N, k) values) for rotations (N, 3, 3) in a Blender rotation mode.

    ``mode`` is ``QUATERNION`` (w x y z), ``AXIS_ANGLE`` (angle x y z) or an Euler order such as
    ``XYZ``: Blender's ``XYZ`` applies X first, i.e. ``R = Rz Ry Rx`` (scipy's extrinsic "xyz").
    Euler angles are unwrapped over time so the curves have no 2 pi jumps. ``R`` may be a scipy
    ``Rotation`` already (batching ``from_matrix`` over all bones saves most of the time).
    """
    rot = R if isinstance(R, Rotation) else Rotation.from_matrix(R)
    if mode == "QUATERNION":
        xyzw = rot.as_quat()
        return "rotation_quaternion", continuous_quat(xyzw[:, [3, 0, 1, 2]])
    if mode == "AXIS_ANGLE":
        rv = rot.as_rotvec()
        ang = np.linalg.norm(rv, axis=1)
        axis = np.where(ang[:, None] > 1e-12, rv / np.maximum(ang, 1e-12)[:, None], [0.0, 1.0, 0.0])
        return "rotation_axis_angle", np.column_stack([ang, axis])
    if len(mode) == 3 and set(mode) == set("XYZ"):
        ang = rot.as_euler(mode.lower())  # angles in the order of the letters
        xyz = np.empty_like(ang)
        for i, axis in enumerate(mode):
            xyz[:, "XYZ".index(axis)] = ang[:, i]
        return "rotation_euler", np.unwrap(xyz, axis=0)
    raise ValueError(f"unsupported rotation mode {mode!r}")
