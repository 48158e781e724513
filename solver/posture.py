"""Posture: the reference standing pose and the PD joint torques that hold it.

PD torques act on the hinges only (the free root has no actuator):
``tau_j = Kp_j (q_ref_j - q_j) - Kd_j qvel_j``. Gains scale with the load each joint carries, so
a child-sized or a large character gets proportionate stiffness: for a leg joint the load is the
whole body (mass ``m``, CoM height ``d`` above the joint); for any other joint it is the subtree it
moves (its mass and the distance of its CoM from the joint). Then

    Kp_j = kappa_j m g d,   Kd_j = 2 zeta sqrt(Kp_j m d^2),

with ``kappa`` the stiffness relative to the gravitational toppling stiffness and ``zeta`` the
damping ratio. In double support the two legs act in parallel, so a leg ``kappa`` of 1 gives the
body twice its toppling stiffness. A hip carries the upper body (everything but the legs).
"""

from dataclasses import dataclass, field

import mujoco
import numpy as np

from .character import Character
from .dynamics import GRAVITY
from .support import sole_corners_world

#: Relative stiffness by joint-group prefix (see the module docstring). The trunk is stiff (people
#: hold the spine nearly straight and bend at the hips when pushed); the hips are compliant.
DEFAULT_KAPPA = {
    "hip": 1.5,
    "knee": 3.0,
    "ankle": 4.0,
    "lumbar": 30.0,
    "thorax": 30.0,
    "neck": 10.0,
    "shoulder": 3.0,
    "elbow": 3.0,
}


@dataclass(frozen=True)
class PDGains:
    """Per-dof PD gains (N m/rad, N m s/rad); zero on the root's six dofs."""

    kp: np.ndarray
    kd: np.ndarray
    kappa: dict[str, float] = field(default_factory=dict)
    zeta: float = 1.0


def pd_gains(
    character: Character,
    qpos_ref: np.ndarray,
    kappa: dict[str, float] | None = None,
    zeta: float = 1.0,
) -> PDGains:
    """Gains from the loads of the reference pose ``qpos_ref``."""
    kappa = {**DEFAULT_KAPPA, **(kappa or {})}
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos_ref
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    total = float(m.body_subtreemass[0])
    com = d.subtree_com[0]
    legs = [character.body_id(f"thigh_{s}") for s in "lr"]
    m_up = total - sum(float(m.body_subtreemass[b]) for b in legs)
    com_up = (total * com - sum(m.body_subtreemass[b] * d.subtree_com[b] for b in legs)) / m_up
    kp = np.zeros(m.nv)
    kd = np.zeros(m.nv)
    for j in range(1, m.njnt):
        dof = int(m.jnt_dofadr[j])
        body = int(m.jnt_bodyid[j])
        group = character.dof_names[dof]
        key = next(k for k in kappa if group.startswith(k))
        anchor = d.xanchor[j]
        if key == "hip":
            mass, lever = m_up, float(np.linalg.norm(com_up - anchor))
        elif key in ("knee", "ankle"):
            mass, lever = total, float(com[2] - anchor[2])
        else:
            mass = float(m.body_subtreemass[body])
            lever = float(np.linalg.norm(d.subtree_com[body] - anchor))
        lever = max(lever, 0.05)
        kp[dof] = kappa[key] * mass * GRAVITY * lever
        kd[dof] = 2.0 * zeta * np.sqrt(kp[dof] * mass * lever**2)
    return PDGains(kp, kd, kappa, zeta)


def holding_torque(
    character: Character, qpos_ref: np.ndarray, contact_jacobian: np.ndarray
) -> np.ndarray:
    """Feed-forward hinge torques that hold ``qpos_ref`` in static equilibrium (N m).

    Muscle tone holds a standing pose against gravity; PD feedback alone would first have to sag
    to produce it. With ``qvel = 0`` the statics ``c(q) = S^T tau + J_c^T lambda`` are solved for
    the contact wrenches ``lambda`` that balance the unactuated root (minimum norm, so the load is
    shared between the feet), and ``tau`` is what the hinges must then supply.
    """
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos_ref
    mujoco.mj_fwdPosition(m, d)
    mujoco.mj_fwdVelocity(m, d)
    c = d.qfrc_bias.copy()
    lam = np.linalg.lstsq(contact_jacobian[:, :6].T, c[:6], rcond=None)[0]
    tau = c - contact_jacobian.T @ lam
    tau[:6] = 0.0
    return tau


def hinge_qpos_index(character: Character) -> np.ndarray:
    """qpos address of every dof (root dofs map to -1)."""
    m = character.model
    idx = -np.ones(m.nv, dtype=int)
    for j in range(1, m.njnt):
        idx[m.jnt_dofadr[j]] = m.jnt_qposadr[j]
    return idx


def place_on_ground(character: Character, qpos: np.ndarray) -> np.ndarray:
    """``qpos`` with the root moved vertically so the lowest sole corner touches z = 0."""
    m = character.model
    d = mujoco.MjData(m)
    q = np.array(qpos, dtype=float)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    lowest = min(sole_corners_world(character, d, s)[:, 2].min() for s in "lr")
    q[2] -= lowest
    return q


def standing_pose(
    character: Character, knee_flex_rad: float = 0.1, elbow_flex_rad: float = 0.15
) -> np.ndarray:
    """The rest pose with slightly flexed knees and elbows, soles flat on the ground.

    Straight knees make the two-foot contact constraint rank deficient (the legs cannot change
    length), so the reference stance keeps them a little bent: the thigh and shank tilt so the
    ankle stays under the hip, and the ankle re-levels the foot.
    """
    m = character.model
    q = m.qpos0.copy()
    lm = character.skeleton.landmarks
    for s in "lr":
        thigh = np.linalg.norm(lm[f"hip_{s}"] - lm[f"knee_{s}"])
        shank = np.linalg.norm(lm[f"knee_{s}"] - lm[f"ankle_{s}"])
        # Small-angle split that keeps the ankle below the hip: thigh*phi1 = shank*phi2.
        phi1 = knee_flex_rad * shank / (thigh + shank)
        jid = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in
               (f"hip_{s}_y", f"knee_{s}", f"ankle_{s}_y")}  # fmt: skip
        knee_axis_y = m.jnt_axis[jid[f"knee_{s}"]][1]  # +1 for legs pointing down
        q[m.jnt_qposadr[jid[f"hip_{s}_y"]]] = -phi1
        q[m.jnt_qposadr[jid[f"knee_{s}"]]] = knee_flex_rad
        q[m.jnt_qposadr[jid[f"ankle_{s}_y"]]] = phi1 - knee_flex_rad * knee_axis_y
        q[m.jnt_qposadr[m.joint(f"elbow_{s}").id]] = elbow_flex_rad
    return place_on_ground(character, q)
