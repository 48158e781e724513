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

import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import mujoco
import numpy as np

from . import kernels
from .arm_clearance import ROWS_DROPPED, ROWS_HARD, ROWS_SOFT, ArmClearance, solve_in_stages
from .character import Character
from .dynamics import GRAVITY, Dynamics, GroundWrenchMap, wrench_force_zmp
from .errors import InvalidInputError, QPInfeasibleError
from .head_righting import HeadRighting, NeckRate
from .lazy_twist import LazyTwistRows
from .posture import hinge_qpos_index, holding_torque, pd_gains
from .push import Push
from .qp import NO_ROWS, SOFT, QPProblem, solve_qp
from .support import SupportPolygon, support_polygon

#: Diagonal of the weight matrix A of eq. 11, by joint-group prefix. Cheap shoulders and hips
#: carry the balance (the arms rotate, the body bends at the hips); the spine (stiff, see
#: ``posture.DEFAULT_KAPPA``) bends only a little and the neck less, as in people's hip strategy.
DEFAULT_WEIGHTS: dict[str, float] = {
    "root": 1.0,
    "lumbar": 1.0,
    "thorax": 1.0,
    "neck": 10.0,
    "shoulder": 0.01,
    "elbow": 0.3,
    "hip": 0.1,
    "knee": 10.0,
    "ankle": 0.3,
}
UPPER_BODY = ("lumbar", "thorax", "neck", "shoulder", "elbow")
_FRICTION_DIRS = np.array(
    [[np.cos(a), np.sin(a)] for a in np.linspace(0.0, 2 * np.pi, 8, endpoint=False)]
)
#: The friction rows' octagon has its vertices this fraction inside the Coulomb circle. DAQP meets
#: a row to its primal tolerance (1e-6 N); at an octagon vertex under a light load (a stance sole
#: carrying 43 N while the body fell) that put |F_t| / F_z 6e-9 above mu. The margin is
#: 1e-6 mu F_z: 4e-5 N at that load.
FRICTION_ROW_MARGIN = 1e-6


_ANCHOR_STAMPS = itertools.count(1)


