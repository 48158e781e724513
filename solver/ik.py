"""Whole-leg inverse kinematics on MuJoCo Jacobians (paper Section 4, Fig. 6).

The paper's pseudo-inverse iteration ``dq = J^T (J J^T)^-1 (r_dest - r)``, made weighted and
damped (Levenberg–Marquardt): ``dq = (J^T W J + lambda I)^-1 J^T W e``; the damping keeps it
bounded near the straight-knee singularity, where the plain pseudo-inverse of Fig. 6 blows up.
It makes the stepping's upright recovery reference (once per landing). With ``limits`` it
keeps the limited hinges in their ranges by an active set on the limits; clipping alone
stalled with a leg at a limit (after Fig. 7's first step the reference's rear sole was 2.7 cm
off its anchor). Single support uses no per-frame IK pose: its lower-body tasks are
acceleration-level rows of the one QP, because the paper's scheme (the lower body on an IK pose
each frame, the upper body by the QP) leaves frames with no valid ground reaction.
``experiments/ik_choice.py`` shows that and compares this IK with mink (QP-based, on MuJoCo) on
the stepping's frames: both reach every frame's targets within the ranges, this one in about
0.65 ms a frame against mink's 1.2 ms, without a compiled dependency to bundle.
"""

import math
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass
class IKTask:
    """One target: ``kind`` is ``"site_pos"``, ``"site_rot"``, ``"body_rot"``, ``"com"`` or ``"com_xy"``.

    ``target`` is a position (3,) m or a rotation matrix (3, 3); ``index`` the site/body id.
    """

    kind: str
    target: np.ndarray
    weight: float
    index: int = 0


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World-frame rotation vector taking ``R`` to ``R_target``.

    The axis-angle of ``M = R_target R^T`` from its skew part and trace
    (``|skew| = 2 sin a``, ``trace - 1 = 2 cos a``); near a half turn, where the skew part
    vanishes, through MuJoCo's quaternion conversion."""
    M = R_target @ R.T
    (a, b, c), (d, e, f), (g, h, i) = M.tolist()
    sx, sy, sz = h - f, c - g, d - b
    s = math.sqrt(sx * sx + sy * sy + sz * sz)
    cs = a + e + i - 1.0
    if s > 1e-6 or cs > 0.0:
        k = math.atan2(s, cs) / s if s > 1e-12 else 0.5
        return np.array([sx * k, sy * k, sz * k])
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(M.ravel()))
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


