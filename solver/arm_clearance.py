"""The arms kept out of the rest of the body: :class:`ArmClearance`, rows ``G a <= g`` of a QP
over joint accelerations.

The shoulders have nearly free ranges (a person's arm reaches across the chest), so a joint
range cannot keep a hand out of the hip: without these rows the controllers swung arms through
the trunk (Fig. 7: a forearm 12 cm into the pelvis while the trunk bent over the first step)
and a sideways push bent the trunk onto the hanging arm (left 0.1 s x 300 N: 13 cm). Each arm
geom is paired with each geom of the trunk, head and legs and of the other arm (all capsules,
as the character is modelled); each pair that can close on ``min_gap_m`` soon gets one row.

World frame, Z up; distances in m. For a pair (arm geom ``a``, body geom ``b``) with nearest
points ``p_a``, ``p_b`` (on the surfaces) and unit normal ``n`` from ``b`` toward ``a``, the
distance's rate is ``d' = n . (J_a(p_a) - J_b(p_b)) v`` with ``J`` MuJoCo's point Jacobians.
The row is on the distance after the frame (semi-implicit Euler: the pose ``q_pred (+) dt^2 a``,
``q_pred = q (+) dt v``), ``d(q_pred) + dt^2 n . (J_a - J_b) a`` with points, normal and
Jacobians at ``q_pred``: position-level, as the stance sole's contact rows are, so the normal's
turning and the nearest points' sliding in the frame are in it. It is braked as the joint
ranges are (:func:`.position_contact.braking_bounds`) and as :class:`.tilt_bound.TiltBound` is:
after the frame the arm may close no faster than ``brake`` (m/s^2) still stops it at
``min_gap_m``, and a pair already inside the gap opens at ``1 / open_tau_s`` of the shortfall per
second; a row never asks more than ``hardest_brake`` (m/s^2) of its pair along the normal in one
frame. A frame whose QP has no solution with
the rows is solved with them soft (:data:`.qp.SOFT`): broken by as little as the other rows and
the tasks allow, and only where that fails too without them (:func:`solve_in_stages`, which
the feet-planted loop and :func:`solve_keeping_arms_clear` share).

The distances of all pairs (capsule axes' closest points, :func:`capsule_gaps`) and their rates
(from MuJoCo's body velocities ``cvel``) are computed each frame in one pass, compiled when numba
is installed (:mod:`.step_kernels`); MuJoCo's Jacobians only for the few pairs near enough.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from . import step_kernels
from .character import Character
from .errors import QPInfeasibleError
from .qp import NO_ROWS
from .tilt_bound import TiltBound, solve_naming_bound, stopping_speed

if TYPE_CHECKING:
    from .balance import FeetPlantedController
    from .dynamics import GroundWrenchMap
    from .lazy_twist import LazyTwistRows
    from .support import SupportPolygon

#: The arm's bodies (each side's suffix ``_l``, ``_r``) and the bodies they are kept out of.
ARM_BODIES = ("upper_arm", "forearm", "hand")
OTHER_BODIES = ("pelvis", "abdomen", "thorax", "head", "thigh_l", "thigh_r", "shank_l", "shank_r")


_NEXT, _LAST = [1, 2, 0], [2, 0, 1]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``a x b`` of (N, 3) arrays (``np.cross`` costs several times as much here)."""
    return a[:, _NEXT] * b[:, _LAST] - a[:, _LAST] * b[:, _NEXT]