class AnchorMap(dict):
    """Where each planted sole is held: ``side -> (sole position (3,) m, world quaternion)``.

    Every change (a sole planted, re-planted or lifted) takes a new stamp from a counter shared
    by all maps, so a controller's cached rows know they are stale by comparing one integer
    (the ``version`` a map had when they were built) instead of the pairs."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.version = next(_ANCHOR_STAMPS)

    def _touch(self) -> None:
        self.version = next(_ANCHOR_STAMPS)

    def __setitem__(self, key: str, value: tuple) -> None:
        super().__setitem__(key, value)
        self._touch()

    def __delitem__(self, key: str) -> None:
        super().__delitem__(key)
        self._touch()

    def update(self, *args: Any, **kwargs: Any) -> None:
        super().update(*args, **kwargs)
        self._touch()

    def pop(self, *args: Any) -> Any:
        value = super().pop(*args)
        self._touch()
        return value

    def popitem(self) -> tuple[str, tuple]:
        item = super().popitem()
        self._touch()
        return item

    def setdefault(self, key: str, default: tuple | None = None) -> tuple | None:
        value = super().setdefault(key, default)
        self._touch()
        return value

    def clear(self) -> None:
        super().clear()
        self._touch()

    def __ior__(self, other: Any) -> "AnchorMap":
        super().__ior__(other)
        self._touch()
        return self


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
        delay_cop_weight: Weight (per m^2 of ZMP error) that holds the ZMP, during the reaction
            delay, at the point of the shrunk support nearest to where the PD motion puts it: a
            body that is not yet reacting has its CoP pushed straight out toward the push, not
            moved along the feet by whatever the QP's metric finds cheapest (without it a
            sideways push put the CoP on the front corner of the feet, 11 cm ahead of the CoM,
            and the body left the delay moving backward at 0.2 m/s). 0 turns it off.
        qp_solver: QP backend (``"daqp"``; ``"slsqp"`` only for benchmarks).
        compiled: Run the PD frame's algebra compiled (:mod:`.kernels`) when numba is
            installed; the numpy path gives the same result.
        bound_twist: The planted soles' twist (the ground's moment about the vertical) stays
            in their contact wrench cone (:class:`.lazy_twist.LazyTwistRows`): the PD motion
            counts as physically valid only within it, and the QP takes the rows that bind.
            Without it diagonal pushes twisted the soles beyond friction (forward-left 45 deg
            250 N x 0.2 s by 24.9 N m, left 150 N x 0.4 s by 10.8 N m).
        head_righting: Fraction (0 to 1) of the head-levelling neck angle
            (:mod:`.head_righting`) that the neck's PD reference takes once the reaction delay
            is over, as people keep the head level while the trunk bends. 0 holds the neck
            straight on the thorax, where the soft neck let the head whip past the trunk
            (forward 300 N x 0.1 s: the head 34 deg from the vertical with the thorax at 23;
            levelled, 11 deg; the neck's damping tracks the levelling angle's rate,
            :class:`.head_righting.NeckRate`). Stepping levels it too, single support
            included (docs/measured.md, *The head*).
        arm_clearance: The arms keep 1 cm from the trunk, head, legs and each other
            (:class:`.arm_clearance.ArmClearance`), in every controller: the PD motion counts
            as within bounds only if it keeps them, the QPs take the rows of the pairs that
            can close, and a frame whose QP has no solution with them is solved with them
            soft (broken by as little as the other rows and the tasks allow; balance first).
            Without it the arms swung through the trunk (Fig. 7: a forearm 12 cm into the
            pelvis) and a sideways push bent the trunk onto the hanging arm.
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
    com_weight: float = 500.0
    capture_gain: float = 1.5
    capture_task_margin_m: float = 0.08
    delay_cop_weight: float = 1e4
    qp_solver: str = "daqp"
    compiled: bool = True
    bound_twist: bool = True
    head_righting: float = 1.0
    arm_clearance: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.head_righting <= 1.0:
            raise InvalidInputError(f"head_righting must be in [0, 1], got {self.head_righting}")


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
        m = character.model
        self.dt = float(m.opt.timestep)
        self.qpos_ref = np.array(qpos_ref, dtype=float)
        self.gains = pd_gains(character, self.qpos_ref, self.config.kappa, self.config.zeta)
        # Stable PD (Tan, Liu & Turk 2011) evaluates the torque at the next step's position and
        # velocity: tau = Kp (q_ref - q - dt v) - Kd v - (dt Kd + dt^2 Kp) qacc. The last term is
        # an added inertia, so stiff gains on light segments stay stable at dt = 0.01 s; it goes
        # into the mass matrix as armature, and MuJoCo's factorisation then solves the PD motion.
        self._pd_inertia = self.dt * self.gains.kd + self.dt**2 * self.gains.kp
        self.dyn = Dynamics(character, armature=self._pd_inertia)
        self.qidx = hinge_qpos_index(character)
        self.hinges = np.flatnonzero(self.qidx >= 0)
        if not np.array_equal(self.hinges, np.arange(6, m.nv)):
            raise ValueError("the controller expects a free root followed by hinge dofs only")
        self._hinge_qadr = self.qidx[self.hinges]
        self._kp = self.gains.kp[6:]
        self._kv = self.gains.kd[6:] + self.dt * self.gains.kp[6:]
        self.contact_lambda: np.ndarray | None = None
        self._chol_mindiag = 1e-12
        lo = m.jnt_range[m.dof_jntid[self.hinges], 0].copy()
        hi = m.jnt_range[m.dof_jntid[self.hinges], 1].copy()
        q0 = self.qpos_ref[self.qidx[self.hinges]]
        # A reference pose outside a range (a rig resting with locked knees) widens that range.
        self.q_lo, self.q_hi = np.minimum(lo, q0), np.maximum(hi, q0)
        nh = len(self.hinges)
        self._bound_buf = np.zeros(2 * nh)
        self._bound_centre = np.concatenate([0.5 * (self.q_lo + self.q_hi), np.zeros(nh)])
        amax_dt2 = np.full(nh, self.config.max_joint_acc * self.dt**2)
        self._bound_radius = np.concatenate([0.5 * (self.q_hi - self.q_lo), amax_dt2])
        self.weights = self._weight_vector(self.config.weights)
        self.arms = ArmClearance(character) if self.config.arm_clearance else None
        self.arm_dofs = np.array(character.dofs("shoulder", "elbow"))
        gain = self.config.head_righting
        self._head = HeadRighting(character, gain) if gain > 0.0 else None
        self._neck_rate = NeckRate(self._head, self.dt) if self._head is not None else None
        if self._head is not None:  # a view: MjData arrays never move
            self._thorax_up = self._head.up_in_thorax(self.dyn.data.xmat)
        self.planted = planted
        self._planted_sides = [s for s, on in zip("lr", planted, strict=True) if on]
        k = 6 * len(self._planted_sides)
        # Row 0 of _Y is the right-hand side of the PD dynamics, rows 1..k the contact Jacobian J
        # and rows k+1.. its derivative Jdot: one sparse solve of the first 1 + k rows gives
        # M^-1 rhs and M^-1 J^T (rows of _X), one product with qvel gives J v and Jdot v.
        self._Y, self._X = np.zeros((1 + 2 * k, m.nv)), np.zeros((1 + k, m.nv))
        self._Jc, self._Jdc, self._Jboth = self._Y[1 : 1 + k], self._Y[1 + k :], self._Y[1:]
        self._k = k
        self._S = np.zeros((k, k))
        self._q_h = np.zeros(m.nv - 6)
        self._Jc_root = self._Jc[:, :6]
        self._err, self._quat, self._rot_err = np.zeros(k), np.zeros(4), np.zeros(3)
        self._bc, self._tmp_h = np.zeros(k), np.zeros(m.nv - 6)
        self._rows_cache: tuple | None = None
        d = self.dyn.data
        self._foot_views = []  # per planted foot: Jacobian rows, site, data views (see contact_rows)
        for i, s in enumerate(self._planted_sides):
            site = character.feet[s].site
            r, w = slice(6 * i, 6 * i + 3), slice(6 * i + 3, 6 * i + 6)
            self._foot_views.append(
                (s, site, int(m.site_bodyid[site]), self._Jc[r], self._Jc[w], self._Jdc[r],
                 self._Jdc[w], d.site_xpos[site], d.site_xmat[site], self._err[r], self._err[w])
            )  # fmt: skip
        self.anchors = AnchorMap()  # sole position, quat
        self._twist: LazyTwistRows | None = None  # the planted soles' twist rows (plant())
        self.mode = "pd"
        self._valid_streak = 0
        self.mass = character.total_mass
        self._zero_force = np.zeros(m.nv)
        # The compiled PD frame computes this class's own contact rows and joint bounds; a
        # subclass's rows are handed to it, a subclass's bounds checked in Python.
        base = FeetPlantedController
        self._own_contact_rows = type(self).contact_rows is base.contact_rows
        self._own_bounds = type(self).acc_bounds is base.acc_bounds
        self._use_kernel = (
            kernels.AVAILABLE and self.config.compiled and type(self).pd_motion is base.pd_motion
        )
        self._dof_parent = np.asarray(m.dof_parentid, dtype=np.int64)
        self._weights_cache: dict[str, tuple] = {}
        self._qp_bufs: tuple | None = None
        cfg = self.config
        self._task = np.zeros(16)
        self._task[1:7] = (cfg.com_weight, cfg.capture_gain, cfg.capture_task_margin_m,
                           character.total_mass, self.dt, cfg.max_joint_acc)  # fmt: skip
        self._task[15] = self.mass * GRAVITY
        self._sites = np.array([character.feet[s].site for s in self._planted_sides], np.int64)
        self._site_xpos, self._site_xmat = self.dyn.data.site_xpos, self.dyn.data.site_xmat
        self._anchor_arrays: tuple = (np.zeros((0, 3)), np.zeros((0, 9)))
        self._anchors_seen: dict[str, int] = {}
        self._work = np.zeros(m.nv * (m.nv + k + 1) + 2 * k * k + k)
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
        rhs_const = self._kp * self.qpos_ref[self._hinge_qadr] + self.tau_hold[6:]
        self._pd_const = np.vstack([self._kp, self._kv, rhs_const])
        self._rhs_const = self._pd_const[2]  # a view: the head's levelling writes both at once
        if self._head is not None:  # (hinge index, Kp, Kd, holding torque) of neck_x and neck_y
            hinges = (self._head.dof_x - 6, self._head.dof_y - 6)
            kd = self.gains.kd[6:]
            self._neck_pd = [(i, float(self._kp[i]), float(kd[i]), float(self.tau_hold[6 + i]))
                             for i in hinges]  # fmt: skip
        # Rank cut of the Schur complement J M_e^-1 J^T: relative to its size at the planted pose.
        Mi_J = np.empty_like(Jc)
        self.dyn.solve_mass(Mi_J, Jc)
        self._chol_mindiag = 1e-9 * float(np.einsum("ij,ij->", Jc, Mi_J)) / max(len(Jc), 1)
        cfg = self.config
        self._kernel_scalars = np.array(
            [cfg.contact_kp, cfg.contact_kd, self.dt, self.mass, self._chol_mindiag, GRAVITY]
        )
        # Planted feet do not move (to within the drift feedback), so neither does the polygon.
        self.polygon = support_polygon(
            self.character, d, self.planted, self.config.support_front_fraction
        )
        self._twist = LazyTwistRows.of_soles(
            self.character, d, "".join(self._planted_sides), cfg, cfg.bound_twist
        )

    # -- pieces of one step -------------------------------------------------------------------

    def contact_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """``(J_c, b_c)``: planted soles' 6-D Jacobians and the accelerations they must have.

        The arrays are the controller's buffers, valid until the next call."""
        self._contact_kinematics()
        cfg, bc, k = self.config, self._bc, self._k
        vel = self._Jboth @ self.dyn.qvel  # [J v, Jdot v]
        np.multiply(self._err, -cfg.contact_kp, out=bc)
        bc -= vel[k:]
        vel[:k] *= cfg.contact_kd
        bc -= vel[:k]
        return self._Jc, bc

    def _contact_kinematics(self) -> None:
        """Planted soles' Jacobians, their derivatives and pose errors into the buffers."""
        d, m = self.dyn.data, self.dyn.model
        quat, rot_err = self._quat, self._rot_err
        for s, site, body, Jp, Jr, Jdp, Jdr, xpos, xmat, e_pos, e_rot in self._foot_views:
            mujoco.mj_jacSite(m, d, Jp, Jr, site)
            mujoco.mj_jacDot(m, d, Jdp, Jdr, xpos, body)
            pos0, quat0 = self.anchors[s]
            np.subtract(xpos, pos0, out=e_pos)
            mujoco.mju_mat2Quat(quat, xmat)
            mujoco.mju_subQuat(rot_err, quat, quat0)  # body-frame rotation vector quat0 -> quat
            mujoco.mju_mulMatVec3(e_rot, xmat, rot_err)  # to world

    def acc_bounds(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hinge acceleration bounds (rad/s^2): eq. 14's ``|qacc| <= max_joint_acc``, tightened
        so the next step stays inside the joint range (semi-implicit Euler:
        ``q' = q + dt v + dt^2 qacc``)."""
        dt, amax = self.dt, self.config.max_joint_acc
        if kernels.AVAILABLE:
            lower, upper = np.empty(len(self.q_lo)), np.empty(len(self.q_lo))
            kernels.hinge_acc_bounds(q, v, self._hinge_qadr, self.q_lo, self.q_hi, dt, amax,
                                     lower, upper)  # fmt: skip
            return lower, upper
        free = q[self._hinge_qadr] + dt * v[6:]
        upper = np.minimum(amax, (self.q_hi - free) / dt**2)
        lower = np.minimum(np.maximum(-amax, (self.q_lo - free) / dt**2), upper)
        return lower, upper

    def _within_bounds(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> bool:
        """Whether ``a`` satisfies :meth:`acc_bounds` (to 1e-6 rad/s^2), tested in position
        units: ``|dt^2 a_j| <= dt^2 max_joint_acc`` and the next step's hinge angle
        ``q + dt v + dt^2 a`` inside its range. Needs :meth:`pd_motion` at ``q`` first."""
        if not self._own_bounds:
            lower, upper = self.acc_bounds(q, v)
            ah = a[6:]
            return bool((ah >= lower - 1e-6).all() and (ah <= upper + 1e-6).all())
        n, dt2, buf = len(self._q_h), self.dt**2, self._bound_buf
        nxt, acc = buf[:n], buf[n:]
        np.multiply(a[6:], dt2, out=acc)
        np.multiply(v[6:], self.dt, out=nxt)
        nxt += self._q_h
        nxt += acc
        buf -= self._bound_centre
        np.abs(buf, out=buf)
        buf -= self._bound_radius
        return max(buf.tolist()) <= 1e-6 * dt2

    def physics_rows(
        self,
        wmap: GroundWrenchMap,
        poly: SupportPolygon,
        margin: float,
        out: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``G a <= g`` for ZMP-in-polygon, unilateral contact and friction; written into
        the leading rows of ``out = (G, g)`` when given (a caller that appends rows of its own)."""
        P, c = self._row_projection(poly, margin)
        n = len(P)
        if out is None:
            G, g = np.empty((n, wmap.A.shape[1])), np.empty(n)
        else:
            G, g = out[0][:n], out[1][:n]
        if kernels.AVAILABLE:
            kernels.project_rows(P, c, wmap.A, wmap.b, G, g)
        else:
            np.matmul(P, wmap.A, out=G)
            np.subtract(c, P @ wmap.b, out=g)
        return G, g

    def _row_projection(self, poly: SupportPolygon, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """``(P, c)`` with ``G = P A_w`` and ``g = c - P b_w`` for the ground-wrench rows
        ``[F_x, F_y, F_z, p_x F_z, p_y F_z]`` (cached: the polygon is fixed while planted).

        ZMP edge (n, h): ``n . (p F_z) - (h - margin) F_z <= 0``; friction direction d:
        ``d . F_t - mu cos(pi/8) (1 - FRICTION_ROW_MARGIN) F_z <= 0``; unilateral: ``-F_z <= -f_min``.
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
        P[K:-1, 2] = -cfg.friction * np.cos(np.pi / 8) * (1.0 - FRICTION_ROW_MARGIN)
        P[-1, 2] = -1.0
        c = np.zeros(len(P))
        c[-1] = -cfg.min_normal_fraction * self.mass * GRAVITY
        self._rows_cache = (key, (P, c), poly)  # keeps poly alive so its id stays unique
        self._edges = np.column_stack([poly.normals, poly.offsets])
        return P, c

    def _level_head(self) -> None:
        """Point the neck's PD reference at the head-levelling angle for the thorax's
        orientation now, and its damping at that angle's rate (:class:`.head_righting.NeckRate`):
        the PD torque's constant part, ``Kp q_ref + Kd q_ref' + tau_hold``, of the two neck
        hinges. Needs :meth:`Dynamics.update`."""
        (ix, kx, dx, hx), (iy, ky, dy, hy) = self._neck_pd
        qx, qy = self._head.angles(*self._thorax_up.tolist())
        rate = self._neck_rate
        rate.update(qx, qy)
        rx, ry = rate.rate
        rhs = self._rhs_const
        rhs[ix] = kx * qx + dx * rx + hx
        rhs[iy] = ky * qy + dy * ry + hy

    # -- the step -----------------------------------------------------------------------------

    def pd_motion(
        self,
        q: np.ndarray,
        v: np.ndarray,
        qfrc_push: np.ndarray | None,
        J: np.ndarray,
        b: np.ndarray,
    ) -> np.ndarray:
        """The motion PD control alone makes, with the contact ``J a = b`` (Gauss's principle):
        ``argmin (a - a_free)^T M_e (a - a_free)  s.t.  J a = b``, ``M_e`` the mass matrix with
        the stable-PD inertia, ``a_free = M_e^-1 (tau_hold + tau_pd + qfrc_push - c)``.

        Through the Schur complement: ``a = a_free + M_e^-1 J^T lam`` with
        ``(J M_e^-1 J^T) lam = b - J a_free``, from MuJoCo's sparse factor; ``lam`` (the contact
        wrenches in the rows' coordinates) is kept in ``self.contact_lambda``. If the rows are
        rank deficient (straight knees), the null-space form with an SVD rank cut takes over
        (``contact_lambda`` is then None). Needs :meth:`Dynamics.update` at ``(q, v)``.
        """
        dyn, Y, X, tmp, k = self.dyn, self._Y, self._X, self._tmp_h, self._k
        rhs = Y[0]
        np.take(q, self._hinge_qadr, out=self._q_h)
        np.multiply(self._kp, self._q_h, out=tmp)
        np.subtract(self._rhs_const, tmp, out=rhs[6:])  # tau_hold + Kp q_ref - Kp q
        np.multiply(self._kv, v[6:], out=tmp)
        rhs[6:] -= tmp
        rhs[:6] = 0.0
        rhs -= dyn.bias
        if qfrc_push is not None:
            rhs += qfrc_push
        if J is not self._Jc:
            Y[1 : 1 + k] = J
        dyn.solve_mass(X, Y[: 1 + k])
        a_free, MiJt = X[0], X[1:]
        S, lam, a = self._S, np.empty(k), np.empty(len(v))
        mujoco.mju_mulMatMatT(S, J, MiJt)
        mujoco.mju_mulMatVec(lam, J, a_free)
        np.subtract(b, lam, out=lam)
        if mujoco.mju_cholFactor(S, self._chol_mindiag) == k:
            mujoco.mju_cholSolve(lam, S, lam)
            self.contact_lambda = lam
            mujoco.mju_mulMatTVec(a, MiJt, lam)
            a += a_free
            return a
        self.contact_lambda = None
        a_p, N = null_space(J, b)
        NtM = N.T @ dyn.M
        return a_p + N @ np.linalg.solve(NtM @ N, N.T @ rhs - NtM @ a_p)

    def _pd_frame(self, q: np.ndarray, v: np.ndarray, qfrc_push: np.ndarray | None) -> tuple:
        """Contact rows, PD motion, its ground rows and the frame's checks:
        ``(J_c, b_c, a_pd, y_pd, physics_ok, bounds_ok, capture_margin)``."""
        if self._use_kernel:
            out = self._pd_frame_compiled(q, v, qfrc_push)
            if out is not None:
                return out
        return self._pd_frame_numpy(q, v, qfrc_push)

    def _pd_frame_compiled(
        self, q: np.ndarray, v: np.ndarray, qfrc_push: np.ndarray
    ) -> tuple | None:
        dyn, cfg, m, d = self.dyn, self.config, self.dyn.model, self.dyn.data
        sites = self._sites
        if self._own_contact_rows:
            for _s, site, body, Jp, Jr, Jdp, Jdr, xpos, *_ in self._foot_views:
                mujoco.mj_jacSite(m, d, Jp, Jr, site)
                mujoco.mj_jacDot(m, d, Jdp, Jdr, xpos, body)
            if self.anchors_changed("kernel"):
                self._set_anchor_arrays()
        else:  # a subclass's rows, given to the kernel
            Jc, bc = self.contact_rows()
            if Jc is not self._Jc:
                self._Jc[:] = Jc
            self._bc[:] = bc
            sites = self._sites[:0]
        P, c = self._row_projection(self.polygon, cfg.zmp_margin_m)
        nv = dyn.nv
        out = np.empty(nv + 14)
        status = kernels.pd_frame(
            dyn.M, self._dof_parent, dyn.bias, q, v, self._hinge_qadr, self._pd_const,
            self._zero_force if qfrc_push is None else qfrc_push, self._Y, self._site_xpos,
            self._site_xmat, sites, self._anchor_arrays[0], self._anchor_arrays[1],
            self._kernel_scalars, P, c, dyn.root_pos_world, dyn.root_mat_world, self._bound_centre,
            self._bound_radius, self._edges, dyn.com_world_view, out, self._err, self._bc, self._work,
        )  # fmt: skip
        if status == kernels.RANK_DEFICIENT:
            return None
        cap = out[nv + 5 :]
        self._capture = (cap[0:2], cap[2:4], float(cap[8]))
        self._pd_zmp = (np.array([cap[5], cap[6], 0.0]), float(cap[7]))
        a = out[:nv]
        bounds_ok = (
            bool(status & kernels.BOUNDS_OK) if self._own_bounds else self._within_bounds(q, v, a)
        )
        return (self._Jc, self._bc, a, out[nv : nv + 5], bool(status & kernels.PHYSICS_OK),
                bounds_ok, float(cap[4]))  # fmt: skip

    def _set_anchor_arrays(self) -> None:
        pos = np.array([self.anchors[s][0] for s in self._planted_sides], float)
        mats = np.zeros((len(pos), 9))
        for i, s in enumerate(self._planted_sides):
            mujoco.mju_quat2Mat(mats[i], self.anchors[s][1])
        self._anchor_arrays = (pos, mats)

    @property
    def anchors(self) -> AnchorMap:
        """The planted soles' anchors; a plain dict assigned here becomes an :class:`AnchorMap`."""
        return self._anchors

    @anchors.setter
    def anchors(self, value: dict) -> None:
        self._anchors = value if isinstance(value, AnchorMap) else AnchorMap(value)

    def anchors_changed(self, user: str) -> bool:
        """Whether ``anchors`` has changed since ``user`` last asked (True the first time).

        Callers re-plant a sole by putting a new (position, rotation) pair into ``anchors``
        (or assigning a new map); the map's version stamp tells."""
        version = self.anchors.version
        if self._anchors_seen.get(user) == version:
            return False
        self._anchors_seen[user] = version
        return True

    def _pd_frame_numpy(self, q: np.ndarray, v: np.ndarray, qfrc_push: np.ndarray) -> tuple:
        dyn, cfg = self.dyn, self.config
        self._pd_zmp = None
        Jc, bc = self.contact_rows()
        a_pd = self.pd_motion(q, v, qfrc_push, Jc, bc)
        # The 5 ground-wrench numbers of the PD motion; the full rows G (len x nv) are only
        # formed when a QP is needed. The root's generalised force the ground supplies,
        # M[:6] a + c[:6] - f_push[:6], is the root part of J_c^T lam.
        lam = self.contact_lambda
        if lam is not None and Jc is self._Jc:
            w_root = lam @ self._Jc_root
        else:
            w_root = dyn.M[:6] @ a_pd + dyn.bias[:6]
            if qfrc_push is not None:
                w_root -= qfrc_push[:6]
        y_pd = dyn.root_force_to_wrench_rows(w_root)
        P, c = self._row_projection(self.polygon, cfg.zmp_margin_m)
        viol = P @ y_pd
        viol -= c
        physics_ok = max(viol.tolist()) <= 1e-9
        bounds_ok = self._within_bounds(q, v, a_pd)
        return Jc, bc, a_pd, y_pd, physics_ok, bounds_ok, self._capture_margin(self.polygon)

    def step(self, q: np.ndarray, v: np.ndarray, t: float, push: Push) -> ControlOutput:
        """Accelerations for state ``(q, v)`` at time ``t`` (s)."""
        cfg = self.config
        dyn = self.dyn
        dyn.update(q, v)
        f_push = push.force_at(t)
        p_push = dyn.push_point_world(push)
        qfrc_push = dyn.push_generalized_force(push, f_push, p_push) if push.acts_at(t) else None
        poly = self.polygon
        if self._head is not None and t >= push.start_s + cfg.delay_s:
            self._level_head()
        Jc, bc, a_pd, y_pd, physics_ok, bounds_ok, cp_margin = self._pd_frame(q, v, qfrc_push)
        compiled = self._pd_zmp is not None  # the PD frame ran compiled: so do twist check, QP
        qfrc = self._zero_force if qfrc_push is None else qfrc_push
        twist = self._twist if self._twist is not None and len(self._twist.P) else None
        if twist is not None:
            # The PD motion is valid only if the soles' friction holds its twist too (the rows
            # it breaks, or nearly binds, go to the QP of this frame).
            if compiled:  # the compiled check reads the frame's rows
                twist.frame(dyn, None, qfrc)
            physics_ok = self._keeps_twist(twist, a_pd, y_pd, qfrc, compiled) and physics_ok
        arm_rows = None
        if self.arms is not None:
            G_arm, g_arm = self.arms.rows(dyn.data, v)
            arm_rows = (G_arm, g_arm) if len(g_arm) else None
        # The PD motion must keep the arms clear too.
        pd_keeps_arms = arm_rows is None or bool(np.all(arm_rows[0] @ a_pd <= arm_rows[1] + 1e-9))
        bounds_ok = bounds_ok and pd_keeps_arms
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
            qacc, phase, y = a_pd, "pd", y_pd
        else:
            if self.mode == "qp":
                phase = "qp"
            elif physics_ok:
                phase = "pd"  # only the joint bounds bind
            else:
                phase = "delay"
            cop = self._delay_cop(y_pd, poly) if phase == "delay" else None
            if not compiled:
                wmap = dyn.ground_wrench_map(qfrc)
                # The capture-point task only acts while the capture point is near or beyond
                # the support's edge; once it is inside, posture (a_pd) takes over again, so
                # the arms and trunk are not driven further than the push needs.
                if phase == "qp":
                    task = self._com_task(wmap, f_push, poly)
                else:
                    task = None if cop is None else self._cop_task(wmap, cop)
                G, g = self.physics_rows(wmap, poly, cfg.zmp_margin_m)
                lower, upper = self.acc_bounds(q, v)
            framed = compiled  # the compiled PD check took the frame's twist rows
            # The arms' rows' stage (arm_clearance.solve_in_stages); none: no rows to stage.
            stage = ROWS_HARD if arm_rows is not None else ROWS_DROPPED
            while True:  # again with the twist rows a solution breaks (each pass adds one)
                twist_rows = None
                if twist is not None and twist.active.any():
                    if not framed:
                        twist.frame(dyn, wmap, qfrc)
                        framed = True
                    twist.head(0)
                    twist_rows = twist.with_rows(0)

                def attempt(
                    stage: int, twist_rows: tuple[np.ndarray, np.ndarray] | None = twist_rows
                ) -> tuple:
                    arms = arm_rows if stage != ROWS_DROPPED else None
                    extra = twist_rows
                    if arms is not None:
                        extra = arms if extra is None else (np.vstack([arms[0], extra[0]]),
                                                            np.concatenate([arms[1], extra[1]]))  # fmt: skip
                    # During the delay the upper body follows PD exactly; where the PD motion
                    # breaks the arms' rows the arms are freed for the frame.
                    freed = phase == "delay" and arms is not None and not pd_keeps_arms
                    key = "delay_arms_free" if freed else phase
                    n_soft = len(arms[1]) if stage == ROWS_SOFT else 0
                    if compiled:
                        return self._solve_compiled(
                            key, a_pd, q, v, f_push, qfrc, cop, extra, n_soft
                        )
                    Gq, gq = (G, g) if extra is None else (np.vstack([G, extra[0]]),
                                                          np.concatenate([g, extra[1]]))  # fmt: skip
                    qacc, iterations = self._solve(key, a_pd, Jc, bc, Gq, gq, lower, upper,
                                                   task, slice(len(g), len(g) + n_soft))  # fmt: skip
                    return qacc, iterations, wmap.A @ qacc + wmap.b

                (qacc, iterations, y), stage = solve_in_stages(attempt, stage)
                if twist is None or self._keeps_twist(twist, qacc, y, qfrc, compiled):
                    break
        if phase == "pd" and qacc is a_pd and compiled:
            grf, (zmp, zmp_margin) = y[:3].copy(), self._pd_zmp
        else:
            grf, zmp = wrench_force_zmp(y)
            zmp_margin = poly.signed_distance(zmp)
        return ControlOutput(
            qacc=qacc,
            phase=phase,
            grf=grf,
            zmp=zmp,
            zmp_margin=zmp_margin,
            capture_margin=cp_margin,
            push_force=f_push,
            push_point=p_push,
            qp_iterations=iterations,
        )

    def _keeps_twist(
        self,
        twist: LazyTwistRows,
        qacc: np.ndarray,
        y: np.ndarray,
        qfrc_push: np.ndarray,
        compiled: bool,
    ) -> bool:
        """Whether ``qacc`` (ground numbers ``y``, the five of the wrench map) keeps the soles'
        twist rows (:meth:`.LazyTwistRows.accept`; the rows it breaks become active). Compiled:
        from the frame's rows (``twist.frame`` taken); numpy: from ``y`` and the twist of the
        root's generalised force the ground supplies, ``M[:6] qacc + c[:6] - f_push[:6]``,
        without forming the frame's rows."""
        if compiled:
            return twist.accept(qacc)
        dyn = self.dyn
        tz = dyn.root_force_to_twist(dyn.M[:6] @ qacc + dyn.bias[:6] - qfrc_push[:6])
        return twist.accept_wrench(np.append(y, tz))

    def _capture_margin(self, poly: SupportPolygon) -> float:
        dyn = self.dyn
        cx, cy, cz = dyn.com_world_view.tolist()
        vx, vy = (dyn.M[:2] @ dyn.qvel).tolist()  # linear momentum
        omega = math.sqrt(GRAVITY / max(cz, 1e-3))
        vx, vy = vx / self.mass, vy / self.mass
        xi = (cx + vx / omega, cy + vy / omega)
        self._capture = (np.array(xi), np.array([vx, vy]), omega)
        return poly.signed_distance(xi)

    def _delay_cop(self, y_pd: np.ndarray, poly: SupportPolygon) -> tuple[float, float] | None:
        """Where the ZMP is held during the reaction delay (m, world xy): the point of the
        support (shrunk by the ZMP margin) nearest to the PD motion's ZMP; ``None`` when that
        task is off or the PD motion has no normal force."""
        fz = float(y_pd[2])
        if self.config.delay_cop_weight <= 0.0 or fz <= 1e-9:
            return None
        zmp = (float(y_pd[3]) / fz, float(y_pd[4]) / fz)
        return poly.nearest_inside(zmp, self.config.zmp_margin_m)

    def _cop_task(
        self, wmap: GroundWrenchMap, cop: tuple[float, float]
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Least-squares rows ``C a + c`` (m): the ZMP's distance from ``cop``, as the ground
        rows ``(p F_z - cop F_z) / (m g)``, with :attr:`BalanceConfig.delay_cop_weight`."""
        mg = self.mass * GRAVITY
        p = np.array(cop)
        C = (wmap.A[3:5] - p[:, None] * wmap.A[2]) / mg
        c = (wmap.b[3:5] - p * wmap.b[2]) / mg
        return C, c, self.config.delay_cop_weight

    def _com_task(
        self, wmap: GroundWrenchMap, f_push: np.ndarray, poly: SupportPolygon
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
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
        return C, c, self.config.com_weight

    def _phase_weights(self, phase: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(weights, follow dofs, follow mask)`` of the QP in ``phase``: during the reaction
        delay (and always for the ankle strategy) the upper body (and for the ankle strategy
        the hips) follow PD exactly, hips and knees are penalised, ankles and root are free."""
        cached = self._weights_cache.get(phase)
        if cached is not None:
            return cached
        cfg = self.config
        w = self.weights.copy()
        follow = np.array([], dtype=int)
        if phase in ("delay", "delay_arms_free") or cfg.strategy == "ankle":
            follow = self.upper_dofs
            if phase == "delay_arms_free":  # the arms' clearance rows bind (step)
                follow = np.setdiff1d(follow, self.arm_dofs)
            if cfg.strategy == "ankle":
                follow = np.concatenate([follow, self.hip_dofs])
            else:
                w[self.hip_dofs] = 100.0
            w[self.knee_dofs] = 100.0
            w[self.ankle_dofs] = 1e-3
            w[:6] = 1e-3
        mask = np.zeros(len(w), dtype=np.int64)
        mask[follow] = 1
        self._weights_cache[phase] = (w, follow, mask)
        return w, follow, mask

    def _solve_compiled(
        self,
        phase: str,
        a_pd: np.ndarray,
        q: np.ndarray,
        v: np.ndarray,
        f_push: np.ndarray,
        qfrc_push: np.ndarray,
        cop: tuple[float, float] | None = None,
        extra: tuple[np.ndarray, np.ndarray] | None = None,
        n_soft: int = 0,
    ) -> tuple[np.ndarray, int, np.ndarray]:
        """:meth:`_solve` with the arrays assembled by :func:`.kernels.qp_arrays`; also returns
        the ground rows ``y`` of the solution. ``extra``: more ground rows ``G_e a <= g_e``
        (the arms' and the twist rows), the first ``n_soft`` of them soft."""
        cfg, dyn, nv = self.config, self.dyn, self.dyn.nv
        P, c = self._row_projection(self.polygon, cfg.zmp_margin_m)
        k, R = self._k, len(P)
        bufs = self._qp_bufs
        if bufs is None or bufs[2].shape[0] != k + R:
            bufs = self._qp_bufs = (
                np.zeros((nv, nv)), np.zeros(nv), np.zeros((k + R, nv)), np.zeros(nv + k + R),
                np.zeros(nv + k + R), np.zeros(nv + k + R, dtype=np.int32), np.zeros((5, nv)),
                np.zeros(5),
            )  # fmt: skip
        H, f, A, lower, upper, sense, Aw, bw = bufs
        w, follow, mask = self._phase_weights(phase)
        xi, vcom, omega = self._capture
        task = self._task
        task[0] = 1.0 if phase == "qp" else (2.0 if cop is not None else 0.0)
        task[7:9], task[9:11], task[11] = xi, vcom, omega
        if cop is not None:
            task[12], task[13] = cop
            task[14] = cfg.delay_cop_weight
        kernels.qp_arrays(
            dyn.M, dyn.bias, qfrc_push, f_push, dyn.root_pos_world, dyn.root_mat_world, P, c, self._Jc,
            self._bc, w, mask, a_pd, q, v, self._hinge_qadr, self.q_lo, self.q_hi, task,
            self._edges, H, f, A, lower, upper, sense, Aw, bw,
        )  # fmt: skip
        if not self._own_bounds:  # a subclass's bounds replace eq. 14's; followers stay pinned
            lower[6:nv], upper[6:nv] = self.acc_bounds(q, v)
            lower[follow] = upper[follow] = a_pd[follow]
        if extra is not None:
            n = len(extra[1])
            A = np.vstack([A, extra[0]])
            lower = np.concatenate([lower, np.full(n, -1e30)])
            upper = np.concatenate([upper, extra[1]])
            sense = np.concatenate([sense, np.zeros(n, dtype=np.int32)])
            sense[nv + k + R : nv + k + R + n_soft] = SOFT
        # The fallback reads the hinge bounds of the free (not pinned) dofs only.
        G, g, lo, up = A[k:], upper[nv + k :], lower[6:nv], upper[6:nv]
        problem = QPProblem(H, f, A, lower, upper, sense)
        qacc, it = self._solve_assembled(
            phase, problem, a_pd, self._Jc, self._bc, G, g, lo, up, follow, slice(R, R + n_soft)
        )
        return qacc, it, Aw @ qacc + bw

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
        task: tuple[np.ndarray, np.ndarray, float] | None = None,
        soft: slice = NO_ROWS,
    ) -> tuple[np.ndarray, int]:
        """The feet-planted QP: posture ``a_pd`` (weighted per phase) and ``task``'s least
        squares, subject to the contact rows ``Jc a = bc``, the ground rows ``G a <= g`` (rows
        ``soft`` of them soft, :data:`.qp.SOFT`) and the hinge bounds ``lower, upper``."""
        nv = len(a_pd)
        w, follow, _ = self._phase_weights(phase)
        # Variable bounds: hinge ranges/eq. 14; dofs that follow PD are pinned to it.
        lo = np.full(nv, -1e30)
        up = np.full(nv, 1e30)
        lo[self.hinges], up[self.hinges] = lower, upper
        lo[follow] = up[follow] = a_pd[follow]
        H = np.diag(w)
        f = -w * a_pd
        if task is not None:  # least squares ``weight |C a + c|^2`` added to the cost
            C, c, weight = task
            H = H + weight * C.T @ C
            f = f + weight * C.T @ c
        A = np.vstack([Jc, G])
        bu = np.concatenate([up, bc, g])
        bl = np.concatenate([lo, bc, np.full(len(g), -1e30)])
        sense = np.zeros(len(bu), dtype=np.int32)
        sense[follow] = 5
        sense[nv : nv + len(bc)] = 5
        sense[nv + len(bc) + soft.start : nv + len(bc) + soft.stop] = SOFT
        problem = QPProblem(H, f, A, bl, bu, sense)
        return self._solve_assembled(phase, problem, a_pd, Jc, bc, G, g, lower, upper, follow, soft)

    def _solve_assembled(
        self,
        phase: str,
        problem: QPProblem,
        a_pd: np.ndarray,
        Jc: np.ndarray,
        bc: np.ndarray,
        G: np.ndarray,
        g: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        follow: np.ndarray,
        soft: slice = NO_ROWS,
    ) -> tuple[np.ndarray, int]:
        """Solve the assembled QP; if DAQP fails, the same problem in the contact null space
        (rows ``soft`` of ``G`` soft in both)."""
        cfg, nv, H, f = self.config, len(a_pd), problem.H, problem.f
        sol = solve_qp(problem, cfg.qp_solver)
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
        sense = np.zeros(len(un), dtype=np.int32)
        sense[soft] = SOFT
        sol = solve_qp(QPProblem(Hn, fn, An, ln, un, sense), cfg.qp_solver)
        if not sol.found:
            raise QPInfeasibleError(f"{phase} QP infeasible (status {sol.status})")
        return a_p + N @ sol.x, sol.iterations


def integrate(
    model: mujoco.MjModel, q: np.ndarray, v: np.ndarray, qacc: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Semi-implicit Euler: ``v' = v + dt qacc``, ``q' = q (+) dt v'``. Returns (q', v')."""
    v1 = v + dt * qacc
    q1 = q.copy()
    mujoco.mj_integratePos(model, q1, v1, dt)
    return q1, v1