class LegIK:
    """Solves the tasks over a chosen set of dofs, the others held."""

    def __init__(
        self, model: mujoco.MjModel, dofs: np.ndarray, damping: float = 1e-4, limits: bool = False
    ):
        self.model = model
        self.data = mujoco.MjData(model)
        self.dofs = np.asarray(dofs)
        self.damping = damping
        # With ``limits``, the limited hinges among ``dofs`` stay in their range (a reference pose
        # outside a range would widen it in the controller): each step leaves out those at a
        # limit that it would push beyond it (so the other dofs make up for them, where clipping
        # alone stalls), and clips the rest.
        cols = [k for k, i in enumerate(self.dofs)
                if model.jnt_type[model.dof_jntid[i]] == mujoco.mjtJoint.mjJNT_HINGE
                and model.jnt_limited[model.dof_jntid[i]]] if limits else []  # fmt: skip
        hinge = [self.dofs[k] for k in cols]
        self._clip_col = np.array(cols, int)
        self._clip_adr = np.array([model.jnt_qposadr[model.dof_jntid[i]] for i in hinge], int)
        self._clip_lo = np.array([model.jnt_range[model.dof_jntid[i], 0] for i in hinge])
        self._clip_hi = np.array([model.jnt_range[model.dof_jntid[i], 1] for i in hinge])
        nv = model.nv
        self._jp = np.zeros((3, nv))
        self._jr = np.zeros((3, nv))
        self.last_iterations = 0

    def _rows(self, task: IKTask) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.model, self.data
        if task.kind == "com":
            mujoco.mj_jacSubtreeCom(m, d, self._jp, 1)
            return self._jp[:, self.dofs].copy(), task.target - d.subtree_com[1]
        if task.kind == "com_xy":
            mujoco.mj_jacSubtreeCom(m, d, self._jp, 1)
            return self._jp[:2, self.dofs].copy(), task.target[:2] - d.subtree_com[1][:2]
        if task.kind == "site_pos":
            mujoco.mj_jacSite(m, d, self._jp, None, task.index)
            return self._jp[:, self.dofs].copy(), task.target - d.site_xpos[task.index]
        if task.kind == "site_rot":
            mujoco.mj_jacSite(m, d, None, self._jr, task.index)
            R = d.site_xmat[task.index].reshape(3, 3)
            return self._jr[:, self.dofs].copy(), rotation_error(task.target, R)
        if task.kind == "body_rot":
            mujoco.mj_jacBody(m, d, None, self._jr, task.index)
            R = d.xmat[task.index].reshape(3, 3)
            return self._jr[:, self.dofs].copy(), rotation_error(task.target, R)
        raise ValueError(f"unknown IK task {task.kind!r}")

    def solve(
        self, qpos: np.ndarray, tasks: list[IKTask], iterations: int = 3, tol: float = 1e-5
    ) -> tuple[np.ndarray, float]:
        """(qpos after the iterations, final weighted error norm); ``last_iterations`` is the
        number of steps taken (0 when ``qpos`` already meets ``tol``)."""
        m, d = self.model, self.data
        q = np.array(qpos, float)
        dq = np.zeros(m.nv)
        err = np.inf
        for k in range(iterations + 1):
            self.last_iterations = k
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            Js, es, ws = [], [], []
            for task in tasks:
                J, e = self._rows(task)
                Js.append(J)
                es.append(e)
                ws.append(np.full(len(e), task.weight))
            J = np.vstack(Js)
            e = np.concatenate(es)
            w = np.concatenate(ws)
            err = float(np.linalg.norm(w * e))
            if err < tol or k == iterations:
                break
            JW = J.T * w**2
            H = JW @ J + self.damping * np.eye(len(self.dofs))
            dq[:] = 0.0
            dq[self.dofs] = self._step(q, H, JW @ e)
            mujoco.mj_integratePos(m, q, dq, 1.0)
            if len(self._clip_adr):
                q[self._clip_adr] = np.clip(q[self._clip_adr], self._clip_lo, self._clip_hi)
        return q, err

    def _step(self, q: np.ndarray, H: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The damped Gauss-Newton step: ``min 1/2 x^T H x - g^T x`` over ``dofs`` with each
        limited hinge that sits at a limit kept from moving beyond it (``x_i >= 0`` at its
        lower limit, ``<= 0`` at its upper), by an active set on those bounds: a hinge whose
        step points out is held, a held one whose gradient points in is let go (KKT)."""
        x = np.linalg.solve(H, g)
        if not len(self._clip_col):
            return x
        cols = self._clip_col
        qc = q[self._clip_adr]
        at_lo, at_hi = qc <= self._clip_lo + 1e-12, qc >= self._clip_hi - 1e-12
        held = np.zeros(len(cols), dtype=bool)
        for _ in range(2 * len(cols)):
            xc, grad = x[cols], (H @ x - g)[cols]
            out = ~held & ((at_lo & (xc < 0.0)) | (at_hi & (xc > 0.0)))
            back = held & ((at_lo & (grad < 0.0)) | (at_hi & (grad > 0.0)))
            if not (out.any() or back.any()):
                break
            held = (held | out) & ~back
            free = np.ones(len(g), dtype=bool)
            free[cols[held]] = False
            x = np.zeros(len(g))
            x[free] = np.linalg.solve(H[np.ix_(free, free)], g[free])
        return x
