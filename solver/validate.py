"""Check a motion file against contact physics, from the file alone.

The ground reaction is recomputed per frame by whole-body Newton–Euler (``mj_rne``, gravity and
the push included) from ``qpos``, ``qvel``, ``qacc`` — independently of the controller — and
checked against the planted soles (the full sole boxes, as the ground sees them).
"""

from dataclasses import dataclass

import mujoco
import numpy as np

from .arm_clearance import ArmClearance
from .character import Character, character_from_xml
from .dynamics import ground_reaction_from_motion
from .motion_file import Motion
from .skeleton import default_skeleton
from .support import sole_corners_world, support_polygon
from .wrench_cone import twist_excess


@dataclass
class ValidityReport:
    """Worst values over all frames (SI units); a passive fall's frames (phase ``fall``) count
    in ``max_qvel_error`` and ``max_qacc_error`` only.

    Attributes:
        min_normal_force: Smallest F_z (N); must be >= 0.
        max_cop_outside: Largest distance of the CoP outside the planted soles' hull (m).
        max_friction_ratio: Largest |F_t| / F_z.
        max_qvel_error: Largest |qvel[k] - (qpos[k] - qpos[k-1]) / dt| (rad/s, m/s).
        max_qacc_error: Largest |qacc[k-1] - (qvel[k] - qvel[k-1]) / dt|.
        max_foot_drift: Largest displacement of a planted sole corner since it was planted (m).
        max_torsion_arm: Largest ``|tau_n| / F_z`` (m) in single support, ``tau_n`` the ground's
            moment about the vertical through the ZMP (its free, twisting moment): how hard the
            motion twists the stance sole (reported; :attr:`max_twist_excess` is the check).
        max_twist_excess: Largest moment about the vertical (N m) that the planted soles could
            not exert on top of the rest of the ground's wrench: 0 where Coulomb friction at
            the soles' corners (which span a flat sole's wrench cone) gives the whole wrench
            (:func:`.wrench_cone.twist_excess`). Frames whose force or CoP no corner forces can
            give are left to the CoP and friction checks.
        min_leg_clearance: Smallest distance (m) between a geom of the left leg (thigh, shank,
            sole) and one of the right (``mj_geomDistance``, capsules and boxes as modelled);
            must be > 0: the swing leg never passes through the stance leg.
        min_arm_clearance: Smallest distance (m) between an arm geom and one of the trunk,
            head or legs (:class:`.arm_clearance.ArmClearance`'s pairs; negative: the arm is
            inside). Reported, not checked: the controllers keep 1 cm where they can
            (``BalanceConfig.arm_clearance``), but a frame whose QP has no solution with the
            arms' rows is solved with them soft, and where even that fails without them
            (balance first).
    """

    min_normal_force: float
    max_cop_outside: float
    max_friction_ratio: float
    max_qvel_error: float
    max_qacc_error: float
    max_foot_drift: float
    max_torsion_arm: float = 0.0
    max_twist_excess: float = 0.0
    min_leg_clearance: float = np.inf
    min_arm_clearance: float = np.inf

    def ok(
        self,
        friction: float = 0.8,
        cop_tol: float = 0.005,
        drift_tol: float = 0.001,
        twist_tol: float = 1e-3,
    ) -> bool:
        """All checks pass. The friction ratio is recomputed by a different route (``mj_rne``)
        than the controller's constraint, so equality with mu is allowed to rounding (1e-9);
        the twist excess to ``twist_tol`` (N m, the LP's tolerance)."""
        return (
            self.max_twist_excess <= twist_tol
            and self.min_normal_force >= 0.0
            and self.max_cop_outside <= cop_tol
            and self.max_friction_ratio <= friction + 1e-9
            and self.max_qvel_error < 1e-6
            and self.max_qacc_error < 1e-6
            and self.max_foot_drift <= drift_tol
            and self.min_leg_clearance > 0.0
        )


