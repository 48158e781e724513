"""Rigid-body quantities from MuJoCo, and the ground reaction they imply.

Nothing here is hand-derived: the mass matrix ``M``, bias forces ``c`` (gravity, Coriolis and
centrifugal), Jacobians and their time derivatives, the centre of mass and momentum all come from
MuJoCo. The ground reaction follows from Newton–Euler on the free root: the root has no actuator,
so the generalised force it needs,

    w(qacc) = M[:6] qacc + c[:6] - (J_push^T f_push)[:6],

must be supplied by the ground through the feet (paper eq. 8–9: linear in the joint accelerations,
gravity and the push included). MuJoCo's free joint takes a world-frame force on its translational
dofs and a torque about the root origin in the root's *body* frame on its rotational dofs, so the
ground wrench is ``F = w[:3]`` and ``tau_o = R_root w[3:6]`` about the root origin ``o``.

The zero-moment point on the ground plane z = 0 (paper eq. 3–5, written for Z up) satisfies

    p_x F_z = o_x F_z - tau_y - o_z F_x
    p_y F_z = o_y F_z + tau_x - o_z F_y

Both sides are linear in ``qacc``, so "ZMP inside a convex polygon" is a set of linear
inequalities (paper eq. 15): for each edge with outward normal n and offset h, n·(p F_z) <= h F_z.
"""

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from . import kernels
from .character import Character
from .push import Push

GRAVITY = 9.81


