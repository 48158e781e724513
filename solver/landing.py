"""Double support after a foot contact: :class:`LandingController` (brakes the CoM, the landing
leg giving as the after-contact spring model says), the upright recovery reference over the
new feet (:func:`recovery_reference`) and the feet-planted controller that settles the body
(:func:`settling_controller`).
"""

import math
from functools import partial

import mujoco
import numpy as np

from .arm_clearance import ground_rows_with_arms, solve_keeping_arms_clear
from .balance import BalanceConfig, ControlOutput
from .character import Character
from .head_righting import NeckRate
from .ik import IKTask, LegIK, rotation_error
from .ipm import SpringContact
from .lazy_twist import LazyTwistRows
from .position_contact import PositionContactController, speed_bounds
from .push import Push
from .step_config import StepConfig
from .support import support_polygon
from .task_qp import (
    TaskQP,
    frame_rows,
    lower_body_dofs,
    posture_reference,
    task_output,
    task_posture_weights,
    twist_bounded_qp,
    upper_body_dofs,
    upright_with_yaw,
)
from .tilt_bound import thorax_bound


class LandingController:
    """Double support right after a foot contact: a whole-body QP that brakes the CoM.

    Hard constraints as in single support, over both soles (position-level contact rows, ZMP in
    both feet's polygon, unilateral, friction, the two soles' joint twist, joint bounds). Tasks:
    the CoM's horizontal acceleration is the linear inverted pendulum's about a virtual ZMP that
    drives the capture point to the middle of the support (``xi' = -k (xi - s)``), its height
    holds (then rises toward) the recovery reference's, the pelvis stays upright, the upper body
    returns to the reference posture. The feet-planted controller, which follows PD toward a
    pose and has no CoM task while the capture point is inside, let the body fold at the hips
    and knees here (the ZMP pinned on the front edge, the ground force dropping) instead of
    stopping it.

    With ``e = c - s`` the law is ``e'' = -omega k e - (omega + k) e'``: poles ``-omega`` and
    ``-k``. The QP meets it (the CoM acceleration within ~0.05 m/s^2 of the law's once the ZMP
    is off the polygon's edge; just after the contact, with the ZMP on the edge, the pelvis task
    costs ~10 % of it): backward 250 N x 0.2 s stops 13 cm behind the centre 0.3 s after the
    contact (about the least the ZMP on the heel edge allows) and recoils over it, peaking at
    ~0.1 m/s, 2 s after the contact 2 cm out at 0.03 m/s. Raising ``k`` toward ``omega`` once
    the ZMP allows it settled no faster over the strategy map and recoiled faster (up to
    0.19 m/s against 0.13).

    The impact (paper Fig. 2 right, eq. 1): until the after-contact model ``spring`` (the stance
    leg a rod, the landing leg a spring of stiffness ``k_b``) stops closing on the landing ankle,
    the CoM height task takes that model's height, so the landing leg gives as ``k_b`` says
    (Fig. 9 at 12, 18.5 and 30 kN/m: the CoM sinks 3.9, 2.4 and 1.5 cm, 65-78 % of the
    model's 5.0, 3.4 and 2.3, the task being light; held at its height it sank 0.5 cm whatever
    ``k_b``). Only the height: with the model's horizontal motion as well the braking came
    later and the strategy map's census recovered 47 pushes (52 with the height held, 51 now).
    """

    COM_W, COM_Z_W, COM_KZ, CP_GAIN = 30.0, 30.0, 50.0, 1.5
    PELVIS_KP, PELVIS_W = 200.0, 10.0
    POSTURE_W0 = 6.0
    #: Height task while the landing leg absorbs the impact: PD gain (1/s^2) on the spring
    #: model's height, and its weight. Light, so the braking comes first where the two compete
    #: (sinking lowers the ground force the braking needs). Over the census, contacts missing
    #: the ratio rule and lean gaps over 10 %: 1 and 5 with the height held; 5 and 10 at the
    #: CoM's weight (30); 1 and 5 at weight 2 (gain 100). The census's edge cases move with
    #: these two numbers (at weight 1: 1 and 7 at gain 100, 0 and 5 at gain 25 but with
    #: backward 0.4 s x 200 N's second step 11.7 % off its pendulum, 6.8 % at weight 2).
    SPRING_KP, SPRING_Z_W = 100.0, 2.0

    def __init__(
        self,
        character: Character,
        qpos: np.ndarray,
        qpos_ref: np.ndarray,
        balance: BalanceConfig,
        cfg: StepConfig,
        anchors: dict,
        spring: SpringContact | None = None,
        t_contact: float = 0.0,
        centre_xy: np.ndarray | None = None,
        cp_gain: float | None = None,
    ):
        """``spring``: the after-contact model from the contact at ``t_contact`` (s), whose
        height the CoM follows until it has absorbed the impact (None: the height is held).
        ``centre_xy``: where the capture point is driven (m, world; None: the middle of the two
        soles), at ``cp_gain`` (1/s; None: ``CP_GAIN``); the stand-up step drives it onto one
        sole (:mod:`.stand_up`)."""
        self.character = character
        self.cfg = cfg
        self.spring = spring
        self.t_contact = t_contact
        m = character.model
        self.model = m
        self.base = settling_controller(character, qpos, qpos_ref, balance, cfg,
                                        {s: a for s, a in anchors.items() if s in "lr"})  # fmt: skip
        self.base.dyn.update(qpos, np.zeros(character.nv))
        d = self.base.dyn.data
        self.dt = self.base.dt
        self.qpos_ref = np.array(qpos_ref, float)  # its neck entries level the head
        self._head = self.base._head  # the settling base's (same balance config)
        self._neck_rate = NeckRate(self._head, self.base.dt) if self._head is not None else None
        self.polygon = support_polygon(character, d, (True, True),
                                       balance.support_front_fraction)  # fmt: skip
        self._twist = LazyTwistRows.of_soles(character, d, "lr", balance, cfg.bound_twist)
        feet = character.feet
        self.centre = (
            0.5 * (d.site_xpos[feet["l"].site][:2] + d.site_xpos[feet["r"].site][:2])
            if centre_xy is None
            else np.array(centre_xy[:2], float)
        )
        self.cp_gain = self.CP_GAIN if cp_gain is None else float(cp_gain)
        self.com_z = stand_com_z(m, self.qpos_ref)
        pelvis = character.body_id("pelvis")
        self.pelvis_rot = upright_with_yaw(d.xmat[pelvis])
        self.pelvis = pelvis
        self.upper, self.w_post = task_posture_weights(character, self.base)
        self._jr = np.zeros((3, m.nv))
        self._jdr = np.zeros((3, m.nv))
        # The arms' speed cap, as in single support (``arm_max_speed``).
        self._arm_dofs = self.base.arm_dofs
        self._arm_pos = np.searchsorted(self.base.hinges, self._arm_dofs)
        self._tilt = thorax_bound(character, cfg.thorax_tilt_max, cfg.thorax_tilt_brake)

    def _spring_height(self, t: float, z: float, vz: float) -> tuple[float, float] | None:
        """``(acceleration, weight)`` of the CoM height task while the landing leg absorbs the
        impact: the after-contact model's height (its position, velocity and acceleration at
        ``t``, PD feedback on the CoM height ``z`` (m) and its rate ``vz`` (m/s)); None once the
        model has stopped closing on the landing ankle, or without a model."""
        sp = self.spring
        if sp is None or t - self.t_contact > sp.stop_time_s + 1e-9:
            return None
        i = min(round((t - self.t_contact) / (sp.time[1] - sp.time[0])), len(sp.time) - 1)
        kp = self.SPRING_KP
        a_z = (
            sp.com_acc[i, 2]
            + kp * (sp.com[i, 2] - z)
            + 2.0 * math.sqrt(kp) * (sp.com_vel[i, 2] - vz)
        )
        return float(a_z), self.SPRING_Z_W

    def step(self, q: np.ndarray, v: np.ndarray, t: float, push: Push) -> ControlOutput:
        base, m = self.base, self.model
        dyn = base.dyn
        d = dyn.data
        f_push, p_push, Jc, bc, wmap, qfrc_push = frame_rows(base, q, v, t, push)
        if self._head is not None:
            self._neck_rate.update(*self._head.write(d.xmat, self.qpos_ref))
        twist = self._twist
        # After the ground rows the arms' clearance rows, then the thorax's tilt bound.
        G, g, arm_rows = ground_rows_with_arms(twist, base, self.polygon, wmap, qfrc_push, v,
                                               0 if self._tilt is None else 1)  # fmt: skip
        if self._tilt is not None:
            g[-1] = self._tilt.write(d, v, G[-1])
        lo, hi = base.acc_bounds(q, v)
        speed_bounds(lo, hi, self._arm_pos, v[self._arm_dofs], self.cfg.arm_max_speed, self.dt)
        com = dyn.com_world
        vcom = dyn.com_velocity()
        omega = np.sqrt(9.81 / max(com[2], 1e-3))
        xi = com[:2] + vcom[:2] / omega
        p_v = xi + self.cp_gain / omega * (xi - self.centre)  # virtual ZMP
        a_xy = omega**2 * (com[:2] - p_v)
        z_task = self._spring_height(t, float(com[2]), float(vcom[2]))
        if z_task is None:  # after the impact: hold (then raise) the recovery reference's height
            kz = self.COM_KZ
            a_z, w_z = kz * (self.com_z - com[2]) - 2.0 * np.sqrt(kz) * vcom[2], self.COM_Z_W
        else:
            a_z, w_z = z_task
        mass = base.mass
        c0 = (wmap.b[:3] + f_push) / mass - np.array([0.0, 0.0, 9.81])
        rows = [wmap.A[:3] / mass]
        rhs = [np.array([*a_xy, a_z]) - c0]
        wts = [np.array([self.COM_W, self.COM_W, w_z])]
        mujoco.mj_jacBody(m, d, None, self._jr, self.pelvis)
        mujoco.mj_jacDot(m, d, None, self._jdr, d.xpos[self.pelvis], self.pelvis)
        kq = self.PELVIS_KP
        err = rotation_error(self.pelvis_rot, d.xmat[self.pelvis].reshape(3, 3))
        rows.append(self._jr.copy())
        rhs.append(kq * err - 2.0 * np.sqrt(kq) * (self._jr @ v) - self._jdr @ v)
        wts.append(np.full(3, self.PELVIS_W))
        a_ref = posture_reference(q, v, self.POSTURE_W0, self.upper, base.qidx[self.upper],
                                  self.qpos_ref)  # fmt: skip
        if self._neck_rate is not None:
            self._neck_rate.feed_forward(a_ref, self.POSTURE_W0)
        T, tt, wt = np.vstack(rows), np.concatenate(rhs), np.concatenate(wts)
        qp = TaskQP(Jc, bc, lo, hi, T, tt, wt, self.w_post, a_ref)
        solve = partial(twist_bounded_qp, base, twist, qp, G, g, ("landing QP", t))
        qacc, iters = solve_keeping_arms_clear(self._tilt, g, len(g) - 1, arm_rows, solve)
        return task_output("qp", qacc, iters, wmap, self.polygon, xi, f_push,
                           p_push)  # fmt: skip