def check_motion(motion: Motion, friction: float = 0.8) -> ValidityReport:
    """Validity of ``motion`` (see :class:`ValidityReport`); ``friction`` is the Coulomb
    coefficient the twist check gives the soles. The frames of a passive fall (phase ``fall``)
    are held to the integration convention only (``qvel``/``qacc`` against ``qpos``): their
    ground reaction is MuJoCo's contact solver's, on any body part, not the soles'."""
    character = character_from_xml(motion.model_xml, default_skeleton())
    m = character.model
    d = mujoco.MjData(m)
    dt = motion.dt
    # The push point is stored in world coordinates; its body only matters for the Jacobian.
    push_body = character.body_id(motion.summary.get("push", {}).get("body", "pelvis"))
    fz_min, cop_out, fr_max, drift, torsion, twist = np.inf, 0.0, 0.0, 0.0, 0.0, 0.0
    legs, clearance = leg_geom_pairs(character), np.inf
    arms, arm_gap = ArmClearance(character), np.inf
    anchors: dict[str, np.ndarray] = {}
    passive = np.asarray(motion.phase) == "fall"  # MuJoCo's own contacts (.passive_fall)
    for k in range(len(motion.time)):
        if passive[k]:
            anchors.clear()
            continue
        force, tau, zmp = ground_reaction_from_motion(
            character, motion.qpos[k], motion.qvel[k], motion.qacc[k],
            motion.push_force[k], motion.push_point[k], push_body, d,
        )  # fmt: skip
        clearance = min(clearance, leg_clearance(m, d, legs))  # d is at qpos[k]
        arm_gap = min(arm_gap, arms.min_distance(d))
        fz_min = min(fz_min, float(force[2]))
        fr_max = max(fr_max, float(np.linalg.norm(force[:2]) / max(force[2], 1e-12)))
        planted = tuple(bool(x) for x in motion.support[k])
        if sum(planted) == 1 and force[2] > 0.0:
            tau_n = float(tau[2] - (zmp[0] * force[1] - zmp[1] * force[0]))
            torsion = max(torsion, abs(tau_n) / float(force[2]))
        if any(planted):
            cop_out = max(cop_out, support_polygon(character, d, planted).outside_distance(zmp))
            if force[2] > 0.0:
                corners = np.vstack([sole_corners_world(character, d, s) for s, on
                                     in zip("lr", planted, strict=True) if on])  # fmt: skip
                excess = twist_excess(force, tau, corners, friction)
                if excess == excess:  # not NaN
                    twist = max(twist, excess)
        for j, s in enumerate("lr"):
            if not planted[j]:
                anchors.pop(s, None)
                continue
            corners = sole_corners_world(character, d, s)
            if s not in anchors:
                anchors[s] = corners
            drift = max(drift, float(np.linalg.norm(corners - anchors[s], axis=1).max()))
    qv_err = qa_err = 0.0
    for k in range(1, len(motion.time)):
        dq = np.zeros(m.nv)
        mujoco.mj_differentiatePos(m, dq, dt, motion.qpos[k - 1], motion.qpos[k])
        qv_err = max(qv_err, float(np.abs(dq - motion.qvel[k]).max()))
        dv = (motion.qvel[k] - motion.qvel[k - 1]) / dt
        qa_err = max(qa_err, float(np.abs(dv - motion.qacc[k - 1]).max()))
    return ValidityReport(fz_min, cop_out, fr_max, qv_err, qa_err, drift, torsion, twist,
                          clearance, arm_gap)  # fmt: skip


_LEG_BODIES = ("thigh", "shank", "foot")


def leg_geom_pairs(character: Character) -> list[tuple[int, int]]:
    """Every (left-leg geom, right-leg geom) pair of ``character``'s model: the geoms of its
    ``thigh``, ``shank`` and ``foot`` bodies on each side."""
    m = character.model
    side = {}
    for s in "lr":
        bodies = {character.body_id(f"{b}_{s}") for b in _LEG_BODIES}
        side[s] = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
    return [(a, b) for a in side["l"] for b in side["r"]]


def leg_clearance(m: mujoco.MjModel, d: mujoco.MjData, pairs: list[tuple[int, int]]) -> float:
    """Smallest distance (m; negative: interpenetrating) between the geoms of ``pairs`` at the
    pose of ``d`` (its geom poses computed, e.g. by ``mj_kinematics``)."""
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(m, d, a, b, 1.0, fromto) for a, b in pairs)


def joint_range_excess(model: mujoco.MjModel, qpos: np.ndarray) -> float:
    """Largest excess (rad, 0 when within) of a limited hinge beyond its range in pose
    ``qpos``."""
    lim = (model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE) & (model.jnt_limited == 1)
    x = np.asarray(qpos)[model.jnt_qposadr[lim]]
    lo, hi = model.jnt_range[lim].T
    return float(max(0.0, np.max(lo - x), np.max(x - hi)))


def tilt_from_vertical_deg(motion: Motion, body: str) -> np.ndarray:
    """(T,) angle (degrees) of ``body``'s z axis from the world's vertical, per frame:
    ``R[2, 2] = 1 - 2 (x^2 + y^2)`` of its quaternion w x y z."""
    q = motion.body_quat[:, list(motion.body_names).index(body)]
    cos = np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def com_speed_after(com: np.ndarray, frame: int, dt: float, settle_s: float = 2.0) -> tuple:
    """``(speed, k)``: the CoM speed (m/s, backward difference of ``com``, one position per
    frame ``dt`` s apart) at frame ``k``, ``settle_s`` after ``frame`` or the last frame if that
    comes first."""
    k = min(frame + round(settle_s / dt), len(com) - 1)
    return float(np.linalg.norm(np.asarray(com[k]) - np.asarray(com[k - 1])) / dt), k


def end_state(motion: Motion, last_contact_frame: int, settle_s: float = 2.0) -> tuple:
    """How a stepping motion ends: ``(speed, height, inside)``: the CoM speed (m/s) ``settle_s``
    after the frame of the last foot contact (or at the end), the final CoM height as a
    fraction of the first frame's, and whether the final CoM is over the final support
    polygon (the issue's "upright and still" criteria: < 0.05 m/s, >= 0.9, inside)."""
    character = character_from_xml(motion.model_xml, default_skeleton())
    speed, _ = com_speed_after(motion.com, last_contact_frame, motion.dt, settle_s)
    height = float(motion.com[-1, 2] / motion.com[0, 2])
    d = mujoco.MjData(character.model)
    d.qpos[:] = motion.qpos[-1]
    mujoco.mj_kinematics(character.model, d)
    mujoco.mj_comPos(character.model, d)
    poly = support_polygon(character, d, tuple(bool(x) for x in motion.support[-1]))
    return speed, height, bool(poly.signed_distance(d.subtree_com[1][:2]) > 0.0)