def capsule_gaps(
    xpos: np.ndarray,
    xmat: np.ndarray,
    pairs: np.ndarray,
    radius: np.ndarray,
    half: np.ndarray,
    body: np.ndarray,
    cvel: np.ndarray,
    origin: np.ndarray,
    out: np.ndarray,
) -> None:
    """Distance, nearest points, normal and rate of each capsule pair (numpy; the same as
    :func:`.step_kernels.capsule_gaps`).

    ``xpos`` (ngeom, 3), ``xmat`` (ngeom, 9): MuJoCo's geom poses (a capsule's axis is its
    local z); ``pairs`` (N, 2) geom ids, ``radius``, ``half`` (N, 2) their radii and
    half-lengths, ``body`` (N, 2) their bodies; ``cvel`` (nbody, 6) MuJoCo's body velocities
    (rotation, translation at ``origin``, the tree root's subtree CoM). ``out`` (N, 11) gets
    per pair: distance (m, negative inside), the point on ``a``, the point on ``b`` (3 each),
    the unit normal from ``b`` toward ``a`` (3) and the distance's rate (m/s)."""
    a, b = pairs[:, 0], pairs[:, 1]
    ax_a, ax_b = xmat[a][:, 2::3], xmat[b][:, 2::3]  # the z columns
    d1 = 2.0 * half[:, :1] * ax_a
    d2 = 2.0 * half[:, 1:] * ax_b
    p1 = xpos[a] - 0.5 * d1
    p2 = xpos[b] - 0.5 * d2
    r = p1 - p2
    aa = np.einsum("ij,ij->i", d1, d1)
    ee = np.einsum("ij,ij->i", d2, d2)
    ff = np.einsum("ij,ij->i", d2, r)
    cc = np.einsum("ij,ij->i", d1, r)
    bb = np.einsum("ij,ij->i", d1, d2)
    den = aa * ee - bb * bb
    s = np.where(den > 1e-12, np.clip((bb * ff - cc * ee) / np.maximum(den, 1e-12), 0.0, 1.0), 0.0)
    t = (bb * s + ff) / ee
    lo, hi = t < 0.0, t > 1.0
    s = np.where(
        lo, np.clip(-cc / aa, 0.0, 1.0), np.where(hi, np.clip((bb - cc) / aa, 0.0, 1.0), s)
    )
    t = np.clip(t, 0.0, 1.0)
    c1 = p1 + d1 * s[:, None]
    c2 = p2 + d2 * t[:, None]
    diff = c1 - c2
    axis = np.linalg.norm(diff, axis=1)
    n = diff / np.maximum(axis, 1e-12)[:, None]
    pa = c1 - radius[:, :1] * n
    pb = c2 + radius[:, 1:] * n
    w, v = cvel[:, :3], cvel[:, 3:]
    va = v[body[:, 0]] + _cross(w[body[:, 0]], pa - origin)
    vb = v[body[:, 1]] + _cross(w[body[:, 1]], pb - origin)
    out[:, 0] = axis - radius[:, 0] - radius[:, 1]
    out[:, 1:4], out[:, 4:7], out[:, 7:10] = pa, pb, n
    out[:, 10] = np.einsum("ij,ij->i", n, va - vb)


