"""Feet-planted balance: PD posture control and the ZMP-constrained QP (paper Sections 2 and 5).

Each control step (dt = 0.01 s) chooses the joint accelerations ``qacc`` of the whole model (the
free root included) from the state ``(q, qvel)``:

1. **Contact.** Planted feet must not move: ``J_c qacc = -Jdot_c qvel - Kp e - Kd J_c qvel``,
   where ``J_c`` stacks the 6-D Jacobians of the planted soles and ``e`` is each sole's pose error
   from where it was planted; the feedback stops integration drift.
2. **PD.** Posture torques ``tau_pd`` (see :mod:`.posture`) drive the hinges toward the reference
   pose. Their effect, with the push and the contact, is the constrained forward dynamics
   ``a_pd = argmin (a - a_free)^T M (a - a_free)  s.t. contact`` (Gauss's principle), solved in the
   null space of ``J_c``. This is the motion PD control alone would make.
3. **Ground physics.** The ground reaction is affine in ``qacc`` (:mod:`.dynamics`). Every frame's
   motion must have ``F_z >= f_min``, the ZMP inside the support polygon shrunk by a margin, and
   the tangential force inside an inscribed friction pyramid (octagonal, so ``|F_t| <= mu F_z``).
4. **The QP** (paper eq. 11–15)::

       min  (a - a_ref)^T A (a - a_ref)
       s.t. contact (equality, eliminated through the null space of J_c)
            ZMP-in-support, unilateral, friction (linear inequalities)
            joint-range and acceleration bounds (eq. 14)

   with ``a_ref = a_pd``. Whenever PD motion is physically valid it is the solution, so PD and QP
   join without a jump; the paper's eq. 11 is the special case ``a_ref = 0``. ``A`` is diagonal by
   joint group (:data:`DEFAULT_WEIGHTS`): cheap arms, spine and hips carry the balance (arms
   rotate, the body bends), costly knees, ankles and root.

Phases (Section 2): ``pd`` while PD motion is valid; when it would put the ZMP outside the support,
``qp`` — but not before the reaction delay after the push has begun. During the delay the body is
not yet reacting: ``delay`` makes the spine, neck and arms follow ``a_pd`` exactly (equality
rows), penalises hips and knees, leaves the ankles free, and still holds the ZMP in the support, so
where the ground cannot resist the push the body pivots rigidly about the ankles with its CoP on
the edge of the feet, like an inverted pendulum. ``qp`` returns to ``pd`` once PD motion has been
valid for a few frames and the capture point is back inside the support.

The ``ankle`` strategy (for comparison) keeps the delay's rule in the QP as well, and also makes
the hips follow PD: only ankles and knees can balance.

Straight knees make the contact rows rank deficient; the null space is taken from an SVD with a
rank tolerance, so the problem stays well posed, and the knee range is a hard bound.
"""

from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np
from scipy.linalg import lapack

from .character import Character
from .dynamics import GRAVITY, Dynamics, GroundWrenchMap
from .errors import QPInfeasibleError
from .posture import hinge_qpos_index, holding_torque, pd_gains, pd_torque
from .push import Push
from .qp import QPProblem, solve_qp
from .support import SupportPolygon, support_polygon

#: Diagonal of the weight matrix A of eq. 11, by joint-group prefix.
DEFAULT_WEIGHTS: dict[str, float] = {
    "root": 10.0,
    "lumbar": 3.0,
    "thorax": 3.0,
    "neck": 3.0,
    "shoulder": 0.02,
    "elbow": 0.1,
    "hip": 0.1,
    "knee": 10.0,
    "ankle": 0.3,
}
UPPER_BODY = ("lumbar", "thorax", "neck", "shoulder", "elbow")
_FRICTION_DIRS = np.array(
    [[np.cos(a), np.sin(a)] for a in np.linspace(0.0, 2 * np.pi, 8, endpoint=False)]
)


