"""Single support (paper Sections 4-5): :class:`SingleSupportController`, one whole-body QP per
frame with the lower body's kinematic tasks (swing sole on its B-spline, CoM on the plan,
pelvis upright) as weighted rows, the stance foot's ZMP, friction and twist as hard rows, and
the swing sole's touchdown.
"""

import math
from functools import partial

import mujoco
import numpy as np

from . import step_kernels
from .arm_clearance import ground_rows_with_arms, solve_keeping_arms_clear
from .balance import BalanceConfig, ControlOutput, FeetPlantedController
from .character import Character
from .dynamics import GroundWrenchMap
from .head_righting import NeckRate
from .ik import rotation_error
from .lazy_twist import LazyTwistRows
from .position_contact import PositionContactController, braking_bounds, speed_bounds
from .push import Push
from .step_config import StepConfig
from .step_plan import StepPlan
from .support import support_polygon
from .swing import SwingPath
from .task_qp import (
    TaskQP,
    frame_rows,
    leg_dofs,
    posture_reference,
    task_output,
    task_posture_weights,
    twist_bounded_qp,
    upright_with_yaw,
)
from .tilt_bound import thorax_bound


class SingleSupportController:
    """One frame of single support: a whole-body QP over joint accelerations with the
    lower-body kinematic tasks (paper Section 4) as weighted acceleration-level IK rows.

    Hard constraints: the stance sole stays on its anchor (position-level rows), the ground
    reaction keeps its ZMP inside the stance foot's polygon, unilateral and within friction, and
    the joint-range/acceleration bounds (eq. 14). Tasks, highest weight first: the swing sole
    follows its B-spline (position and flat attitude), the CoM follows the (dipped) IPM, the
    pelvis stays upright; the upper body returns to the reference posture at low weight, so it
    is what the QP bends first to keep the ZMP in the foot (paper Section 5). The reference's
    neck levels the head each frame (:mod:`.head_righting`), as in double support; with
    ``neck_feed_forward`` (the stand-up step) the neck tracks that reference's rate too
    (:class:`.head_righting.NeckRate`).

    Why tasks and not a joint-space IK target held exactly (the paper's scheme: the lower body
    on an IK pose each frame, the upper body by the QP): ``experiments/ik_choice.py`` runs that
    scheme over five pushes' swings. With the pseudo-inverse IK, 44 of its 230 frames have no
    upper-body acceleration that keeps the ground reaction valid: 17 of Fig. 7's 102 and 22
    of forward 400 N x 0.2 s's 50. With mink's IK it is 45. Its legs peak at 280-5900
    rad/s^2 (per push), against the 250 bound here. An earlier version held the IK pose and
    fell back when the QP had no solution; the fallback let the swing foot lag its path and
    land in the air. As weighted rows with PD feedback each task degrades gracefully and
    recovers its error in later frames. Every frame stays valid, at task errors of up to 3 cm
    at the swing sole and 9 cm at the CoM (forward 400 N x 0.2 s).
    """

    #: Task gains (1/s^2) and weights (dimensionless, per row of m/s^2 or rad/s^2). With the
    #: twist bounded (``bound_twist``) the QP gave up the CoM first (at 30, 30 Fig. 7's running
    #: step left its pendulum by 47 %, the CoM 12 cm above its plan, pushing the sole down for
    #: the twist friction that normal force buys); at 90, 40 the lean gaps over the strategy
    #: map's contacts are within 10 % at all but 4 of 65 (16 of 69 unbounded at 30, 30).
    SWING_W, SWING_ROT_W = 30.0, 1.0
    COM_KP, COM_W, COM_Z_W = 100.0, 90.0, 40.0
    #: The swing sole's height row while it skims the ground: it hovers, and goes down, in the
    #: frame the ratio rule picks. At SWING_W the other tasks let it sink onto the ground three
    #: frames early (left 0.4 s x 200 N: alpha/theta 1.348) or stay a frame up (150 N: 1.154).
    TOUCHDOWN_Z_W = 300.0
    #: While the landing trim (``StepConfig.landing_trim_mps``) moves it, the skimming sole's
    #: horizontal rows: at SWING_W it slid on 1-2 cm past its target in the air (sideways
    #: 150 N x 0.4 s, entering the touchdown at ~1.2 m/s), alpha/theta 0.03 off the rule. Only
    #: then: held so all through the touchdown, the sole stopped where it was instead of closing
    #: on the retargeted point, and forward 400 N x 0.2 s's running step landed two frames
    #: later (lean gap 20.6 % against 15.5 %).
    TRIM_XY_W = 300.0
    #: ... and its height row: at TOUCHDOWN_Z_W the horizontal rows at TRIM_XY_W let the sole
    #: sink onto the ground before the rule's frame (left 0.4 s x 200 N: 1.362); at 3000 the
    #: single-support QP had no solution (left 0.4 s x 150 N at 0.56 s).
    TRIM_Z_W = 1000.0
    #: How many frames ahead the landing trim looks for the frame the ratio rule picks.
    TRIM_FRAMES = 3
    #: The pelvis may tilt a little while stepping: at weight 10 its upright task held back
    #: the CoM on the IPM (lean gap 0.10-0.15 at Fig. 7's running steps), at 3 it stays < 0.06.
    PELVIS_KP, PELVIS_W = 200.0, 3.0
    POSTURE_W0 = 6.0

    def __init__(
        self,
        character: Character,
        qpos: np.ndarray,
        qpos_ref: np.ndarray,
        plan: StepPlan,
        balance: BalanceConfig,
        cfg: StepConfig,
        anchors: dict | None = None,
        neck_feed_forward: bool = False,
    ):
        self.character = character
        self.plan = plan
        self.cfg = cfg
        planted = (plan.stance == "l", plan.stance == "r")
        self.base = PositionContactController(character, qpos_ref, balance, planted=planted)
        self.base.brake = cfg.brake_at_limits
        self.base.plant(qpos)
        if anchors and plan.stance in anchors:  # the stance foot stays where it was planted
            self.base.anchors[plan.stance] = anchors[plan.stance]
        # plant() leaves the reference pose in dyn.data: read the feet at the current pose.
        self.base.dyn.update(qpos, np.zeros(character.nv))
        d = self.base.dyn.data
        m = character.model
        self.model = m
        self.dt = self.base.dt
        self.qpos_ref = np.array(qpos_ref, float)  # its neck entries level the head
        self._head = self.base._head  # None when BalanceConfig.head_righting is 0
        # The neck's reference rate fed forward (see NeckRate) only where asked: in a balance
        # step's swing the faster head moves the CoM by the few mm that shift a contact by a
        # frame (Fig. 7's second contact 1.218 -> 1.223, two more census contacts off the
        # ratio's +-0.02).
        self._neck_rate = (NeckRate(self._head, self.dt)
                           if self._head is not None and neck_feed_forward else None)  # fmt: skip
        self.polygon = support_polygon(character, d, planted, balance.support_front_fraction)
        self._twist = LazyTwistRows.of_soles(character, d, plan.stance, balance, cfg.bound_twist)
        feet = character.feet
        st, sw = feet[plan.stance], feet[plan.swing]
        self.stance_site_pos = np.array(self.base.anchors[plan.stance][0], float)
        self.stance_site_rot = d.site_xmat[st.site].reshape(3, 3).copy()
        self.swing_site = sw.site
        pelvis = character.body_id("pelvis")
        self.pelvis_rot = upright_with_yaw(d.xmat[pelvis])
        self.pelvis = pelvis
        self.upper, self.w_post = task_posture_weights(character, self.base)
        self.swing_dofs = np.array(leg_dofs(character, plan.swing))
        self._swing_pos = np.searchsorted(self.base.hinges, self.swing_dofs)
        # Braking deceleration per hinge: the swing leg's own (larger) bound, eq. 14's elsewhere.
        self._brake_amax = np.full(len(self.base.hinges), balance.max_joint_acc)
        self._brake_amax[self._swing_pos] = cfg.swing_max_joint_acc
        # The arms' own bound (they carry much of the swing leg's yaw momentum, bound_twist).
        self._arm_dofs = self.base.arm_dofs
        self._arm_pos = np.searchsorted(self.base.hinges, self._arm_dofs)
        self._brake_amax[self._arm_pos] = cfg.arm_max_joint_acc
        # The hinges with their own bound (swing leg, arms): positions, dofs, qpos addresses,
        # ranges and bounds.
        self._own_pos = np.concatenate([self._swing_pos, self._arm_pos])
        self._own_dofs = self.base.hinges[self._own_pos]
        self._own_qadr = self.base.qidx[self._own_dofs]
        self._own_lo = self.base.q_lo[self._own_pos].copy()
        self._own_hi = self.base.q_hi[self._own_pos].copy()
        self._own_amax = self._brake_amax[self._own_pos].copy()
        self.path = SwingPath(
            d.site_xpos[sw.site].copy(),
            plan.landing_site - np.array([0.0, 0.0, cfg.land_below_m]),
            plan.t_lift,
            cfg.path_fraction * (plan.t_contact - plan.t_lift)
            - (
                cfg.hover_frames * character.model.opt.timestep
                if plan.ratio_met and plan.dip_profile != "ramp"
                else 0.0
            ),
            cfg.clearance_m,
            self.stance_site_pos[:2],
            self.stance_site_rot[:2, 1],
            plan.swing,
            cfg.min_width_m,
        )
        nv = m.nv
        self._jr = np.zeros((3, nv))
        self._jp = np.zeros((3, nv))
        self._jdr = np.zeros((3, nv))
        self._T = np.zeros((12, nv))
        self._sw_body = sw.body
        self._sw_corners = np.ascontiguousarray(sw.corners_body)
        # Views the frame reads (MjData arrays never move): task-row blocks, the swing sole at
        # the current and the predicted pose, the pelvis.
        self._T_swing_pos, self._T_swing_rot = self._T[0:3], self._T[3:6]
        self._T_pelvis = self._T[9:12]
        pr = self.base._pred
        self._sole_now = d.site_xpos[sw.site]
        self._pred_sole_pos, self._pred_sole_mat = pr.site_xpos[sw.site], pr.site_xmat[sw.site]
        self._pelvis_pos, self._pelvis_mat = d.xpos[pelvis], d.xmat[pelvis]
        #: The swing foot's body pose, predicted and now: the touchdown rows' inputs.
        self._sw_pose_views = (pr.xpos[sw.body], pr.xmat[sw.body], d.xpos[sw.body],
                               d.xmat[sw.body])  # fmt: skip
        self._pivot = tuple(float(x) for x in plan.ipm.pivot)
        off = plan.foot_offset if plan.foot_offset is not None else np.zeros(3)
        self._foot_off = (float(off[0]), float(off[1]))
        self._land_xy = (float(plan.landing_ankle[0]), float(plan.landing_ankle[1]))
        self._land_z = float(plan.landing_ankle[2])
        self._upper_qadr = self.base.qidx[self.upper]
        self._a_ref = np.zeros(nv)
        # Every frame's swing target at once (one spline evaluation for the whole swing).
        n_frames = round((plan.t_contact - plan.t_lift + cfg.max_late_s) / self.dt) + 3
        self.path.precompute(plan.t_lift + self.dt * np.arange(n_frames))
        self._tt = np.zeros(12)
        self._wt = np.array([self.SWING_W] * 3 + [self.SWING_ROT_W] * 3
                            + [self.COM_W, self.COM_W, self.COM_Z_W] + [self.PELVIS_W] * 3)  # fmt: skip
        self._wt_touchdown = False  # _wt holds the weights off touchdown
        self._t_mid = 0.5 * (plan.t_lift + plan.t_contact)
        # Hover just above the ground until the planned contact, then one frame down to within
        # touch_tol_m: the contact comes at a known frame (the landing point is chosen for the
        # CoM at that frame; one frame of error is ~0.07 in alpha/theta at a running step). At
        # 0.8 touch_tol / touchdown_ratio (1 mm) one frame at touchdown_ratio still ends within
        # touch_tol_m, and the hover sits 0.5 mm clear of it (at 0.6 the QP's height tracking,
        # looser with the twist bounded, let the sole touch a frame early).
        self._h_hover = 0.8 * cfg.touch_tol_m / cfg.touchdown_ratio
        self._z_frames: np.ndarray | None = None  # the path's heights at the frame times
        # The late correction of the landing may be larger by how far the rigid pendulum is
        # known to be off (the horizontal lift-off velocity it dropped, over the swing), up to
        # max_retarget_run_m: a running step lifts off as the other foot lands.
        v_off = plan.v_offset if plan.v_offset is not None else np.zeros(3)
        self._max_shift = min(
            cfg.max_retarget_m + float(np.linalg.norm(v_off[:2])) * (plan.t_contact - plan.t_lift),
            max(cfg.max_retarget_run_m, cfg.max_retarget_m),
        )
        # The corrected landing keeps the plan's side rule (keep_on_side): min_width_m on the
        # swing side of the stance foot, along the stance sole's left axis from the pivot.
        side = 1.0 if plan.swing == "l" else -1.0
        self._side_axis = (side * float(self.stance_site_rot[0, 1]),
                           side * float(self.stance_site_rot[1, 1]))  # fmt: skip
        self._min_width = float(cfg.min_width_m)
        self._tilt = thorax_bound(character, cfg.thorax_tilt_max, cfg.thorax_tilt_brake)
        self._prev_trim = (0.0, 0.0)  # the landing trim of the frame before
        self.soft_frames = 0  # kept for the summary: frames where a task was given up (none)

    def _retarget(self, t: float, com: np.ndarray, vcom: np.ndarray, now: np.ndarray) -> None:
        """Move the landing point so ``alpha_c = r theta_c`` holds for the CoM the body will
        really have at contact: the plan's, offset by the current deviation from it (position
        and velocity, extrapolated to the contact). ``now``: the plan's targets at ``t``."""
        plan = self.plan
        t_c = self._contact_time(t)
        rest = max(t_c - t, 0.0)
        at_c = plan.targets(t_c)
        (ctx, cty, ctz), (vtx, vty, vtz) = now[0].tolist(), now[1].tolist()
        ccx, ccy, ccz = at_c[0].tolist()
        (x, y, z), (vx, vy, vz) = com.tolist(), vcom.tolist()
        cx = ccx + (x - ctx) + (vx - vtx) * rest
        cy = ccy + (y - cty) + (vy - vty) * rest
        cz = ccz + (z - ctz) + (vz - vtz) * rest
        # landing_ankle() for that CoM (in floats: this runs every single-support frame).
        px, py, pz = self._pivot
        rx, ry = cx - px, cy - py
        nrm = math.hypot(rx, ry)
        theta = math.atan2(nrm, cz - pz)
        if plan.aim_capture:  # aimed at the capture point at contact
            v_c = at_c[1].tolist()
            w = math.sqrt(9.81 / max(cz, 1e-3))
            rx = rx + (v_c[0] + vx - vtx) / w
            ry = ry + (v_c[1] + vy - vty) / w
            nrm = math.hypot(rx, ry)
        ux, uy = (rx / nrm, ry / nrm) if nrm > 1e-9 else (1.0, 0.0)
        reach = (cz - self._land_z) * math.tan(self.cfg.alpha_ratio * theta)
        dx = cx + reach * ux - self._foot_off[0] - self._land_xy[0]
        dy = cy + reach * uy - self._foot_off[1] - self._land_xy[1]
        n = math.hypot(dx, dy)
        k = self._max_shift / n if n > self._max_shift else 1.0
        dx, dy = dx * k, dy * k
        # Never across the stance foot: a late correction toward a CoM falling past the stance
        # leg took a landing to 1.5 cm beside it, the soles overlapping (heading 298 deg,
        # 208 N x 0.3 s at the thorax).
        ux, uy = self._side_axis
        short = self._min_width - ((self._land_xy[0] + dx - px) * ux
                                   + (self._land_xy[1] + dy - py) * uy)  # fmt: skip
        if short > 0.0:
            dx, dy = dx + short * ux, dy + short * uy
        shift = self.path.shift
        shift[0], shift[1] = dx, dy

    def _contact_time(self, t: float) -> float:
        """When the swing sole will be declared down (s), by following its height frame by frame
        from now as :meth:`step` commands it: along the path's height (never faster than the
        touchdown rule ``z' >= rho z``), then in the touchdown phase down at that rate to the
        hover height, held there until the frame before the planned contact, and dropped
        within ``touch_tol_m`` (at the latest the time limit)."""
        plan, cfg, dt = self.plan, self.cfg, self.dt
        h = float(self._sole_now[2])
        tol = cfg.touch_tol_m
        t_end = plan.t_contact + cfg.max_late_s
        if step_kernels.AVAILABLE:
            if self._z_frames is None:  # the plan is this controller's for its lifetime
                n = round((t_end - plan.t_lift) / dt) + 2
                self._z_frames = np.array([self.path._at(plan.t_lift + k * dt)[2]
                                           for k in range(n)])  # fmt: skip
            return step_kernels.contact_time(
                h, t, dt, plan.t_lift, self._z_frames, t_end, tol, self._t_mid,
                cfg.touchdown_height_m, plan.t_contact, cfg.touchdown_ratio, self._h_hover,
            )  # fmt: skip
        tk = t
        while tk < t_end - 1e-9:
            if h <= tol and tk >= self._t_mid - 1e-9:
                return tk
            h = self._next_height(tk, h, float(self.path._at(tk + dt)[2]))
            tk += dt
        return t_end

    def _next_height(self, t: float, h: float, h_path: float) -> float:
        """Sole-centre height (m) commanded for ``t + dt`` from height ``h`` at ``t``."""
        cfg = self.cfg
        rho = cfg.touchdown_ratio
        if h < cfg.touchdown_height_m and t >= self._t_mid - 1e-9:
            if t + self.dt >= self.plan.t_contact - 1e-9:
                return rho * h
            return max(rho * h, self._h_hover)
        return max(h_path, rho * h)

    def _height_by_rule(
        self, t: float, h: float, com: np.ndarray, vcom: np.ndarray, acc: np.ndarray
    ) -> tuple[float, bool, tuple[tuple[float, float], tuple[float, float]] | None]:
        """``(height, down, trim)``: the sole-centre height (m) commanded for ``t + dt`` in the
        touchdown phase of a rule step (``contact_by_ratio``), whether that is the final
        descent, and the sole's horizontal move this frame with its direction (m and unit,
        world x and y; see :meth:`_ratio_trim`, ``None`` when it does not act). The sole hovers until the frame
        whose alpha/theta (the CoM carried on at its velocity, the landed ankle where the sole
        is now) comes nearest ``r``, then goes down to ``final_descent_ratio`` of its height
        (the contact is declared the frame it arrives). The ratio falls as the CoM moves toward
        the landing point, so a ratio already below ``r`` puts it down at once; at the latest
        it goes down ``max_late_s`` after the planned contact. ``acc``: the plan's CoM
        acceleration (m/s^2)."""
        cfg, plan = self.cfg, self.plan
        rho = cfg.touchdown_ratio
        d = self.base.dyn.data
        st = d.xpos[self.character.feet[plan.stance].body]
        sw = d.xpos[self.character.feet[plan.swing].body].copy()
        sw[2] = plan.landing_ankle[2]  # the ankle as it will be with the sole down
        r = cfg.alpha_ratio

        def ratio(c: np.ndarray) -> float:
            th, al = plan.contact_angles(c, st, sw)
            return al / th if th > 1e-6 else np.inf

        trim = self._ratio_trim(com, vcom, acc, st, sw) if cfg.landing_trim_mps > 0.0 else None
        now, nxt = ratio(com + vcom * self.dt), ratio(com + 2.0 * vcom * self.dt)
        late = t + self.dt >= self.plan.t_contact + cfg.max_late_s - 2.0 * self.dt
        if late or now <= r or abs(now - r) <= abs(nxt - r):
            # Going down, the sole also moves down: a trim at full speed left it at 0.203 m/s,
            # not landed (``touch_speed_mps``), and it came down a frame late (45 deg 400 N x
            # 0.2 s: 1.161).
            if trim is not None:
                (mx, my), u = trim
                n = math.hypot(mx, my) / self.dt
                cap = 0.5 * cfg.touch_speed_mps
                if n > cap:
                    trim = (mx * cap / n, my * cap / n), u
            return cfg.final_descent_ratio * h, True, trim
        return max(rho * h, self._h_hover), False, trim

    def _ratio_trim(
        self,
        com: np.ndarray,
        vcom: np.ndarray,
        acc: np.ndarray,
        stance: np.ndarray,
        swing: np.ndarray,
    ) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """``(move, direction)``: the skimming sole's horizontal move this frame (m, world x
        and y), toward the point where ``alpha = r theta`` holds in the frame the ratio rule
        will put it down, spread over the frames until then, at no more than
        ``landing_trim_mps``, and the unit direction it lies along (from the landed foot to the
        CoM, which sets alpha); none while that frame is more than ``TRIM_FRAMES`` away. The rule can only pick a frame, and alpha/theta
        moves by up to ~0.06 a frame at a sideways or running step (sideways 150 N x 0.4 s
        came down at 1.229, the frame after would have been at 1.17): a few mm of the landing
        point bring it within the rule's +-0.02.

        ``com``, ``vcom``: the CoM now (m, m/s), carried on with the plan's acceleration
        ``acc``; ``stance``, ``swing``: the ankles (m, the swing one as landed)."""
        plan, r, dt = self.plan, self.cfg.alpha_ratio, self.dt

        def at(j: int) -> tuple[np.ndarray, float, float]:
            tau = j * dt
            c = com + tau * vcom + (0.5 * tau * tau) * acc
            th, al = plan.contact_angles(c, stance, swing)
            return c, th, (al / th if th > 1e-6 else np.inf)

        # The rule's frame j: the first whose ratio is at or below r, or the one before it if
        # that one was nearer r.
        prev = None
        for j in range(1, self.TRIM_FRAMES + 2):
            c, th, q = at(j)
            if q <= r:
                if prev is not None and prev[0] - r < r - q:
                    j, c, th = prev[1:]
                break
            prev = (q, j, c, th)
        else:
            return None
        if j > self.TRIM_FRAMES:
            return None
        off = plan.foot_offset if plan.foot_offset is not None else np.zeros(3)
        rel = c - swing - off  # from the landed foot's point to the CoM
        dist = math.hypot(rel[0], rel[1])
        if dist < 1e-9:
            return None
        # alpha = atan(dist / rel_z): the ankle moves along rel by dist - rel_z tan(r theta).
        f = (dist - rel[2] * math.tan(r * th)) / (dist * j)
        mx, my = f * rel[0], f * rel[1]
        n = math.hypot(mx, my)
        lim = self.cfg.landing_trim_mps * dt
        k = lim / n if n > lim else 1.0
        return (mx * k, my * k), (rel[0] / dist, rel[1] / dist)

    def _ground_rows(
        self, wmap: GroundWrenchMap, qfrc_push: np.ndarray, v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, slice]:
        """``(G, g, the arms' rows)`` of ``G a <= g``: the stance sole's ground reaction rows
        (``physics_rows``), the arms' clearance rows
        (:func:`.arm_clearance.ground_rows_with_arms`), the thorax's tilt bound
        (``StepConfig.thorax_tilt_max``) and the swing sole's touchdown rows (last), at the
        head of the lazy twist rows' buffer (reused frame after frame), which also takes the
        frame's rows for the twist."""
        k = len(self._sw_corners)
        n_tilt = 0 if self._tilt is None else 1
        G, g, arm_rows = ground_rows_with_arms(self._twist, self.base, self.polygon, wmap,
                                               qfrc_push, v, k + n_tilt)  # fmt: skip
        if self._tilt is not None:
            i = len(g) - k - 1
            g[i] = self._tilt.write(self.base.dyn.data, v, G[i])
        self._touchdown_rows(G[len(g) - k :], g[len(g) - k :])
        return G, g, arm_rows

    def _touchdown_rows(self, rows: np.ndarray, lims: np.ndarray) -> None:
        """Fill ``rows qacc <= lims`` with ``z' >= rho z`` for each swing sole corner:
        ``z' = z(q_pred) + dt^2 J_z qacc`` at the predicted pose (computed by
        ``contact_rows``), ``z`` its height now (m). On all four corners, so the sole also
        arrives flat, not rotating onto its heel or toe.

        One body Jacobian serves the four corners: a point ``x + r`` of the foot moves with
        ``v_z = v_x,z + w_x r_y - w_y r_x``."""
        m, pr = self.model, self.base._pred
        b, corners = self._sw_body, self._sw_corners
        jp, jr = self._jp, self._jr
        mujoco.mj_jacBody(m, pr, jp, jr, b)
        if step_kernels.AVAILABLE:
            step_kernels.touchdown_rows(jp, jr, *self._sw_pose_views, corners,
                                        self.cfg.touchdown_ratio, self.dt, rows, lims)  # fmt: skip
        else:
            z_now = self._corner_heights()
            r = corners @ pr.xmat[b].reshape(3, 3).T  # corners relative to the origin
            np.multiply(r[:, 1:2], jr[0], out=rows)
            rows -= r[:, 0:1] * jr[1]
            rows += jp[2]
            rows *= -(self.dt**2)
            lims[:] = pr.xpos[b][2] + r[:, 2] - self.cfg.touchdown_ratio * np.maximum(z_now, 0.0)

    def _corner_heights(self) -> np.ndarray:
        """Heights (m) of the swing sole's corners now (the last ``step`` state)."""
        d, b = self.base.dyn.data, self._sw_body
        return d.xpos[b][2] + self._sw_corners @ d.xmat[b][6:9]

    def swing_height(self) -> float:
        """Height (m) of the swing sole centre above the ground in the last ``step`` state."""
        return float(self.base.dyn.data.site_xpos[self.swing_site][2])

    def step(self, q: np.ndarray, v: np.ndarray, t: float, push: Push) -> ControlOutput:
        """Accelerations for state ``(q, v)`` at time ``t`` (s)."""
        base, m = self.base, self.model
        dyn = base.dyn
        d = dyn.data
        f_push, p_push, Jc, bc, wmap, qfrc_push = frame_rows(base, q, v, t, push)
        G, g, arm_rows = self._ground_rows(wmap, qfrc_push, v)
        # With braking on, the bounds are braked once below, with the swing leg's own amax
        # (braking twice gives the same bounds).
        braking = self.cfg.brake_at_limits
        lo, hi = FeetPlantedController.acc_bounds(base, q, v) if braking else base.acc_bounds(q, v)
        # Task rows T a = tt with weights wt (preallocated, filled in place).
        T, tt, wt = self._T, self._tt, self._wt
        # Swing sole: on its B-spline and flat at the next frame (position-level rows at the
        # predicted pose q (+) dt qvel, like the stance contact rows: no overshoot, no lag when
        # feasible).
        sw = self.swing_site
        com = dyn.com_world_view  # read only this frame (no copy)
        vcom = dyn.com_velocity()
        tg = self.plan.targets(t)  # (CoM, velocity, acceleration) of the plan now
        if self._head is not None:
            neck = self._head.write(d.xmat, self.qpos_ref)
            if self._neck_rate is not None:
                self._neck_rate.update(*neck)
        if self.plan.ratio_met:
            self._retarget(t, com, vcom, tg)
        pr = base._pred  # kinematics at q (+) dt qvel, computed by contact_rows()
        mujoco.mj_jacSite(m, pr, self._T_swing_pos, self._T_swing_rot, sw)
        p_next = self.path(t + self.dt)
        # Touchdown: once the sole is nearly down, it stops where it is (no sliding back to the
        # planned point while skimming the ground) and levels, so the contact that plants it
        # has little velocity left to remove in one frame.
        sole = self._sole_now
        h_sole = float(sole[2])
        touchdown = h_sole < self.cfg.touchdown_height_m and t >= self._t_mid
        trim_dir = None  # while the landing trim acts, its direction (world xy, unit)
        if touchdown:
            # Skimming the ground, the sole closes on the (retargeted) landing point at no more
            # than touchdown_catch_up_mps instead of stopping where it is.
            gap_x, gap_y = float(p_next[0] - sole[0]), float(p_next[1] - sole[1])
            gap = math.hypot(gap_x, gap_y)
            step = self.cfg.touchdown_catch_up_mps * self.dt
            frac = min(1.0, step / gap) if gap > 1e-12 else 0.0
            p_next[0], p_next[1] = sole[0] + frac * gap_x, sole[1] + frac * gap_y
            if self.cfg.contact_by_ratio and self.plan.ratio_met:
                p_next[2], down, trimmed = self._height_by_rule(t, h_sole, com, vcom, tg[2])
                if trimmed is not None:  # the trim replaces the catch-up, at TRIM_XY_W
                    trim, trim_dir = trimmed
                    pt = self._prev_trim
                    if down and trim[0] * pt[0] + trim[1] * pt[1] < 0.0:
                        trim = (0.0, 0.0)  # no reversal as it lands: the sole only stops
                    self._prev_trim = trim
                    # Along the CoM's direction (which sets alpha) the sole goes where the trim
                    # puts it; across it, as the catch-up takes it (the rows are turned so
                    # below). Held still both ways, a 45 deg 400 N x 0.2 s step landed 1.1 cm
                    # short across, and did not capture.
                    ux, uy = trim_dir
                    along = (sole[0] + trim[0] - p_next[0]) * ux + (
                        sole[1] + trim[1] - p_next[1]
                    ) * uy
                    p_next[0], p_next[1] = p_next[0] + along * ux, p_next[1] + along * uy
                if down:  # this frame's touchdown rows allow the final descent
                    rho_f = self.cfg.final_descent_ratio
                    g[-len(self._sw_corners) :] += (self.cfg.touchdown_ratio - rho_f) * np.maximum(
                        self._corner_heights(), 0.0
                    )
            else:
                p_next[2] = self._next_height(t, h_sole, float(p_next[2]))
        if touchdown != self._wt_touchdown:  # the swing rows' weights switch at touchdown
            self._wt_touchdown = touchdown
            wt[3:6] = self.SWING_W if touchdown else self.SWING_ROT_W
        trimming = trim_dir is not None
        wt[0] = self.TRIM_XY_W if trimming else self.SWING_W  # along the trim's direction
        wt[1] = self.SWING_W
        wt[2] = (self.TRIM_Z_W if trimming else self.TOUCHDOWN_Z_W) if touchdown else self.SWING_W
        # Pelvis upright (its angular Jacobian and Jacobian derivative).
        mujoco.mj_jacBody(m, d, None, self._T_pelvis, self.pelvis)
        mujoco.mj_jacDot(m, d, None, self._jdr, self._pelvis_pos, self.pelvis)
        kc, kq, w0 = self.COM_KP, self.PELVIS_KP, self.POSTURE_W0
        mass = base.mass
        amax, own = self._own_amax, self._own_pos
        if step_kernels.AVAILABLE:
            a_ref = self._a_ref
            step_kernels.ss_tasks(q, v, self.dt, self._own_qadr, self._own_dofs, own, self._own_lo,
                                  self._own_hi, amax, lo, hi, p_next, self._pred_sole_pos,
                                  self.stance_site_rot, self._pred_sole_mat, tg, com, vcom,
                                  wmap.A, wmap.b, f_push, mass, kc, self.pelvis_rot,
                                  self._pelvis_mat, self._jdr, kq, w0, self.upper,
                                  self._upper_qadr, self.qpos_ref, T, tt, a_ref)  # fmt: skip
            if braking:  # in place: lo and hi are this frame's own arrays
                step_kernels.braking_bounds(lo, hi, q[base._hinge_qadr], v[6:], base.q_lo,
                                            base.q_hi, self._brake_amax, self.dt, lo, hi)  # fmt: skip
        else:
            # The swing leg is light and moves fast, the arms carry yaw momentum: their own
            # (larger) acceleration bounds.
            free = q[self._own_qadr] + v[self._own_dofs] * self.dt
            inv_dt2 = 1.0 / self.dt**2
            h_own = np.minimum(amax, (self._own_hi - free) * inv_dt2)
            hi[own] = h_own
            lo[own] = np.minimum(np.maximum(-amax, (self._own_lo - free) * inv_dt2), h_own)
            if braking:
                lo, hi = braking_bounds(lo, hi, q[base._hinge_qadr], v[6:], base.q_lo, base.q_hi,
                                        self._brake_amax, self.dt)  # fmt: skip
            tt[0:3] = (p_next - pr.site_xpos[sw]) * inv_dt2
            rot = rotation_error(self.stance_site_rot, pr.site_xmat[sw].reshape(3, 3))
            tt[3:6] = rot * inv_dt2
            # CoM on the IPM (from the ground reaction: m c'' = F + f_push + m g).
            c_t, v_t, a_t = tg
            np.multiply(wmap.A[:3], 1.0 / mass, out=T[6:9])
            c0 = (wmap.b[:3] + f_push) / mass
            c0[2] -= 9.81
            tt[6:9] = a_t + kc * (c_t - com) + 2.0 * np.sqrt(kc) * (v_t - vcom) - c0
            err = rotation_error(self.pelvis_rot, d.xmat[self.pelvis].reshape(3, 3))
            tt[9:12] = kq * err - (2.0 * np.sqrt(kq) * T[9:12] + self._jdr) @ v
            a_ref = posture_reference(q, v, w0, self.upper, self._upper_qadr, self.qpos_ref)
        if trim_dir is not None:  # the sole's horizontal rows, turned along and across it
            ux, uy = trim_dir
            r0, r1 = T[0].copy(), T[1].copy()
            T[0], T[1] = ux * r0 + uy * r1, ux * r1 - uy * r0
            t0, t1 = float(tt[0]), float(tt[1])
            tt[0], tt[1] = ux * t0 + uy * t1, ux * t1 - uy * t0
        speed_bounds(lo, hi, self._arm_pos, v[self._arm_dofs], self.cfg.arm_max_speed, self.dt)
        if self._neck_rate is not None:
            self._neck_rate.feed_forward(a_ref, w0)
        qp = TaskQP(Jc, bc, lo, hi, T, tt, wt, self.w_post, a_ref)
        i_tilt = len(g) - len(self._sw_corners) - 1  # the tilt row (see _ground_rows)
        solve = partial(twist_bounded_qp, base, self._twist, qp, G, g, ("single-support QP", t))
        qacc, iters = solve_keeping_arms_clear(self._tilt, g, i_tilt, arm_rows, solve)
        cx, cy, cz = com.tolist()
        omega = math.sqrt(9.81 / max(cz, 1e-3))
        cp = (cx + float(vcom[0]) / omega, cy + float(vcom[1]) / omega)
        return task_output("step", qacc, iters, wmap, self.polygon, cp, f_push,
                           p_push)  # fmt: skip