class ArmClearance:
    """Rows keeping each arm geom ``min_gap_m`` (m) from the trunk, head, legs and other arm.

    ``rows(data, qvel)`` returns ``(G, g)`` for the pairs near enough to matter (views of
    buffers reused frame after frame: copy to keep), ``min_distance(data)`` the smallest
    distance of all pairs (the validity check's figure).
    A pair whose bodies are joined (the upper arm and the thorax it hangs from) is left out:
    their geoms meet at the joint. ``brake`` (m/s^2) is the braking the rows plan with;
    ``hardest_brake`` the most a row asks of its pair along the normal in one frame, where
    the coasting pose is already too close (an arm's hand can give some 100-200 m/s^2; at
    ``brake`` forward 0.2 s x 400 N still put an arm 4 cm into the body).
    """

    def __init__(
        self,
        character: Character,
        min_gap_m: float = 0.01,
        brake: float = 20.0,
        open_tau_s: float = 0.1,
        reach_m: float = 0.03,
        hardest_brake: float = 200.0,
    ):
        m = character.model
        self.model = m
        self.dt = float(m.opt.timestep)
        self.min_gap, self.brake, self.open_tau, self.reach = min_gap_m, brake, open_tau_s, reach_m
        self.hardest = hardest_brake
        geoms = {int(m.geom_bodyid[g]): g for g in range(m.ngeom)}
        arm = [geoms[character.body_id(f"{b}_{s}")] for s in "lr" for b in ARM_BODIES]
        other = [geoms[character.body_id(b)] for b in OTHER_BODIES]
        capsule = mujoco.mjtGeom.mjGEOM_CAPSULE
        for g in arm + other:
            if m.geom_type[g] != capsule:
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                raise ValueError(f"arm clearance needs capsules; geom {name!r} is not one")
        pairs = [
            (a, b)
            for a in arm
            for b in other
            if m.body_parentid[m.geom_bodyid[a]] != m.geom_bodyid[b]
            and m.body_parentid[m.geom_bodyid[b]] != m.geom_bodyid[a]
        ]
        # and the arms against each other (forward 0.2 s x 450 N crossed the forearms 8 cm)
        n_side = len(ARM_BODIES)
        pairs += [(a, b) for a in arm[:n_side] for b in arm[n_side:]]
        self.pairs = np.array(pairs, dtype=np.int64)
        self._radius = np.ascontiguousarray(m.geom_size[self.pairs, 0])
        self._half = np.ascontiguousarray(m.geom_size[self.pairs, 1])
        self._body = np.ascontiguousarray(m.geom_bodyid[self.pairs].astype(np.int64))
        self._root = int(m.body_rootid[self._body[0, 0]])
        nv, n = m.nv, len(pairs)
        self._gaps = np.zeros((n, 11))
        self._idx = np.zeros(n, dtype=np.int64)
        self._G = np.zeros((n, nv))
        self._g = np.zeros(n)
        self._ja, self._jb = np.zeros((3, nv)), np.zeros((3, nv))
        self._pred = mujoco.MjData(m)  # the pose the frame's velocity alone leads to
        self._pred_qpos = self._pred.qpos  # a view (reading the attribute makes a new array)
        self._gaps_pred = np.zeros((n, 11))

    def gaps(self, data: mujoco.MjData) -> np.ndarray:
        """(N, 11) per pair, for the state in ``data`` (kinematics and velocities computed):
        distance, point on the arm, point on the other, normal, rate (:func:`capsule_gaps`; a
        view of a buffer reused frame after frame)."""
        args = (data.geom_xpos, data.geom_xmat, self.pairs, self._radius, self._half,
                self._body, data.cvel, data.subtree_com[self._root], self._gaps)  # fmt: skip
        if step_kernels.AVAILABLE:
            step_kernels.capsule_gaps(*args)
        else:
            capsule_gaps(*args)
        return self._gaps

    def min_distance(self, data: mujoco.MjData) -> float:
        """Smallest distance (m) between an arm geom and another of its pairs in ``data``
        (kinematics computed)."""
        return float(self.gaps(data)[:, 0].min())

    def rows(self, data: mujoco.MjData, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``G a <= g`` for the state in ``data`` (kinematics and velocities computed, ``qvel``
        its velocity): one row per pair that could close on the gap within about two frames at
        its closing speed, or is within ``reach_m`` of it (3 cm: one frame of the QP's choice
        can raise a closing speed by 1 m/s, and a forearm then went 2 cm into the pelvis
        before its row was taken at 1 cm).

        Position-level, as the stance sole's contact rows are: semi-implicit Euler puts the
        body at ``q_pred (+) dt^2 a`` after the frame, ``q_pred = q (+) dt qvel``, so the
        distance there is ``d(q_pred) + dt^2 n . (J_a - J_b) a`` with the nearest points,
        normal and Jacobians at ``q_pred``; the row keeps it at least ``d - dt v_up``, ``v_up``
        the closing speed the braking allows (the class docstring). ``d(q_pred)`` holds what a
        row at the current pose leaves out, the normal's turning and the nearest points'
        sliding: a hand sliding down a swinging thigh at 1.5 m/s closed on it at 0.9 m/s with
        that row satisfied, and went 2 cm in (left 0.2 s x 250 N)."""
        m, dt, amax = self.model, self.dt, self.brake
        gaps = self.gaps(data)
        if step_kernels.AVAILABLE:
            idx = self._idx
            near = idx[: step_kernels.near_pairs(gaps, self.min_gap, amax, dt, self.reach, idx)]
        else:
            closing = np.maximum(-gaps[:, 10], 0.0)
            near = np.flatnonzero(gaps[:, 0] - self.min_gap <= closing * closing / (2.0 * amax)
                                  + 2.0 * dt * closing + self.reach)  # fmt: skip
        k = len(near)
        if k == 0:
            return self._G[:0], self._g[:0]
        pr, q_pred = self._pred, self._pred_qpos
        q_pred[:] = data.qpos
        mujoco.mj_integratePos(m, q_pred, qvel, dt)
        mujoco.mj_kinematics(m, pr)
        mujoco.mj_comPos(m, pr)  # mj_jac's offsets
        # (the rates this pass writes pair the predicted pose with this frame's velocities:
        # not used)
        pred = self._gaps_pred
        args = (pr.geom_xpos, pr.geom_xmat, self.pairs, self._radius, self._half, self._body,
                data.cvel, pr.subtree_com[self._root], pred)  # fmt: skip
        if step_kernels.AVAILABLE:
            step_kernels.capsule_gaps(*args)
        else:
            capsule_gaps(*args)
        ja, jb = self._ja, self._jb
        for n, i in enumerate(near.tolist()):
            pa, pb, nrm = pred[i, 1:4], pred[i, 4:7], pred[i, 7:10]
            room = float(gaps[i, 0]) - self.min_gap
            step = float(pred[i, 0] - gaps[i, 0])  # the distance's change at a = 0
            mujoco.mj_jac(m, pr, ja, None, pa, int(self._body[i, 0]))
            mujoco.mj_jac(m, pr, jb, None, pb, int(self._body[i, 1]))
            if step_kernels.AVAILABLE:
                self._g[n] = step_kernels.clearance_row(
                    ja, jb, nrm, room, step, amax, self.hardest, dt, self.open_tau, self._G[n]
                )
                continue
            # the closing speed after the frame from which amax still stops it; inside the
            # gap, an opening speed
            v_up = stopping_speed(room, amax, dt) if room >= 0.0 else room / self.open_tau
            # the distance after the frame: d + step + dt^2 row a >= d - dt v_up, never asking
            # more than hardest_brake of the pair in one frame
            np.negative(nrm @ (ja - jb), out=self._G[n])
            self._g[n] = max((step + dt * v_up) / (dt * dt), -self.hardest)
        return self._G[:k], self._g[:k]


def ground_rows_with_arms(
    twist: LazyTwistRows,
    base: FeetPlantedController,
    polygon: SupportPolygon,
    wmap: GroundWrenchMap,
    qfrc_push: np.ndarray,
    qvel: np.ndarray,
    extra: int,
) -> tuple[np.ndarray, np.ndarray, slice]:
    """A task-QP frame's rows ``G a <= g`` (:meth:`.LazyTwistRows.ground_rows`, in its reused
    buffer): the support's rows, then ``base``'s arms' clearance rows (none when
    ``BalanceConfig.arm_clearance`` is off), then ``extra`` rows for the caller to fill. Returns
    ``(G, g, the arms' rows)``, as :func:`solve_keeping_arms_clear` takes them."""
    arms = base.arms
    if arms is None:
        G, g = twist.ground_rows(base, polygon, wmap, qfrc_push, extra=extra)
        return G, g, NO_ROWS
    Ga, ga = arms.rows(base.dyn.data, qvel)
    G, g = twist.ground_rows(base, polygon, wmap, qfrc_push, extra=len(ga) + extra)
    rows = slice(len(g) - extra - len(ga), len(g) - extra)
    G[rows], g[rows] = Ga, ga
    return G, g, rows


#: The arms' rows in a frame's QP, in the order :func:`solve_in_stages` tries them: hard, soft
#: (:data:`.qp.SOFT`: broken by as little as the other rows and the tasks allow), dropped.
ROWS_HARD, ROWS_SOFT, ROWS_DROPPED = 0, 1, 2


def solve_in_stages(solve: Callable[[int], tuple], first: int = ROWS_HARD) -> tuple[tuple, int]:
    """``(solve(stage), stage)`` for the first stage from ``first`` (:data:`ROWS_HARD`,
    :data:`ROWS_SOFT`, :data:`ROWS_DROPPED`) whose QP has a solution: balance first, so only the
    dropped stage's :class:`.QPInfeasibleError` reaches the caller. A caller that solves again
    in the same frame with more rows (the feet-planted twist rows) starts from the stage that
    solved: more rows never bring a solution back."""
    for stage in range(first, ROWS_DROPPED):
        try:
            return solve(stage), stage
        except QPInfeasibleError:
            pass
    return solve(ROWS_DROPPED), ROWS_DROPPED


def solve_keeping_arms_clear(
    bound: TiltBound | None,
    g: np.ndarray,
    i: int,
    arm_rows: slice,
    solve: Callable[..., tuple],
) -> tuple:
    """:func:`solve_naming_bound` through :func:`solve_in_stages` for the arms' clearance rows
    (rows ``arm_rows`` of ``g``, :class:`ArmClearance`): ``solve()`` with them hard, then
    ``solve(soft=arm_rows)``, then without them (their bounds set to 1e30)."""

    def staged(stage: int) -> tuple:
        if stage == ROWS_HARD:
            return solve()
        if stage == ROWS_SOFT:
            return solve(soft=arm_rows)
        g[arm_rows] = 1e30
        return solve_naming_bound(bound, g, i, solve)

    if arm_rows.stop > arm_rows.start:
        return solve_in_stages(staged)[0]
    return solve_naming_bound(bound, g, i, solve)
