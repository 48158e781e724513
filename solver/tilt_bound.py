"""A body's tilt from the vertical, bounded: :class:`TiltBound`, one row ``G a <= g`` of a QP
over joint accelerations.

World frame, Z up. The tilt is the angle (rad) between the body's own z axis and the world's
+Z (:func:`.validate.tilt_from_vertical_deg` measures the same angle in degrees).
"""

import math
from collections.abc import Callable

import mujoco
import numpy as np

from .character import Character
from .errors import QPInfeasibleError


def stopping_speed(room: float, amax: float, dt: float) -> float:
    """The largest speed (toward a bound ``room`` away, >= 0) after a frame of semi-implicit Euler
    from which braking at ``amax`` still stops at the bound: the scalar form of
    :func:`.position_contact.braking_bounds`' ``v_up``."""
    ad = amax * dt
    return -ad + math.sqrt(ad * ad + 2.0 * amax * max(room, 0.0))


class TiltBound:
    """Keeps ``body``'s z axis within ``max_tilt`` (rad) of the vertical, braked as the joint
    ranges are (:func:`.position_contact.braking_bounds`): whatever the tilt's rate, it can
    still stop before the bound at ``brake`` (rad/s^2).

    The row is on ``s = z_b . e_z``, the cosine of the tilt, with ``z_b`` the body's z axis in
    the world: ``s >= cos(max_tilt)``. With ``w`` the body's angular velocity,
    ``s' = (w x z_b)_z`` and ``s'' = ((J_r a + dJ_r v) x z_b)_z + (w x (w x z_b))_z``, affine in
    the joint accelerations ``a`` (``J_r``, ``dJ_r``: the body's rotational Jacobian and its
    derivative, from MuJoCo). Semi-implicit Euler, as the controllers integrate: the rate
    after the frame may not exceed the speed from which ``brake`` (scaled to ``s``: times
    ``sin(max_tilt)``) still stops ``s`` at its bound.
    """

    def __init__(self, model: mujoco.MjModel, body: int, max_tilt: float, brake: float):
        if not 0.0 < max_tilt < math.pi:
            raise ValueError(f"max_tilt must be in (0, pi) rad, got {max_tilt}")
        self.model, self.body = model, body
        self.name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
        self.dt = float(model.opt.timestep)
        self.s_min = math.cos(max_tilt)
        self.amax = float(brake) * math.sin(max_tilt)
        self._jr = np.zeros((3, model.nv))
        self._jdr = np.zeros((3, model.nv))

    def blame(
        self, err: QPInfeasibleError, g: np.ndarray, i: int, retry: Callable[[], object]
    ) -> QPInfeasibleError:
        """The error to raise for a QP with no solution (``err``) whose row ``i`` of ``g`` is
        this bound's: the frame is solved again with that row relaxed (``retry``), and if that
        has a solution the bound is named as what left none."""
        g[i] = 1e30
        try:
            retry()
        except QPInfeasibleError:
            return err
        deg = math.degrees(math.acos(self.s_min))
        return QPInfeasibleError(
            f"{err}; this frame is solvable without the {self.name}'s tilt bound ({deg:.0f} deg)"
        )

    def tilt(self, data: mujoco.MjData) -> float:
        """The body's tilt (rad) in ``data`` (kinematics computed)."""
        return math.acos(max(-1.0, min(1.0, float(data.xmat[self.body][8]))))

    def write(self, data: mujoco.MjData, qvel: np.ndarray, row: np.ndarray) -> float:
        """Fill ``row`` (nv,) with ``G`` and return ``g`` of ``G a <= g`` for the state in
        ``data`` (its kinematics and com velocities computed, ``qvel`` its velocity)."""
        m, b, dt = self.model, self.body, self.dt
        jr, jdr = self._jr, self._jdr
        mujoco.mj_jacBody(m, data, None, jr, b)
        mujoco.mj_jacDot(m, data, None, jdr, data.xpos[b], b)
        R = data.xmat[b]
        zx, zy, zz = float(R[2]), float(R[5]), float(R[8])  # the body's z axis (a column)
        wx, wy, wz = (jr @ qvel).tolist()
        dx, dy, _ = (jdr @ qvel).tolist()
        s_dot = wx * zy - wy * zx
        # (w x (w x z))_z = w_z (w . z) - z_z |w|^2
        c = (
            dx * zy
            - dy * zx
            + wz * (wx * zx + wy * zy + wz * zz)
            - zz * (wx * wx + wy * wy + wz * wz)
        )
        # On u = -s <= -s_min: u's rate after the frame at most v_up (braking_bounds' form),
        # but never braked harder than amax in one frame: a tilt already beyond the bound, or
        # closing on it faster than amax can stop, is braked at amax (the QP stays feasible).
        v_up = max(stopping_speed(zz - self.s_min, self.amax, dt), -s_dot - self.amax * dt)
        np.multiply(jr[0], -zy, out=row)
        row += zx * jr[1]
        return (v_up + s_dot) / dt + c


def thorax_bound(character: Character, max_tilt: float, brake: float) -> TiltBound | None:
    """The stepping QPs' bound on the thorax (``StepConfig.thorax_tilt_max`` and
    ``thorax_tilt_brake``), or None when ``max_tilt`` is ``inf`` (off)."""
    if not math.isfinite(max_tilt):
        return None
    return TiltBound(character.model, character.body_id("thorax"), max_tilt, brake)


def solve_naming_bound(
    bound: TiltBound | None, g: np.ndarray, i: int, solve: Callable[[], tuple]
) -> tuple:
    """``solve()``; if it has no solution and row ``i`` of ``g`` is ``bound``'s, the error
    says whether the bound is what left none (:meth:`TiltBound.blame`)."""
    try:
        return solve()
    except QPInfeasibleError as err:
        if bound is None:
            raise
        raise bound.blame(err, g, i, solve) from err