def stand_com_z(model: mujoco.MjModel, stand: np.ndarray) -> float:
    """CoM height (m) of the standing pose ``stand``."""
    d = mujoco.MjData(model)
    d.qpos[:] = stand
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    return float(d.subtree_com[1][2])


def recovery_reference(
    character: Character, qpos: np.ndarray, stand: np.ndarray, stand_up_weight: float = 0.1
) -> np.ndarray:
    """Upright pose over the current feet: both soles where they are, CoM over their midpoint,
    pelvis upright (current yaw), upper body as in ``stand``."""
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    feet = character.feet
    q = np.array(qpos, float)
    lower, upper = lower_body_dofs(character), upper_body_dofs(character)
    qidx = np.array([m.jnt_qposadr[m.dof_jntid[i]] for i in range(m.nv)])
    q[qidx[upper]] = stand[qidx[upper]]
    mid = 0.5 * (d.site_xpos[feet["l"].site] + d.site_xpos[feet["r"].site])
    # Stand up as far as the stance allows: the CoM toward the standing height (low weight, so
    # the feet and the CoM over the support come first).
    com_z = np.array([*mid[:2], stand_com_z(m, stand)])
    tasks = [IKTask("com_xy", mid, 1.0), IKTask("com", com_z, stand_up_weight),
             IKTask("body_rot", upright_with_yaw(d.xmat[1]), 1.0, 1)]  # fmt: skip
    for f in feet.values():
        tasks.append(IKTask("site_pos", d.site_xpos[f.site].copy(), 10.0, f.site))
        tasks.append(IKTask("site_rot", d.site_xmat[f.site].reshape(3, 3).copy(), 5.0, f.site))
    ik = LegIK(m, lower, damping=1e-3, limits=True)
    q, _ = ik.solve(q, tasks, iterations=40)
    # Keep the knees bent a little: straight knees make the two-foot contact rank deficient.
    return q


def settling_controller(
    character: Character,
    qpos: np.ndarray,
    qpos_ref: np.ndarray,
    balance: BalanceConfig,
    cfg: StepConfig,
    anchors: dict,
) -> PositionContactController:
    """A feet-planted controller over both feet after a step (the one that settles the body,
    and the landing controller's base): PD toward ``qpos_ref``, joints braking before their
    range limits as ``cfg`` says, the soles in ``anchors`` held there, any other planted
    where it is at ``qpos``."""
    ctrl = PositionContactController(character, qpos_ref, balance, planted=(True, True))
    ctrl.brake = cfg.brake_at_limits
    ctrl.plant(qpos)
    ctrl.anchors.update(anchors)
    return ctrl