@dataclass
class BalanceConfig:
    """Parameters of the feet-planted controller (SI units).

    Attributes:
        delay_s: Reaction delay after the push starts before the QP may engage (s).
        strategy: ``"whole_body"`` (the paper's) or ``"ankle"`` (upper body and hips follow PD).
        weights: Diagonal of A (eq. 11) by joint-group prefix.
        zmp_margin_m: The ZMP constraint uses the support polygon shrunk by this (m).
        support_front_fraction: The controller's support polygon ends at this fraction of the
            sole length from the heel (the ball of the foot: toes bend and carry little load).
        friction: Coulomb coefficient mu between sole and ground.
        min_normal_fraction: Lower bound on F_z as a fraction of body weight (unilateral contact).
        max_joint_acc: Bound on hinge accelerations (rad/s^2), eq. 14.
        contact_kp, contact_kd: Feedback on planted-foot pose error (1/s^2, 1/s).
        kappa, zeta: PD gain parameters (see :mod:`.posture`).
        recover_frames: Valid PD frames in a row needed to return from ``qp`` to ``pd``.
        com_weight: Weight (s^4) of the capture-point task in the ``qp`` phase (see
            :meth:`FeetPlantedController._com_task`).
        capture_gain: Rate at which the capture-point task pulls the capture point back inside,
            in units of the pendulum's omega = sqrt(g / z_com).
        capture_task_margin_m: The capture-point task acts while the capture point is less than
            this far (m) inside the support's edge and pulls it back to that distance.
        qp_solver: QP backend (``"daqp"``; ``"slsqp"`` only for benchmarks).
    """

    delay_s: float = 0.2
    strategy: Literal["whole_body", "ankle"] = "whole_body"
    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    zmp_margin_m: float = 0.005
    support_front_fraction: float = 0.9
    friction: float = 0.8
    min_normal_fraction: float = 0.05
    max_joint_acc: float = 80.0
    contact_kp: float = 400.0
    contact_kd: float = 40.0
    kappa: dict[str, float] | None = None
    zeta: float = 0.7
    recover_frames: int = 5
    com_weight: float = 2000.0
    capture_gain: float = 1.0
    capture_task_margin_m: float = 0.03
    qp_solver: str = "daqp"


@dataclass
class ControlOutput:
    """What one control step decided, for state ``(q, qvel)`` at time ``t``."""

    qacc: np.ndarray
    phase: str
    grf: np.ndarray  # (3,) N
    zmp: np.ndarray  # (3,) m
    zmp_margin: float  # signed distance of the ZMP inside the support polygon (m)
    capture_margin: float  # signed distance of the capture point inside the support (m)
    push_force: np.ndarray
    push_point: np.ndarray
    qp_iterations: int = 0


