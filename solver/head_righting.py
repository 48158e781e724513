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
        rx = m.jnt_range[m.dof_jntid[self.dof_x]]
        ry = m.jnt_range[m.dof_jntid[self.dof_y]]
        self.range_x = (float(rx[0]) + margin_rad, float(rx[1]) - margin_rad)
        self.range_y = (float(ry[0]) + margin_rad, float(ry[1]) - margin_rad)

    def angles(self, xmat: np.ndarray) -> tuple[float, float]:
        """``(q_x, q_y)`` (rad) of the reference for the bodies' world rotations ``xmat``
        (MuJoCo's ``data.xmat``, (nbody, 9))."""
        R = xmat[self.thorax]  # row-major 3x3: u = R^T e_z is its last row
        ux, uy, uz = float(R[6]), float(R[7]), float(R[8])
        qy = math.asin(max(-1.0, min(1.0, ux)))
        qx = math.atan2(-uy, uz)
        g = self.gain
        return (min(max(g * qx, self.range_x[0]), self.range_x[1]),
                min(max(g * qy, self.range_y[0]), self.range_y[1]))  # fmt: skip
