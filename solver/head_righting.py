"""Head righting: the neck's posture reference that keeps the head upright in the world.

People hold the head nearly level while the trunk bends (the vestibulocollic and
cervicocollic reflexes). A neck PD toward a fixed angle relative to the thorax instead lets
the head go with the trunk and, the neck being soft for the light head, whip past it.

The reference is the neck angle that puts the head's z axis on the world's vertical, given
the thorax's orientation now: with the neck ``Rz(q_z) Rx(q_x) Ry(q_y)`` (``q_z = 0``, the
head keeps the thorax's heading) and ``u`` the world's up axis in the thorax frame,
``u = (sin q_y, -sin q_x cos q_y, cos q_x cos q_y)``, so ``q_y = asin u_x`` and
``q_x = atan2(-u_y, u_z)``. It is scaled by ``gain`` (1 levels the head, 0 holds the neck
straight) and kept ``margin_rad`` inside the neck's range.
"""

import math

import numpy as np

from .character import Character


class HeadRighting:
    """The head-levelling neck reference of a character.

    Args:
        character: The character (its ``thorax`` body and ``neck_x``/``neck_y`` hinges).
        gain: Fraction of the levelling angle taken (0 to 1).
        margin_rad: How far inside the neck's joint range the reference stays (rad).
    """

    def __init__(self, character: Character, gain: float, margin_rad: float = 0.1):
        m = character.model
        self.gain = float(gain)
        self.thorax = character.body_id("thorax")
        names = character.dof_names
        self.dof_x, self.dof_y = names.index("neck_x"), names.index("neck_y")
        self.qadr_x = int(m.jnt_qposadr[m.dof_jntid[self.dof_x]])
        self.qadr_y = int(m.jnt_qposadr[m.dof_jntid[self.dof_y]])
        rx = m.jnt_range[m.dof_jntid[self.dof_x]]
        ry = m.jnt_range[m.dof_jntid[self.dof_y]]
        self.range_x = (float(rx[0]) + margin_rad, float(rx[1]) - margin_rad)
        self.range_y = (float(ry[0]) + margin_rad, float(ry[1]) - margin_rad)

    def up_in_thorax(self, xmat: np.ndarray) -> np.ndarray:
        """View of ``u`` (3,) in the bodies' world rotations ``xmat`` (MuJoCo's
        ``data.xmat``, (nbody, 9), row-major): ``R^T e_z`` is the last row of the thorax's."""
        return xmat[self.thorax, 6:9]

    def angles(self, ux: float, uy: float, uz: float) -> tuple[float, float]:
        """``(q_x, q_y)`` (rad) of the reference for the world's up axis ``u`` in the thorax
        frame (:meth:`up_in_thorax`)."""
        g = self.gain
        qx = g * math.atan2(-uy, uz)
        qy = g * math.asin(-1.0 if ux < -1.0 else 1.0 if ux > 1.0 else ux)
        (x_lo, x_hi), (y_lo, y_hi) = self.range_x, self.range_y
        return (x_lo if qx < x_lo else x_hi if qx > x_hi else qx,
                y_lo if qy < y_lo else y_hi if qy > y_hi else qy)  # fmt: skip

    def write(self, xmat: np.ndarray, qpos_ref: np.ndarray) -> tuple[float, float]:
        """Set the neck's ``x``/``y`` entries of the posture reference ``qpos_ref`` (qpos-sized)
        in place, for the bodies' world rotations ``xmat``; returns them (rad)."""
        qx, qy = self.angles(*self.up_in_thorax(xmat).tolist())
        qpos_ref[self.qadr_x], qpos_ref[self.qadr_y] = qx, qy
        return qx, qy


class NeckRate:
    """The levelling reference's rate (rad/s), for a neck PD that should track it rather than
    lag it: a critically damped ``a = w0^2 (q_ref - q) - 2 w0 v`` trails a reference moving at
    ``r`` by ``2 r / w0`` (at the task QPs' ``w0 = 6``, a third of a second: the head of a
    trunk straightening at 2 rad/s pitched 20 deg back). Adding ``2 w0 r`` (a torque PD:
    ``Kd r``) makes the damping act on ``v - r``. The rate is the reference's change since the
    last frame (0 on the first)."""

    def __init__(self, head: HeadRighting, dt: float):
        self.head = head
        self.dt = float(dt)
        self._prev: tuple[float, float] | None = None
        self.rate = (0.0, 0.0)

    def update(self, qx: float, qy: float) -> None:
        """Take this frame's reference angles (rad, :meth:`HeadRighting.angles`)."""
        if self._prev is not None:
            self.rate = ((qx - self._prev[0]) / self.dt, (qy - self._prev[1]) / self.dt)
        self._prev = (qx, qy)

    def feed_forward(self, a_ref: np.ndarray, w0: float) -> None:
        """Add ``2 w0 r`` to the neck's entries of the posture accelerations ``a_ref``
        (nv-sized, rad/s^2), in place."""
        a_ref[self.head.dof_x] += 2.0 * w0 * self.rate[0]
        a_ref[self.head.dof_y] += 2.0 * w0 * self.rate[1]
