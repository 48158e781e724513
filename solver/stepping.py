"""Balance by stepping (paper Sections 3-5): IPM plan, lower body by IK, upper body by the QP.

Pipeline of :func:`simulate_stepping` (dt = 0.01 s, world frame Z up, SI units):

1. **Feet planted first.** The feet-planted :func:`~.simulate.simulate` runs; ``auto`` timing steps
   from its ``needs_step`` frame (the capture-point prediction), but never before the reaction
   delay; ``immediate`` steps right after the delay (paper Fig. 9).
2. **Plan** (:mod:`.ipm`, :mod:`.swing`). Swing leg from the fall direction; the stance ankle is
   the pendulum's pivot; the pendulum is forward-simulated (push included) for the swing time; the
   landing ankle follows from ``alpha_c = r theta_c``. The stepping leg must reach: the CoM is
   lowered (stance knee bends) by the dip the swing hip needs, up to ``max_dip_m``; if that is
   not enough the foot lands earlier; if even the shortest swing cannot reach, the foot lands at
   the reach limit (the ratio is then not met, and more steps follow).
3. **Single support, each frame.** IK (:mod:`.ik`) over the root and both legs: stance sole
   fixed, CoM on the (dipped) IPM trajectory, swing sole on a B-spline with clearance, pelvis
   upright; the upper body is held as in the previous frame. The lower-body hinge accelerations
   that reach the IK pose next frame are equality rows of a QP (paper eq. 11-15) whose free
   variables are the upper body; it keeps the ZMP inside the stance foot's polygon, the contact
   unilateral and within friction. If no upper-body motion can (rare), the lower body becomes a
   heavily weighted soft target for that frame (counted in ``soft_ik_frames``).
4. **Contact.** The after-contact spring model (stiffness ``k_b``, :func:`~.ipm.simulate_spring_contact`)
   gives the impact the landing leg absorbs (its peak force and compression are reported); the
   whole-body motion then continues with the feet-planted controller in double support,
   re-planted where the feet are, with a reference pose that is upright over the new support
   (IK: both soles fixed, CoM over their midpoint, pelvis upright, standing upper body). If the
   capture point leaves the new support for ``capture_horizon_s`` (or no valid motion exists),
   another step starts from the frame it left.

Building blocks used from :mod:`.balance`: ``FeetPlantedController.contact_rows``,
``physics_rows``, ``acc_bounds``, ``weights``, ``hinges``, ``qidx``, and ``null_space``.
"""

import time
from dataclasses import dataclass, replace
from typing import Any, Literal

import mujoco
import numpy as np

from .balance import BalanceConfig, ControlOutput, FeetPlantedController, integrate, null_space
from .character import Character
from .errors import InvalidInputError, QPInfeasibleError
from .ik import IKTask, LegIK, rotation_error
from .ipm import IPMTrajectory, landing_ankle, simulate_ipm, simulate_spring_contact, tilt
from .motion_file import Motion
from .push import Push
from .qp import QPProblem, solve_qp
from .simulate import SimulationConfig, SimulationResult, peak_angles, simulate
from .support import support_polygon
from .swing import SwingPath, choose_swing_leg, keep_on_side, within_reach

LEGS = ("hip", "knee", "ankle")