def null_space(E: np.ndarray, e: np.ndarray, rtol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """(particular solution, null-space basis) of ``E a = e`` by SVD with rank truncation."""
    U, s, Vt = np.linalg.svd(E, full_matrices=True)
    r = int(np.sum(s > rtol * s[0])) if s.size else 0
    a_p = Vt[:r].T @ ((U[:, :r].T @ e) / s[:r])
    return a_p, Vt[r:].T


def _constrained_dynamics(
    dyn: Dynamics, diagonal: np.ndarray, rhs: np.ndarray, J: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """``argmin (a - a_free)^T M_e (a - a_free)  s.t.  J a = b`` (Gauss's principle), where
    ``M_e = M + diag(diagonal)`` and ``a_free = M_e^-1 rhs``.

    Through the Schur complement: ``a = a_free + M_e^-1 J^T lam`` with
    ``(J M_e^-1 J^T) lam = b - J a_free``, using MuJoCo's sparse factorisation. If the constraint
    rows are rank deficient (straight knees), the null-space form with an SVD rank cut takes over.
    """
    X = dyn.solve_inertia(diagonal, np.vstack([rhs, J]))
    a_free, MiJt = X[0], X[1:].T
    _, lam, info = lapack.dposv(J @ MiJt, b - J @ a_free)
    if info == 0:
        a = a_free + MiJt @ lam
        r = J @ a - b
        if r @ r < 1e-12 * (1.0 + b @ b):
            return a
    M = dyn.M + np.diag(diagonal)
    a_p, N = null_space(J, b)
    NtM = N.T @ M
    return a_p + N @ np.linalg.solve(NtM @ N, N.T @ rhs - NtM @ a_p)


class FeetPlantedController:
    """The feet-planted balance controller; one instance per simulation (it keeps the mode)."""

    def __init__(
        self,
        character: Character,
        qpos_ref: np.ndarray,
        config: BalanceConfig | None = None,
        planted: tuple[bool, bool] = (True, True),
    ):
        self.character = character
        self.config = config or BalanceConfig()
        self.dyn = Dynamics(character)
        m = character.model
        self.dt = float(m.opt.timestep)
        self.qpos_ref = np.array(qpos_ref, dtype=float)
        self.gains = pd_gains(character, self.qpos_ref, self.config.kappa, self.config.zeta)
        self._pd_inertia = self.dt * self.gains.kd + self.dt**2 * self.gains.kp
        self.qidx = hinge_qpos_index(character)
        self.hinges = np.flatnonzero(self.qidx >= 0)
        self._hinge_qadr = self.qidx[self.hinges]
        lo = m.jnt_range[m.dof_jntid[self.hinges], 0].copy()
        hi = m.jnt_range[m.dof_jntid[self.hinges], 1].copy()
        q0 = self.qpos_ref[self.qidx[self.hinges]]
        # A reference pose outside a range (a rig resting with locked knees) widens that range.
        self.q_lo, self.q_hi = np.minimum(lo, q0), np.maximum(hi, q0)
        self.weights = self._weight_vector(self.config.weights)
        self.planted = planted
        self._planted_sides = [s for s, on in zip("lr", planted, strict=True) if on]
        k = 6 * len(self._planted_sides)
        self._Jc, self._Jdc = np.zeros((k, m.nv)), np.zeros((k, m.nv))
        self._err, self._quat, self._rot_err = np.zeros(k), np.zeros(4), np.zeros(3)
        self._rows_cache: tuple | None = None
        self.anchors: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # sole position, quat
        self.mode = "pd"
        self._valid_streak = 0
        self.mass = character.total_mass
        self.upper_dofs = np.array(character.dofs(*UPPER_BODY))
        self.hip_dofs = np.array(character.dofs("hip"))
        self.knee_dofs = np.array(character.dofs("knee"))
        self.ankle_dofs = np.array(character.dofs("ankle"))

    def _weight_vector(self, weights: dict[str, float]) -> np.ndarray:
        w = np.ones(self.character.nv)
        for g, idx in self.character.groups.items():
            key = next((k for k in weights if g.startswith(k)), None)
            if key is not None:
                w[idx] = weights[key]
        return w

    def plant(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
        """Anchor the planted feet where they are in state ``qpos``."""
        self.dyn.update(qpos, np.zeros(self.character.nv) if qvel is None else qvel)
        d = self.dyn.data
        for s, on in zip("lr", self.planted, strict=True):
            if on:
                site = self.character.feet[s].site
                quat = np.zeros(4)
                mujoco.mju_mat2Quat(quat, d.site_xmat[site])
                self.anchors[s] = (d.site_xpos[site].copy(), quat)
        Jc = np.vstack([self.dyn.site_jacobian(self.character.feet[s].site) for s in self.anchors])
        self.tau_hold = holding_torque(self.character, self.qpos_ref, Jc)
        # Planted feet do not move (to within the drift feedback), so neither does the polygon.
        self.polygon = support_polygon(
            self.character, d, self.planted, self.config.support_front_fraction
        )

    # -- pieces of one step -------------------------------------------------------------------

    def contact_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """``(J_c, b_c)``: planted soles' 6-D Jacobians and the accelerations they must have."""
        d = self.dyn.data
        m = self.dyn.model
        cfg = self.config
        J, Jd, err = self._Jc, self._Jdc, self._err
        quat, rot_err = self._quat, self._rot_err
        for i, s in enumerate(self._planted_sides):
            site = self.character.feet[s].site
            r = slice(6 * i, 6 * i + 3)
            w = slice(6 * i + 3, 6 * i + 6)
            mujoco.mj_jacSite(m, d, J[r], J[w], site)
            mujoco.mj_jacDot(m, d, Jd[r], Jd[w], d.site_xpos[site], int(m.site_bodyid[site]))
            pos0, quat0 = self.anchors[s]
            mujoco.mju_mat2Quat(quat, d.site_xmat[site])
            mujoco.mju_subQuat(rot_err, quat, quat0)  # body-frame rotation vector quat0 -> quat
            err[r] = d.site_xpos[site] - pos0
            err[w] = d.site_xmat[site].reshape(3, 3) @ rot_err
        vel = J @ d.qvel
        return J.copy(), -(Jd @ d.qvel) - cfg.contact_kp * err - cfg.contact_kd * vel

    def acc_bounds(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hinge acceleration bounds (rad/s^2): eq. 14's ``|qacc| <= max_joint_acc``, tightened
        so the next step stays inside the joint range (semi-implicit Euler:
        ``q' = q + dt v + dt^2 qacc``)."""
        dt, amax = self.dt, self.config.max_joint_acc
        free = q[self._hinge_qadr] + v[self.hinges] * dt
        upper = np.minimum(amax, (self.q_hi - free) / dt**2)
        lower = np.minimum(np.maximum(-amax, (self.q_lo - free) / dt**2), upper)
        return lower, upper

    def physics_rows(
        self, wmap: GroundWrenchMap, poly: SupportPolygon, margin: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``G a <= g`` for ZMP-in-polygon, unilateral contact and friction."""
        P, c = self._row_projection(poly, margin)
        return P @ wmap.A, c - P @ wmap.b

    def _row_projection(self, poly: SupportPolygon, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """``(P, c)`` with ``G = P A_w`` and ``g = c - P b_w`` for the ground-wrench rows
        ``[F_x, F_y, F_z, p_x F_z, p_y F_z]`` (cached: the polygon is fixed while planted).

        ZMP edge (n, h): ``n . (p F_z) - (h - margin) F_z <= 0``; friction direction d:
        ``d . F_t - mu cos(pi/8) F_z <= 0``; unilateral: ``-F_z <= -f_min``.
        """
        key = (id(poly), margin)
        if self._rows_cache is not None and self._rows_cache[0] == key:
            return self._rows_cache[1]
        cfg = self.config
        K = len(poly.offsets)
        P = np.zeros((K + len(_FRICTION_DIRS) + 1, 5))
        P[:K, 3:5] = poly.normals
        P[:K, 2] = -(poly.offsets - margin)
        P[K:-1, 0:2] = _FRICTION_DIRS
        P[K:-1, 2] = -cfg.friction * np.cos(np.pi / 8)
        P[-1, 2] = -1.0
        c = np.zeros(len(P))
        c[-1] = -cfg.min_normal_fraction * self.mass * GRAVITY
        self._rows_cache = (key, (P, c), poly)  # keeps poly alive so its id stays unique
        return P, c

    # -- the step -----------------------------------------------------------------------------

    def step(self, q: np.ndarray, v: np.ndarray, t: float, push: Push) -> ControlOutput:
        """Accelerations for state ``(q, v)`` at time ``t`` (s)."""
        cfg = self.config
        dyn = self.dyn
        dyn.update(q, v)
        f_push = push.force_at(t)
        p_push = dyn.push_point_world(push)
        qfrc_push = dyn.push_generalized_force(push, f_push)
        Jc, bc = self.contact_rows()
        # Stable PD: the torque uses the next step's position and velocity, so stiff gains on
        # light segments stay stable at dt = 0.01 s (damping and stiffness enter the inertia).
        tau = self.tau_hold + pd_torque(self.gains, q, v, self.qpos_ref, self._hinge_qadr, self.dt)
        rhs = tau + qfrc_push - dyn.bias
        a_pd = _constrained_dynamics(dyn, self._pd_inertia, rhs, Jc, bc)

        wmap = dyn.ground_wrench_map(qfrc_push)
        poly = self.polygon
        # Check PD motion through its 5 ground-wrench numbers; the full rows G (len x nv) are
        # only formed when a QP is needed.
        P, c = self._row_projection(poly, cfg.zmp_margin_m)
        y_pd = wmap.A @ a_pd + wmap.b
        physics_ok = bool((P @ y_pd - c).max() <= 1e-9)
        lower, upper = self.acc_bounds(q, v)
        ah = a_pd[self.hinges]
        bounds_ok = bool(min((ah - lower).min(), (upper - ah).min()) >= -1e-6)

        cp_margin = self._capture_margin(poly)
        reacting = t < push.start_s or t >= push.start_s + cfg.delay_s
        if physics_ok:
            self._valid_streak += 1
        else:
            self._valid_streak = 0
        if self.mode == "qp" and self._valid_streak >= cfg.recover_frames and cp_margin > 0.0:
            self.mode = "pd"
        if not physics_ok and reacting:
            self.mode = "qp"

        iterations = 0
        if self.mode == "pd" and physics_ok and bounds_ok:
            qacc, phase = a_pd, "pd"
        else:
            if self.mode == "qp":
                phase = "qp"
            elif physics_ok:
                phase = "pd"  # only the joint bounds bind
            else:
                phase = "delay"
            # The capture-point task only acts while the capture point is near or beyond the
            # support's edge; once it is inside, posture (a_pd) takes over again, so the arms
            # and trunk are not driven further than the push needs.
            task = self._com_task(wmap, f_push, poly) if phase == "qp" else None
            G, g = self.physics_rows(wmap, poly, cfg.zmp_margin_m)
            qacc, iterations = self._solve(phase, a_pd, Jc, bc, G, g, lower, upper, task)
        grf, zmp = wmap.evaluate(qacc)
        return ControlOutput(
            qacc=qacc,
            phase=phase,
            grf=grf,
            zmp=zmp,
            zmp_margin=poly.signed_distance(zmp[:2]),
            capture_margin=cp_margin,
            push_force=f_push,
            push_point=p_push,
            qp_iterations=iterations,
        )

    def _capture_margin(self, poly: SupportPolygon) -> float:
        com = self.dyn.com_world
        vcom = self.dyn.com_velocity()
        omega = np.sqrt(GRAVITY / max(com[2], 1e-3))
        self._capture = (com[:2] + vcom[:2] / omega, vcom[:2], omega)
        return poly.signed_distance(self._capture[0])

    def _com_task(
        self, wmap: GroundWrenchMap, f_push: np.ndarray, poly: SupportPolygon
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Least-squares rows ``C a + c`` asking the CoM acceleration to pull the capture point
        back to ``capture_task_margin_m`` inside the support; ``None`` while it is inside that.

        The capture point obeys ``dxi/dt = xd + xdd/omega``. Asking ``dxi/dt = k e n`` (``e`` how
        far it is short of the margin, ``n`` the inward normal of the nearest edge,
        ``k = capture_gain * omega``) gives the CoM acceleration the QP should approach. With the
        ZMP pinned to the edge of the feet it can do so only by changing the angular momentum
        about the CoM: rotating the arms and bending at the hips and spine.
        """
        xi, vcom, omega = self._capture
        dist = poly.offsets - poly.normals @ xi
        edge = int(np.argmin(dist))
        shortfall = self.config.capture_task_margin_m - dist[edge]
        if shortfall <= 0.0:
            return None
        k = self.config.capture_gain * omega
        target = omega * (-k * shortfall * poly.normals[edge] - vcom)
        C = wmap.A[0:2] / self.mass
        c = (wmap.b[0:2] + f_push[0:2]) / self.mass - target
        return C, c

    def _solve(
        self,
        phase: str,
        a_pd: np.ndarray,
        Jc: np.ndarray,
        bc: np.ndarray,
        G: np.ndarray,
        g: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        com_task: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, int]:
        cfg = self.config
        nv = len(a_pd)
        w = self.weights.copy()
        follow = np.array([], dtype=int)
        if phase == "delay" or cfg.strategy == "ankle":
            follow = self.upper_dofs
            if cfg.strategy == "ankle":
                follow = np.concatenate([follow, self.hip_dofs])
            else:
                w[self.hip_dofs] = 100.0
            w[self.knee_dofs] = 100.0
            w[self.ankle_dofs] = 1e-3
            w[:6] = 1e-3
        # Variable bounds: hinge ranges/eq. 14; dofs that follow PD are pinned to it.
        lo = np.full(nv, -1e30)
        up = np.full(nv, 1e30)
        lo[self.hinges], up[self.hinges] = lower, upper
        lo[follow] = up[follow] = a_pd[follow]
        H = np.diag(w)
        f = -w * a_pd
        if com_task is not None:
            C, c = com_task
            H = H + cfg.com_weight * C.T @ C
            f = f + cfg.com_weight * C.T @ c
        A = np.vstack([Jc, G])
        bu = np.concatenate([up, bc, g])
        bl = np.concatenate([lo, bc, np.full(len(g), -1e30)])
        sense = np.zeros(len(bu), dtype=np.int32)
        sense[follow] = 5
        sense[nv : nv + len(bc)] = 5
        sol = solve_qp(QPProblem(H, f, A, bl, bu, sense), cfg.qp_solver)
        if sol.found:
            return sol.x, sol.iterations
        # Rank-deficient contact rows (straight knees) can defeat the equality handling:
        # eliminate the equalities through an SVD null space and solve the reduced problem.
        E = np.vstack([Jc, np.eye(nv)[follow]])
        e = np.concatenate([bc, a_pd[follow]])
        a_p, N = null_space(E, e)
        Hn = N.T @ H @ N + 1e-9 * np.eye(N.shape[1])
        fn = N.T @ (H @ a_p + f)
        free = np.setdiff1d(self.hinges, follow)
        pos = np.searchsorted(self.hinges, free)
        An = np.vstack([G @ N, N[free]])
        un = np.concatenate([g - G @ a_p, upper[pos] - a_p[free]])
        ln = np.concatenate([np.full(len(g), -1e30), lower[pos] - a_p[free]])
        sol = solve_qp(QPProblem(Hn, fn, An, ln, un), cfg.qp_solver)
        if not sol.found:
            raise QPInfeasibleError(f"{phase} QP infeasible (status {sol.status})")
        return a_p + N @ sol.x, sol.iterations


def integrate(model: mujoco.MjModel, q: np.ndarray, v: np.ndarray, qacc: np.ndarray, dt: float):
    """Semi-implicit Euler: ``v' = v + dt qacc``, ``q' = q (+) dt v'``. Returns (q', v')."""
    v1 = v + dt * qacc
    q1 = q.copy()
    mujoco.mj_integratePos(model, q1, v1, dt)
    return q1, v1
