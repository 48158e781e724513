"""Feet-planted control with position-level contact rows (:class:`PositionContactController`)
and the hinge acceleration bounds stepping adds: braking before a range limit
(:func:`braking_bounds`) and speed caps (:func:`speed_bounds`).
"""

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from . import step_kernels
from .balance import FeetPlantedController
from .ik import rotation_error


def braking_bounds(
    lo: np.ndarray,
    hi: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    amax: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Tighten hinge acceleration bounds ``lo <= qacc <= hi`` so that each joint can still stop
    before its range limit with deceleration ``amax`` (rad/s^2): after the step (semi-implicit
    Euler, ``v' = v + dt a``, ``q' = q + dt v'``) ``v' <= sqrt(2 amax (q_hi - q'))``, likewise at
    ``q_lo``. The one-step range bound alone lets a joint arrive at its limit still moving, and
    stopping it then needs more than ``amax`` in one frame: the QP is infeasible there. Never
    widens a bound; where braking would need more than ``amax``, ``-amax`` (``+amax``) is kept.
    """
    if step_kernels.AVAILABLE:
        lo2, hi2 = np.empty(len(lo)), np.empty(len(lo))
        step_kernels.braking_bounds(lo, hi, q, v, q_lo, q_hi, np.asarray(amax, float), dt, lo2,
                                    hi2)  # fmt: skip
        return lo2, hi2
    ad = amax * dt
    v_up = -ad + np.sqrt(ad * ad + 2.0 * amax * np.maximum(q_hi - q, 0.0))
    v_dn = ad - np.sqrt(ad * ad + 2.0 * amax * np.maximum(q - q_lo, 0.0))
    hi2 = np.minimum(hi, np.maximum((v_up - v) / dt, -amax))
    lo2 = np.maximum(lo, np.minimum((v_dn - v) / dt, amax))
    lo2 = np.minimum(lo2, hi2)
    return lo2, hi2


def speed_bounds(
    lo: np.ndarray,
    hi: np.ndarray,
    pos: np.ndarray,
    v: np.ndarray,
    vmax: float,
    dt: float,
) -> None:
    """Tighten the hinge acceleration bounds ``lo <= qacc <= hi`` in place at hinge positions
    ``pos`` (joint velocities ``v``, rad/s) so that those joints move no faster than ``vmax``
    after the step (``|v + dt a| <= vmax``). Never outside the given bounds: a joint already
    faster slows as fast as they allow."""
    if step_kernels.AVAILABLE:
        step_kernels.speed_bounds(lo, hi, pos, v, vmax, dt)
        return
    h = np.maximum(np.minimum(hi[pos], (vmax - v) / dt), lo[pos])
    lo[pos] = np.minimum(np.maximum(lo[pos], (-vmax - v) / dt), h)
    hi[pos] = h


def _anchor_matrix(rot0: Rotation | np.ndarray) -> np.ndarray:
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

    #: Apply :func:`braking_bounds` to the hinge acceleration bounds.
    brake = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._pred = mujoco.MjData(self.character.model)
        self._pred_qpos = self._pred.qpos  # a view (reading the attribute makes a new array)
        self._anchor_list: list = []
        self._rows_buf: tuple = (np.empty((0, self.character.nv)), np.empty(0))
        self._inv_dt2 = 1.0 / self.dt**2
        #: The hinges are exactly the dofs after the free root (the single-support QP's form).
        self.hinges_after_root = bool(np.array_equal(self.hinges, np.arange(6, self.character.nv)))
        self._jp = np.zeros((3, self.character.nv))
        self._jr = np.zeros((3, self.character.nv))

    def acc_bounds(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = super().acc_bounds(q, v)
        if not self.brake:
            return lo, hi
        amax = np.full(len(lo), self.config.max_joint_acc)
        return braking_bounds(lo, hi, q[self.qidx[self.hinges]], v[self.hinges], self.q_lo,
                              self.q_hi, amax, self.dt)  # fmt: skip

    def contact_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Position-level rows at the predicted pose (buffers, valid until the next call)."""
        m, p = self.character.model, self._pred
        q_pred = self._pred_qpos
        q_pred[:] = self.dyn.qpos
        mujoco.mj_integratePos(m, q_pred, self.dyn.qvel, self.dt)
        mujoco.mj_kinematics(m, p)
        mujoco.mj_comPos(m, p)
        # Per planted sole: site, anchor position and rotation matrix, views of the predicted
        # site pose, and the rows' buffers; rebuilt only when an anchor is replaced.
        if self.anchors_changed("position rows"):
            n = len(self.anchors)
            self._rows_buf = (np.empty((6 * n, self.character.nv)), np.empty(6 * n))
            self._anchor_list = [(self.character.feet[s].site, np.asarray(pos0, float),
                                  np.ascontiguousarray(_anchor_matrix(rot0)),
                                  p.site_xpos[self.character.feet[s].site],
                                  p.site_xmat[self.character.feet[s].site])
                                 for s, (pos0, rot0) in self.anchors.items()]  # fmt: skip
        J, b = self._rows_buf
        if step_kernels.AVAILABLE:
            for i, (site, pos0, R0, xpos, xmat) in enumerate(self._anchor_list):
                r = 6 * i
                mujoco.mj_jacSite(m, p, J[r : r + 3], J[r + 3 : r + 6], site)
                step_kernels.pose_rows_rhs(pos0, xpos, R0, xmat, self._inv_dt2, b[r : r + 6])
            return J, b
        for i, (site, pos0, R0, xpos, xmat) in enumerate(self._anchor_list):
            r = 6 * i
            mujoco.mj_jacSite(m, p, J[r : r + 3], J[r + 3 : r + 6], site)
            np.subtract(pos0, xpos, out=b[r : r + 3])
            b[r + 3 : r + 6] = rotation_error(R0, xmat.reshape(3, 3))
        b *= self._inv_dt2
        return J, b