@dataclass
class StepConfig:
    """Stepping parameters (SI units).

    Attributes:
        timing: ``"auto"`` (step when feet-planted balance is predicted lost) or ``"immediate"``
            (step right after the reaction delay).
        alpha_ratio: r = alpha_c / theta_c at foot contact (paper Table 1).
        leg_stiffness: k_b of the landing leg's spring (N/m, paper Fig. 4).
        swing_s: Swing time from lift-off to contact (s).
        min_swing_s: Shortest swing when landing earlier for reach (s).
        reach_fraction: Longest hip-to-ankle distance as a fraction of the straight leg.
        max_dip_m: How far the CoM may be lowered below the pendulum to let the leg reach (m).
        clearance_m: Swing-foot lift at mid-swing (m).
        min_width_m: The swing ankle stays this far to its own side of the stance ankle (m).
        max_steps: Steps allowed before the outcome is ``fell``.
    """

    timing: Literal["auto", "immediate"] = "auto"
    alpha_ratio: float = 1.20
    leg_stiffness: float = 18.5e3
    swing_s: float = 0.30
    min_swing_s: float = 0.20
    reach_fraction: float = 0.98
    max_dip_m: float = 0.06
    clearance_m: float = 0.05
    min_width_m: float = 0.10
    max_steps: int = 4

    def __post_init__(self) -> None:
        if self.timing not in ("auto", "immediate"):
            raise InvalidInputError(f"step timing must be auto or immediate, got {self.timing!r}")
        for name in ("alpha_ratio", "leg_stiffness", "swing_s", "min_swing_s", "reach_fraction"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise InvalidInputError(f"{name} must be a finite number > 0, got {v}")
        if self.min_swing_s > self.swing_s:
            raise InvalidInputError("min_swing_s must not exceed swing_s")


@dataclass
class StepPlan:
    """One planned step (world frame, m, s)."""

    stance: str
    swing: str
    t_lift: float
    t_contact: float
    ipm: IPMTrajectory
    dip_m: float
    landing_ankle: np.ndarray
    landing_site: np.ndarray
    theta_plan: float
    alpha_plan: float
    ratio_met: bool
    note: str = ""

    def com_target(self, t: float) -> np.ndarray:
        c, _ = self.ipm.sample(t)
        s = _smooth((t - self.t_lift) / (self.t_contact - self.t_lift))
        return c - np.array([0.0, 0.0, self.dip_m * s])


def _smooth(x: float) -> float:
    x = float(np.clip(x, 0.0, 1.0))
    return x * x * (3.0 - 2.0 * x)


def _leg_dofs(character: Character, side: str) -> list[int]:
    return character.dofs(*(f"{g}_{side}" for g in LEGS))


def plan_step(
    character: Character,
    data: mujoco.MjData,
    com: np.ndarray,
    com_vel: np.ndarray,
    t: float,
    push: Push,
    cfg: StepConfig,
    support: tuple[bool, bool] = (True, True),
) -> StepPlan:
    """Plan a step from the state held in ``data`` (kinematics and CoM computed) at time ``t``."""
    feet = character.feet
    ankle = {s: data.xpos[feet[s].body].copy() for s in "lr"}
    heading = com_vel[:2] if np.linalg.norm(com_vel[:2]) > 0.05 else np.asarray(push.force_world)
    left_axis = data.xmat[feet["l"].body].reshape(3, 3)[:2, 1]
    if all(support):
        swing = choose_swing_leg(heading, ankle["l"], ankle["r"], com[:2], left_axis)
    else:  # only the planted foot can be the stance
        swing = "r" if support[0] else "l"
    stance = "r" if swing == "l" else "l"
    pivot = ankle[stance]
    R_st = data.xmat[feet[stance].body].reshape(3, 3)
    left_axis = R_st[:2, 1]
    hip = data.xpos[character.body_id(f"thigh_{swing}")].copy()
    lm = character.skeleton.landmarks
    leg = np.linalg.norm(lm[f"hip_{swing}"] - lm[f"knee_{swing}"]) + np.linalg.norm(
        lm[f"knee_{swing}"] - lm[f"ankle_{swing}"]
    )
    reach = cfg.reach_fraction * leg
    ankle_h = float(ankle[swing][2])
    mass = character.total_mass
    ipm = simulate_ipm(pivot, com, com_vel, mass, t, cfg.swing_s, push.force_at)
    dt = float(character.model.opt.timestep)
    n_min = round(cfg.min_swing_s / dt)
    chosen = None
    for i in range(len(ipm.time) - 1, n_min - 1, -1):
        c_c = ipm.com[i]
        dip = 0.0
        for _ in range(4):  # landing point and dip depend on each other
            c_d = c_c - np.array([0.0, 0.0, dip])
            target, th, al = landing_ankle(c_d, pivot, cfg.alpha_ratio, ankle_h)
            hip_c = hip + (c_d - com)
            need = target - hip_c
            horiz2 = float(need[:2] @ need[:2])
            if horiz2 >= reach**2:
                dip = np.inf
                break
            # Lower the hip until the ankle is within reach.
            dip = max(0.0, dip + (-need[2]) - np.sqrt(reach**2 - horiz2) + 1e-3)
        if dip <= cfg.max_dip_m:
            chosen = (i, dip, target, th, al, True, "")
            break
    if chosen is None:  # even the shortest swing overreaches: land at the reach limit
        i = n_min
        dip = cfg.max_dip_m
        c_d = ipm.com[i] - np.array([0.0, 0.0, dip])
        target, th, al = landing_ankle(c_d, pivot, cfg.alpha_ratio, ankle_h)
        hip_c = hip + (c_d - com)
        vert = hip_c[2] - ankle_h
        horiz = np.sqrt(max(reach**2 - vert**2, 0.0))
        d = target[:2] - hip_c[:2]
        target[:2] = hip_c[:2] + d / max(np.linalg.norm(d), 1e-9) * horiz
        chosen = (i, dip, target, th, al, False, "landing clamped to leg reach")
    i, dip, target, th, al, ok, note = chosen
    xy, moved = keep_on_side(target[:2], pivot[:2], left_axis, swing, cfg.min_width_m)
    if moved:
        target[:2] = xy
        ok = False
        note = (note + "; " if note else "") + "landing moved to avoid crossing the stance leg"
    assert within_reach(target, hip + (ipm.com[i] - np.array([0, 0, dip]) - com), reach + 0.02)
    site_off = R_st @ character.model.site_pos[feet[swing].site]
    return StepPlan(
        stance=stance,
        swing=swing,
        t_lift=t,
        t_contact=float(ipm.time[i]),
        ipm=ipm,
        dip_m=float(dip),
        landing_ankle=target,
        landing_site=np.array([*(target[:2] + site_off[:2]), 0.0]),
        theta_plan=float(th),
        alpha_plan=float(al),
        ratio_met=bool(ok),
        note=note,
    )


def _anchor_matrix(rot0) -> np.ndarray:
    """Rotation matrix of a planted-foot anchor (a scipy Rotation or a w x y z quaternion)."""
    if hasattr(rot0, "as_matrix"):
        return rot0.as_matrix()
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(rot0, float))
    return R.reshape(3, 3)