@dataclass
class GroundWrenchMap:
    """The ground reaction as an affine function of ``qacc``.

    Rows of ``A @ qacc + b`` (world frame): ``[F_x, F_y, F_z, P_x, P_y]`` where ``F`` is the total
    ground reaction force (N) and ``P = p F_z`` is the ZMP scaled by the normal force (N m).
    """

    A: np.ndarray  # (5, nv)
    b: np.ndarray  # (5,)

    def evaluate(self, qacc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(force (3,) N, zmp (3,) m with z = 0) for ``qacc``."""
        if kernels.AVAILABLE:
            out = np.empty(6)
            kernels.force_zmp(self.A, self.b, qacc, out)
            return out[:3], out[3:]
        return wrench_force_zmp(self.A @ qacc + self.b)


def wrench_force_zmp(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(force (3,) N, zmp (3,) m with z = 0) from the rows ``[F_x, F_y, F_z, P_x, P_y]``;
    the ZMP is NaN when there is no normal force."""
    fz = float(y[2])
    zmp = np.array([y[3] / fz, y[4] / fz, 0.0]) if abs(fz) > 1e-9 else np.full(3, np.nan)
    return y[:3].copy(), zmp


class Dynamics:
    """MuJoCo queries at one state of a :class:`~.character.Character`.

    Call :meth:`update` with a state, then read the attributes (all world frame, SI units).

    ``armature`` (nv,), optional, adds to the diagonal of the mass matrix (MuJoCo's
    ``dof_armature``, on a private copy of the model): the stable-PD controller uses it for the
    acceleration-dependent part of its torques, so the factorisation MuJoCo makes anyway solves
    its dynamics. It changes only the hinge diagonal: the root rows ``M[:6]`` (ground reaction,
    momentum) and the bias forces stay the body's own.
    """

    def __init__(self, character: Character, armature: np.ndarray | None = None):
        self.character = character
        self.model = character.model
        if armature is not None:
            self.model = copy.copy(character.model)
            self.model.dof_armature[:] = character.model.dof_armature + np.asarray(armature)
            if np.any(self.model.dof_armature[:6] != character.model.dof_armature[:6]):
                raise ValueError("armature must be zero on the free root's six dofs")
        self.data = mujoco.MjData(self.model)
        nv = self.model.nv
        self.nv = nv
        self.M = np.zeros((nv, nv))
        self._M_lin = self.M[:3]  # the root's translational rows (a view)
        self._jacp = np.zeros((3, nv))
        self._jacr = np.zeros((3, nv))
        self.total_mass = float(self.model.body_subtreemass[1])
        self._body_ids: dict[str, int] = {}
        self._push_views: dict[tuple, tuple] = {}
        self._wrench_rows = np.zeros((5, 6))
        self._wrench_rows[:3, :3] = np.eye(3)
        # Views into data, valid for its lifetime and current after each update() (reading the
        # attributes of MjData makes a new array object every time): the root's origin (m) and
        # flat rotation matrix, qpos, qvel, the bias forces c(q, qvel) (M qacc + c = tau,
        # N / N m), and the whole-body CoM (m); all world frame.
        self.root_pos_world = self.data.xpos[1]
        self.root_mat_world = self.data.xmat[1]
        self.qpos, self.qvel = self.data.qpos, self.data.qvel
        self.bias = self.data.qfrc_bias
        self.com_world_view = self.data.subtree_com[0]

    def update(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Set the state and compute positions, mass matrix (and its factor), bias forces and
        velocities."""
        d = self.data
        self.qpos[:] = qpos
        self.qvel[:] = qvel
        mujoco.mj_fwdPosition(self.model, d)
        mujoco.mj_fwdVelocity(self.model, d)
        mujoco.mj_fullM(self.model, d, self.M)

    def solve_mass(self, X: np.ndarray, Y: np.ndarray) -> None:
        """``X`` with ``M X^T = Y^T`` for the rows of ``Y`` (k, nv), armature included, from the
        sparse factor MuJoCo made in :meth:`update`. ``X`` and ``Y`` are C-contiguous."""
        mujoco.mj_solveM(self.model, self.data, X, Y)

    @property
    def com_world(self) -> np.ndarray:
        return self.com_world_view.copy()

    def com_velocity(self) -> np.ndarray:
        """Whole-body CoM velocity (m/s, world): the root's translational rows of ``M qvel``
        are the total linear momentum (the free joint's linear velocity is in world axes)."""
        p = self._M_lin.dot(self.qvel)  # dot: matmul's BLAS call without its ufunc overhead
        p /= self.total_mass
        return p

    def com_jacobian(self) -> np.ndarray:
        """d com_world / d qvel (3, nv)."""
        J = np.zeros((3, self.nv))
        mujoco.mj_jacSubtreeCom(self.model, self.data, J, 1)
        return J

    def site_jacobian(self, site: int) -> np.ndarray:
        """(6, nv): rows 0-2 linear, 3-5 angular velocity of ``site`` (world)."""
        J = np.zeros((6, self.nv))
        mujoco.mj_jacSite(self.model, self.data, J[:3], J[3:], site)
        return J

    def site_jacobian_dot_qvel(self, site: int) -> np.ndarray:
        """(6,): dJ/dt @ qvel for ``site``: its acceleration when ``qacc = 0``."""
        m, d = self.model, self.data
        mujoco.mj_jacDot(m, d, self._jacp, self._jacr, d.site_xpos[site], int(m.site_bodyid[site]))
        return np.concatenate([self._jacp @ d.qvel, self._jacr @ d.qvel])

    def _body(self, name: str) -> int:
        bid = self._body_ids.get(name)
        if bid is None:
            bid = self._body_ids[name] = self.character.body_id(name)
        return bid

    def push_point_world(self, push: Push) -> np.ndarray:
        """World position (m) of the push's point on its body."""
        key = (push.body, push.point_body)
        views = self._push_views.get(key)
        if views is None:
            bid = self._body(push.body)
            views = (self.data.xpos[bid], self.data.xmat[bid], np.asarray(push.point_body, float))
            self._push_views[key] = views
        xpos, xmat, point = views
        p = np.empty(3)
        mujoco.mju_mulMatVec3(p, xmat, point)
        p += xpos
        return p

    def push_generalized_force(
        self, push: Push, force_world: np.ndarray, point_world: np.ndarray | None = None
    ) -> np.ndarray:
        """J_push^T f: the generalised force of ``force_world`` (N) at the push point
        (``point_world``, m, when the caller has it from :meth:`push_point_world`)."""
        fx, fy, fz = force_world.tolist()  # scalars: ndarray.any() is a ufunc reduction
        if not (fx or fy or fz):
            return np.zeros(self.nv)
        if point_world is None:
            point_world = self.push_point_world(push)
        bid = self._body(push.body)
        mujoco.mj_jac(self.model, self.data, self._jacp, None, point_world, bid)
        return force_world @ self._jacp

    def wrench_rows(self) -> np.ndarray:
        """(5, 6) rows mapping the root's generalised force (world force; torque about the root
        origin in the root frame) to ``[F_x, F_y, F_z, p_x F_z, p_y F_z]`` (a buffer, refilled
        by each call)."""
        R = self.root_mat_world  # row-major 3x3, flat
        o = self.root_pos_world
        L = self._wrench_rows
        L[3, :3] = (-o[2], 0.0, o[0])
        L[3, 3:] = -R[3:6]
        L[4, :3] = (0.0, -o[2], o[1])
        L[4, 3:] = R[0:3]
        return L

    def root_force_to_wrench_rows(self, w_root: np.ndarray) -> np.ndarray:
        """``[F_x, F_y, F_z, p_x F_z, p_y F_z]`` (5,) for the root generalised force ``w_root``
        (6,) the ground supplies: :meth:`wrench_rows` applied, in scalar arithmetic (cheaper than
        filling the rows for one vector)."""
        fx, fy, fz, tx, ty, tz = w_root.tolist()
        r = self.root_mat_world.tolist()
        ox, oy, oz = self.root_pos_world.tolist()
        wx = r[0] * tx + r[1] * ty + r[2] * tz  # torque about the root origin, world frame
        wy = r[3] * tx + r[4] * ty + r[5] * tz
        return np.array([fx, fy, fz, ox * fz - wy - oz * fx, oy * fz + wx - oz * fy])

    def root_force_to_twist(self, w_root: np.ndarray) -> float:
        """``T_z`` (N m), the ground's moment about the vertical through the world origin, for
        the root generalised force ``w_root`` (6,) the ground supplies (the sixth ground number
        beside :meth:`root_force_to_wrench_rows`' five; :meth:`ground_twist_row` as a map)."""
        fx, fy, _fz, tx, ty, tz = w_root.tolist()
        r = self.root_mat_world.tolist()
        ox, oy, _oz = self.root_pos_world.tolist()
        return r[6] * tx + r[7] * ty + r[8] * tz + ox * fy - oy * fx

    def ground_twist_row(self, qfrc_push: np.ndarray) -> tuple[np.ndarray, float]:
        """The ground's moment about the vertical through the world origin, ``T_z`` (N m), as
        ``(row (nv,), const)`` with ``T_z = row @ qacc + const``: the sixth ground row beside
        :meth:`ground_wrench_map`'s five (``T_z = (R_root w[3:6])_z + o_x F_y - o_y F_x``)."""
        R = self.root_mat_world
        o = self.root_pos_world
        L = np.array([-o[1], o[0], 0.0, R[6], R[7], R[8]])
        return L @ self.M[:6], float(L @ (self.bias[:6] - qfrc_push[:6]))

    def ground_wrench_map(self, qfrc_push: np.ndarray) -> GroundWrenchMap:
        """The ground reaction (force, scaled ZMP) as an affine map of ``qacc``."""
        if kernels.AVAILABLE:
            A, b = np.empty((5, self.nv)), np.empty(5)
            kernels.ground_map(
                self.M, self.bias, qfrc_push, self.root_pos_world, self.root_mat_world, A, b
            )
            return GroundWrenchMap(A, b)
        L = self.wrench_rows()
        return GroundWrenchMap(L @ self.M[:6], L @ (self.bias[:6] - qfrc_push[:6]))


def ground_reaction_from_motion(
    character: Character,
    qpos: np.ndarray,
    qvel: np.ndarray,
    qacc: np.ndarray,
    push_force: np.ndarray,
    push_point: np.ndarray,
    push_body: int,
    data: mujoco.MjData | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground reaction recomputed by whole-body Newton–Euler (``mj_rne``) for one frame.

    Independent of the controller's mass-matrix path: used to verify motion files. ``data``
    (optional, reused between frames) holds the frame's kinematics afterwards.

    Returns:
        (force (3,) N, torque about the world origin (3,) N m, zmp (3,) m) in the world frame.
    """
    m = character.model
    d = mujoco.MjData(m) if data is None else data
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    d.qacc[:] = qacc
    mujoco.mj_fwdPosition(m, d)
    mujoco.mj_fwdVelocity(m, d)
    tau = np.zeros(m.nv)
    mujoco.mj_rne(m, d, 1, tau)
    if np.any(push_force):
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jacp, None, push_point, push_body)
        tau -= jacp.T @ push_force
    R = d.xmat[1].reshape(3, 3)
    o = d.xpos[1]
    force = tau[:3].copy()
    torque = R @ tau[3:6] + np.cross(o, force)
    zmp = np.array([-torque[1] / force[2], torque[0] / force[2], 0.0])
    return force, torque, zmp