class PositionContactController(FeetPlantedController):
    """Feet-planted controller whose contact rows put each planted sole exactly back on its
    anchor after the semi-implicit Euler step (first order in ``dt^2 qacc``).

    Rows ``J(q_pred) qacc = (anchor - x(q_pred)) / dt^2`` with ``q_pred = q (+) dt qvel`` (the
    pose reached with ``qacc = 0``): the acceleration-level rows with PD drift feedback leave a
    discretisation error ~ dt^2 Jdot qvel per step, which the fast swing makes exceed 1 mm.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._pred = mujoco.MjData(self.character.model)
        self._jp = np.zeros((3, self.character.nv))
        self._jr = np.zeros((3, self.character.nv))

    def contact_rows(self) -> tuple[np.ndarray, np.ndarray]:
        m, d, p = self.character.model, self.dyn.data, self._pred
        p.qpos[:] = d.qpos
        mujoco.mj_integratePos(m, p.qpos, d.qvel, self.dt)
        mujoco.mj_kinematics(m, p)
        mujoco.mj_comPos(m, p)
        rows, rhs = [], []
        for s, (pos0, rot0) in self.anchors.items():
            site = self.character.feet[s].site
            mujoco.mj_jacSite(m, p, self._jp, self._jr, site)
            R = p.site_xmat[site].reshape(3, 3)
            err = np.concatenate(
                [pos0 - p.site_xpos[site], rotation_error(_anchor_matrix(rot0), R)]
            )
            rows.append(np.vstack([self._jp, self._jr]))
            rhs.append(err / self.dt**2)
        return np.vstack(rows), np.concatenate(rhs)


class SingleSupportController:
    """One frame of single support: IK for the lower body, QP for the upper body."""

    def __init__(
        self,
        character: Character,
        qpos: np.ndarray,
        qpos_ref: np.ndarray,
        plan: StepPlan,
        balance: BalanceConfig,
        cfg: StepConfig,
        anchors: dict | None = None,
    ):
        self.character = character
        self.plan = plan
        self.cfg = cfg
        planted = (plan.stance == "l", plan.stance == "r")
        self.base = PositionContactController(character, qpos_ref, balance, planted=planted)
        self.base.plant(qpos)
        if anchors and plan.stance in anchors:  # the stance foot stays where it was planted
            self.base.anchors[plan.stance] = anchors[plan.stance]
        d = self.base.dyn.data
        self.dt = self.base.dt
        self.qpos_ref = np.asarray(qpos_ref, float)
        self.polygon = support_polygon(character, d, planted, balance.support_front_fraction)
        feet = character.feet
        st, sw = feet[plan.stance], feet[plan.swing]
        self.stance_site_pos = np.array(self.base.anchors[plan.stance][0], float)
        self.stance_site_rot = d.site_xmat[st.site].reshape(3, 3).copy()
        self.swing_site = sw.site
        pelvis = character.body_id("pelvis")
        yaw = np.arctan2(d.xmat[pelvis].reshape(3, 3)[1, 0], d.xmat[pelvis].reshape(3, 3)[0, 0])
        c, s = np.cos(yaw), np.sin(yaw)
        self.pelvis_rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.pelvis = pelvis
        lower = _leg_dofs(character, "l") + _leg_dofs(character, "r")
        self.lower = np.array(sorted(lower))
        self.upper = np.array([i for i in self.base.hinges if i not in set(lower)])
        self.ik = LegIK(character.model, np.concatenate([np.arange(6), self.lower]))
        self.path = SwingPath(
            d.site_xpos[sw.site].copy(),
            plan.landing_site,
            plan.t_lift,
            plan.t_contact - plan.t_lift,
            cfg.clearance_m,
            self.stance_site_pos[:2],
            self.stance_site_rot[:2, 1],
            plan.swing,
            cfg.min_width_m,
        )
        self.soft_frames = 0
        self._qtmp = np.zeros(character.model.nq)

    def step(self, q: np.ndarray, v: np.ndarray, t: float, push: Push) -> ControlOutput:
        """Accelerations for state ``(q, v)`` at time ``t`` (s)."""
        base, dt = self.base, self.dt
        t1 = t + dt
        tasks = [
            IKTask(
                "site_pos", self.stance_site_pos, 10.0, self.character.feet[self.plan.stance].site
            ),
            IKTask(
                "site_rot", self.stance_site_rot, 3.0, self.character.feet[self.plan.stance].site
            ),
            IKTask("com", self.plan.com_target(t1), 5.0),
            IKTask("site_pos", self.path(t1), 3.0, self.swing_site),
            IKTask("site_rot", self.stance_site_rot, 0.5, self.swing_site),
            IKTask("body_rot", self.pelvis_rot, 0.3, self.pelvis),
        ]
        guess = q.copy()
        mujoco.mj_integratePos(self.character.model, guess, v, dt)
        q_ik, _ = self.ik.solve(guess, tasks, iterations=2)
        qi = base.qidx[self.lower]
        a_low = ((q_ik[qi] - q[qi]) / dt - v[self.lower]) / dt

        dyn = base.dyn
        dyn.update(q, v)
        f_push = push.force_at(t)
        qfrc_push = dyn.push_generalized_force(push, f_push)
        Jc, bc = base.contact_rows()
        wmap = dyn.ground_wrench_map(qfrc_push)
        G, g = base.physics_rows(wmap, self.polygon, base.config.zmp_margin_m)
        lo, hi = base.acc_bounds(q, v)
        nv = len(v)
        a_ref = np.zeros(nv)
        # Upper body: a critically damped return to the reference posture (kinematic gains).
        w0 = 6.0
        qu = base.qidx[self.upper]
        a_ref[self.upper] = w0**2 * (self.qpos_ref[qu] - q[qu]) - 2 * w0 * v[self.upper]
        a_ref[self.lower] = a_low
        pos_low = np.searchsorted(base.hinges, self.lower)
        lo[pos_low] = np.minimum(lo[pos_low], a_low)
        hi[pos_low] = np.maximum(hi[pos_low], a_low)
        qacc = None
        for soft in (False, True):
            w = base.weights.copy()
            if soft:
                E, e = Jc, bc
                w[self.lower] = 1e3
            else:
                E = np.vstack([Jc, np.eye(nv)[self.lower]])
                e = np.concatenate([bc, a_low])
            a_p, N = null_space(E, e)
            WN = w[:, None] * N
            H = N.T @ WN + 1e-9 * np.eye(N.shape[1])
            f = WN.T @ (a_p - a_ref)
            Bh = N[base.hinges]
            ah_p = a_p[base.hinges]
            A = np.vstack([G @ N, Bh])
            up = np.concatenate([g - G @ a_p, hi - ah_p])
            low = np.concatenate([np.full(len(g), -1e30), lo - ah_p])
            sol = solve_qp(QPProblem(H, f, A, low, up), base.config.qp_solver)
            # Accept only a solution that really meets the ground-physics rows.
            if sol.found and np.all(G @ (a_p + N @ sol.x) <= g + 1e-6 * (1 + np.abs(g))):
                qacc = a_p + N @ sol.x
                self.soft_frames += int(soft)
                break
        if qacc is None:
            raise QPInfeasibleError(f"single-support QP infeasible at t={t:.2f} s")
        grf, zmp = wmap.evaluate(qacc)
        com = dyn.com_world
        omega = np.sqrt(9.81 / max(com[2], 1e-3))
        cp = com[:2] + dyn.com_velocity()[:2] / omega
        return ControlOutput(
            qacc=qacc,
            phase="step",
            grf=grf,
            zmp=zmp,
            zmp_margin=self.polygon.signed_distance(zmp[:2]),
            capture_margin=self.polygon.signed_distance(cp),
            push_force=f_push,
            push_point=dyn.push_point_world(push),
            qp_iterations=sol.iterations,
        )


def recovery_reference(character: Character, qpos: np.ndarray, stand: np.ndarray) -> np.ndarray:
    """Upright pose over the current feet: both soles where they are, CoM over their midpoint,
    pelvis upright (current yaw), upper body as in ``stand``."""
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    feet = character.feet
    q = np.array(qpos, float)
    lower = _leg_dofs(character, "l") + _leg_dofs(character, "r")
    qidx = np.array([m.jnt_qposadr[m.dof_jntid[i]] for i in range(m.nv)])
    upper = [i for i in range(6, m.nv) if i not in set(lower)]
    q[qidx[upper]] = stand[qidx[upper]]
    mid = 0.5 * (d.site_xpos[feet["l"].site] + d.site_xpos[feet["r"].site])
    pel = d.xmat[1].reshape(3, 3)
    yaw = np.arctan2(pel[1, 0], pel[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    tasks = [IKTask("com_xy", mid, 1.0), IKTask("body_rot", np.array(
        [[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), 1.0, 1)]  # fmt: skip
    for f in feet.values():
        tasks.append(IKTask("site_pos", d.site_xpos[f.site].copy(), 10.0, f.site))
        tasks.append(IKTask("site_rot", d.site_xmat[f.site].reshape(3, 3).copy(), 5.0, f.site))
    ik = LegIK(m, np.concatenate([np.arange(6), np.array(sorted(lower))]), damping=1e-3)
    q, _ = ik.solve(q, tasks, iterations=40)
    # Keep the knees bent a little: straight knees make the two-foot contact rank deficient.
    return q


_KEYS = ("qpos", "qvel", "qacc", "phase", "grf", "zmp", "zmp_margin", "cp_margin", "com",
         "push_force", "push_point", "body_pos", "body_quat", "support")  # fmt: skip


def simulate_stepping(
    character: Character,
    push: Push,
    config: SimulationConfig | None = None,
    step: StepConfig | None = None,
    initial_qpos: np.ndarray | None = None,
) -> SimulationResult:
    """Simulate a push with stepping allowed; outcome ``balanced``, ``stepped`` or ``fell``."""
    config = config or SimulationConfig()
    step = step or StepConfig()
    character.body_id(push.body)
    m = character.model
    dt = float(m.opt.timestep)
    n_total = round(config.total_s / dt) + 1
    k_react = round((push.start_s + config.delay_s) / dt)
    if step.timing == "auto":
        pre = simulate(character, push, config, initial_qpos)
        if pre.outcome == "balanced":
            pre.summary["steps"] = 0
            pre.summary["step_lengths_m"] = []
            pre.summary["contacts"] = []
            return pre
        k_start = int(pre.summary["needs_step_frame"])
    else:
        k_start = -1
    if k_start < k_react < n_total:
        # The body cannot step before it reacts: stay feet-planted until the delay has passed.
        cfg_pre = replace(config, total_s=k_react * dt, capture_horizon_s=1e3)
        pre = simulate(character, push, cfg_pre, initial_qpos)
        k_start = int(pre.summary.get("needs_step_frame", k_react))
    k_start = max(0, min(k_start, len(pre.motion.qpos) - 1))
    stand = pre.motion.qpos[0].copy()
    mot = pre.motion
    rec: dict[str, list] = {k: [] for k in _KEYS}
    for k in range(k_start):
        for key, src in (("qpos", mot.qpos), ("qvel", mot.qvel), ("qacc", mot.qacc),
                         ("phase", mot.phase), ("grf", mot.grf), ("zmp", mot.zmp),
                         ("com", mot.com), ("push_force", mot.push_force),
                         ("push_point", mot.push_point), ("body_pos", mot.body_pos),
                         ("body_quat", mot.body_quat)):  # fmt: skip
            rec[key].append(src[k])
        rec["zmp_margin"].append(np.nan)
        rec["cp_margin"].append(np.nan)
        rec["support"].append((True, True))
    step_times = list(pre.step_times_s[:k_start])
    q, v = mot.qpos[k_start].copy(), mot.qvel[k_start].copy()
    k = k_start
    bal = replace(config.balance, delay_s=config.delay_s)
    contacts: list[dict[str, Any]] = []
    failure: str | None = None
    fail_frame: int | None = None
    com_stand = float(mot.com[0, 2])
    data = mujoco.MjData(m)
    first = FeetPlantedController(character, stand, bal)
    first.plant(stand)
    anchors = dict(first.anchors)  # where each planted foot was put down

    def record(out: ControlOutput, dd: mujoco.MjData, support: tuple[bool, bool]) -> None:
        for key, val in (("qpos", q.copy()), ("qvel", v.copy()), ("qacc", out.qacc),
                         ("phase", out.phase), ("grf", out.grf), ("zmp", out.zmp),
                         ("zmp_margin", out.zmp_margin), ("cp_margin", out.capture_margin),
                         ("com", dd.subtree_com[0].copy()), ("push_force", out.push_force),
                         ("push_point", out.push_point), ("body_pos", dd.xpos[1:].copy()),
                         ("body_quat", dd.xquat[1:].copy()), ("support", support)):  # fmt: skip
            rec[key].append(val)

    support = (True, True)
    while k < n_total and failure is None:
        if len(contacts) >= step.max_steps:
            failure, fail_frame = f"still not balanced after {step.max_steps} steps", k
            break
        # -- plan and swing -----------------------------------------------------------------
        data.qpos[:] = q
        data.qvel[:] = v
        mujoco.mj_fwdPosition(m, data)
        jc = np.zeros((3, m.nv))
        mujoco.mj_jacSubtreeCom(m, data, jc, 1)
        com, vcom = data.subtree_com[1].copy(), jc @ v
        plan = plan_step(character, data, com, vcom, k * dt, push, step, support)
        lift_ankle = data.xpos[character.feet[plan.swing].body].copy()
        ss = SingleSupportController(character, q, stand, plan, bal, step, anchors)
        sup = (plan.stance == "l", plan.stance == "r")
        k_contact = k + round((plan.t_contact - plan.t_lift) / dt)
        try:
            while k < min(k_contact, n_total):
                t0 = time.perf_counter()
                out = ss.step(q, v, k * dt, push)
                step_times.append(time.perf_counter() - t0)
                record(out, ss.base.dyn.data, sup)
                q, v = integrate(m, q, v, out.qacc, dt)
                k += 1
        except QPInfeasibleError as err:
            failure, fail_frame = f"no physically valid single-support motion ({err})", k
            break
        if k >= n_total:
            break
        # -- contact ------------------------------------------------------------------------
        data.qpos[:] = q
        data.qvel[:] = v
        mujoco.mj_fwdPosition(m, data)
        mujoco.mj_jacSubtreeCom(m, data, jc, 1)
        com, vcom = data.subtree_com[1].copy(), jc @ v
        feet = character.feet
        st_ank = data.xpos[feet[plan.stance].body].copy()
        sw_ank = data.xpos[feet[plan.swing].body].copy()
        theta_c, alpha_c = tilt(com - st_ank), tilt(com - sw_ank)
        theta_ipm = float(plan.ipm.theta()[min(k_contact - round(plan.t_lift / dt),
                                                len(plan.ipm.time) - 1)])  # fmt: skip
        spring = simulate_spring_contact(st_ank, sw_ank, com, vcom, character.total_mass,
                                         step.leg_stiffness)  # fmt: skip
        contacts.append({
            "frame": k, "time_s": round(k * dt, 3), "swing": plan.swing,
            "theta_c": round(theta_c, 5), "alpha_c": round(alpha_c, 5),
            "ratio": round(alpha_c / theta_c, 4) if theta_c > 1e-6 else None,
            "theta_ipm": round(theta_ipm, 5),
            "lean_gap": round(abs(theta_c - theta_ipm) / max(theta_ipm, 1e-6), 4),
            "step_length_m": round(float(np.linalg.norm(sw_ank[:2] - lift_ankle[:2])), 4),
            "swing_s": round(plan.t_contact - plan.t_lift, 3), "dip_m": round(plan.dip_m, 4),
            "ratio_met": plan.ratio_met, "note": plan.note, "soft_ik_frames": ss.soft_frames,
            "spring_peak_force_n": round(spring.max_force_n, 1),
            "spring_compression_m": round(spring.max_compression_m, 4),
        })  # fmt: skip
        # -- double support and recovery ----------------------------------------------------
        ref = recovery_reference(character, q, stand)
        ds = PositionContactController(character, ref, bal, planted=(True, True))
        ds.plant(q)
        ds.anchors[plan.stance] = anchors[plan.stance]
        anchors = dict(ds.anchors)
        support = (True, True)
        exit_frame: int | None = None
        redo = False
        while k < n_total:
            t0 = time.perf_counter()
            try:
                out = ds.step(q, v, k * dt, push)
            except QPInfeasibleError:
                exit_frame = k if exit_frame is None else exit_frame
                redo = True
                break
            step_times.append(time.perf_counter() - t0)
            record(out, ds.dyn.data, support)
            if out.capture_margin < 0.0:
                if exit_frame is None:
                    exit_frame = k
                elif (k - exit_frame) * dt > config.capture_horizon_s:
                    redo = True
                    break
            else:
                exit_frame = None
            if rec["com"][-1][2] < 0.6 * com_stand:
                failure, fail_frame = "CoM fell below 60 % of standing height", k
                break
            q, v = integrate(m, q, v, out.qacc, dt)
            k += 1
        if redo and failure is None:
            # Another step, from the frame the capture point left the new support.
            exit_frame = max(exit_frame, contacts[-1]["frame"])
            if exit_frame < len(rec["qpos"]):
                q, v = rec["qpos"][exit_frame].copy(), rec["qvel"][exit_frame].copy()
                for key in _KEYS:
                    del rec[key][exit_frame:]
                del step_times[exit_frame:]
                k = exit_frame
            # else: no valid double-support frame at all; (q, v) is the contact state.
    outcome = "fell" if failure is not None else "stepped"
    return _result(character, push, config, rec, step_times, outcome, failure, fail_frame,
                   contacts, stand)  # fmt: skip


def _result(character, push, config, rec, step_times, outcome, failure, fail_frame, contacts,
            stand) -> SimulationResult:  # fmt: skip
    n = len(rec["qpos"])
    arr = {k: np.asarray(rec[k]) for k in _KEYS}
    motion = Motion(
        time=np.arange(n) * float(character.model.opt.timestep),
        qpos=arr["qpos"], qvel=arr["qvel"], qacc=arr["qacc"], model_xml=character.xml,
        dof_names=list(character.dof_names), body_names=list(character.body_names),
        body_pos=arr["body_pos"], body_quat=arr["body_quat"], push_force=arr["push_force"],
        push_point=arr["push_point"], phase=arr["phase"].astype(str),
        support=arr["support"].astype(bool), com=arr["com"], zmp=arr["zmp"], grf=arr["grf"],
    )  # fmt: skip
    st = np.asarray(step_times)
    is_step = motion.phase == "step"
    s: dict[str, Any] = {
        "outcome": outcome,
        "strategies": list(dict.fromkeys(motion.phase.tolist())),
        "steps": len(contacts),
        "step_lengths_m": [c["step_length_m"] for c in contacts],
        "contacts": contacts,
        "qp_frames": int(np.sum(motion.phase == "qp")),
        "step_frames": int(np.sum(is_step)),
        "duration_s": round(float(motion.time[-1]), 3) if n else 0.0,
        "push": push.summary(),
        "peak_angles_deg": {k: round(v, 2) for k, v in peak_angles(character, motion.qpos).items()},
        "controller_time_s": round(float(st.sum()), 5),
        "step_time_median_us": round(float(np.median(st) * 1e6), 1) if len(st) else None,
        "stepping_time_median_us": round(float(np.median(st[is_step[: len(st)]]) * 1e6), 1)
        if np.any(is_step[: len(st)]) else None,
        "qp_solver": config.balance.qp_solver,
    }  # fmt: skip
    if failure is not None:
        s["reason"] = failure
        s["fell_frame"] = int(fail_frame) if fail_frame is not None else n - 1
    if n > 1:
        s["final_com_speed_mps"] = round(float(np.linalg.norm(motion.com[-1] - motion.com[-2])
                                               / motion.dt), 4)  # fmt: skip
        s["final_com_height_ratio"] = round(float(motion.com[-1, 2] / motion.com[0, 2]), 4)
    motion.summary = s
    return SimulationResult(motion, outcome, s, st)
