"""The task QP that single support and landing solve each frame (:func:`solve_task_qp`): weighted
task rows and a posture term over the joint accelerations, subject to the contact equalities,
the ground reaction's rows and the hinge bounds, the free root's accelerations eliminated
through one sole's contact rows; with the lazy twist rows (:func:`twist_bounded_qp`) and the
pieces both controllers build their frame from.
"""

from dataclasses import dataclass

import numpy as np

from . import step_kernels
from .balance import ControlOutput, FeetPlantedController, null_space
from .character import Character
from .dynamics import GroundWrenchMap
from .errors import QPInfeasibleError
from .lazy_twist import LazyTwistRows
from .position_contact import PositionContactController
from .push import Push
from .qp import EQUALITY, NO_ROWS, SOFT, QPProblem, solve_qp, solve_qp_arrays
from .support import SupportPolygon

LEGS = ("hip", "knee", "ankle")


def upright_with_yaw(xmat: np.ndarray) -> np.ndarray:
    """(3, 3) the upright rotation (Z up) with the heading (yaw about Z) of ``xmat`` (a body's
    world rotation, 9 numbers or 3x3): the target of the pelvis-upright tasks."""
    R = np.asarray(xmat, float).reshape(3, 3)
    yaw = np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def task_posture_weights(
    character: Character, base: FeetPlantedController
) -> tuple[np.ndarray, np.ndarray]:
    """``(upper-body hinges, w_post)`` of a task-QP controller: the posture term's
    weights are the feet-planted ``weights`` on the upper body, 0.01 on the legs (their
    motion comes from the tasks) and 1e-4 on the root."""
    lower, upper = lower_body_dofs(character)[6:], upper_body_dofs(character)
    w = np.zeros(character.nv)
    w[upper] = base.weights[upper]
    w[lower] = 0.01
    w[:6] = 1e-4
    return upper, w


def frame_rows(base: PositionContactController, q: np.ndarray, v: np.ndarray, t: float,
               push: Push) -> tuple:  # fmt: skip
    """The start of a task-QP frame at state ``(q, v)``, time ``t``: ``(f_push, push point,
    contact rows Jc, bc at the predicted pose, ground wrench map, generalised push force)``."""
    dyn = base.dyn
    dyn.update(q, v)
    f_push = push.force_at(t)
    p_push = dyn.push_point_world(push)
    qfrc_push = dyn.push_generalized_force(push, f_push, p_push)
    Jc, bc = base.contact_rows()
    return f_push, p_push, Jc, bc, dyn.ground_wrench_map(qfrc_push), qfrc_push


def leg_dofs(character: Character, side: str) -> list[int]:
    return character.dofs(*(f"{g}_{side}" for g in LEGS))


def lower_body_dofs(character: Character) -> np.ndarray:
    """The lower body's dofs, in order: the free root's six, then both legs' hinges (the IK's
    dofs, :func:`.landing.recovery_reference`)."""
    legs = sorted(leg_dofs(character, "l") + leg_dofs(character, "r"))
    return np.concatenate([np.arange(6), np.array(legs)])


def upper_body_dofs(character: Character) -> np.ndarray:
    """The hinges of neither leg (trunk, neck, arms), in order: the dofs after the free root
    that :func:`lower_body_dofs` leaves out."""
    return np.setdiff1d(np.arange(6, character.nv), lower_body_dofs(character))


def posture_reference(
    q: np.ndarray,
    v: np.ndarray,
    w0: float,
    upper: np.ndarray,
    upper_qadr: np.ndarray,
    qpos_ref: np.ndarray,
) -> np.ndarray:
    """Posture accelerations (rad/s^2): the upper body back to the reference pose, every dof
    damped (critically, natural frequency ``w0`` in 1/s)."""
    a_ref = -2.0 * w0 * v
    a_ref[upper] += w0**2 * (qpos_ref[upper_qadr] - q[upper_qadr])
    return a_ref


def task_output(
    phase: str,
    qacc: np.ndarray,
    iterations: int,
    wmap: GroundWrenchMap,
    polygon: SupportPolygon,
    capture_xy: np.ndarray,
    f_push: np.ndarray,
    push_point: np.ndarray,
) -> ControlOutput:
    """The frame's :class:`ControlOutput` for a task-QP controller's accelerations."""
    grf, zmp = wmap.evaluate(qacc)
    return ControlOutput(
        qacc=qacc,
        phase=phase,
        grf=grf,
        zmp=zmp,
        zmp_margin=polygon.signed_distance(zmp[:2]),
        capture_margin=polygon.signed_distance(capture_xy),
        push_force=f_push,
        push_point=push_point,
        qp_iterations=iterations,
    )


@dataclass(slots=True)
class TaskQP:
    """One frame's task QP over the joint accelerations ``a`` (nv,), apart from its ground rows
    (which the lazy twist rows change between solves of the frame).

    Attributes:
        Jc, bc: Contact equalities ``Jc a = bc`` (6 rows per planted sole, position level).
        lo, hi: Hinge acceleration bounds ``lo <= a_h <= hi`` (rad/s^2, per ``base.hinges``).
        T, tt, wt: Task rows ``T a = tt`` and their weights (one per row).
        w_post, a_ref: Posture term ``(a - a_ref)^T diag(w_post) (a - a_ref)``.
    """

    Jc: np.ndarray
    bc: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    T: np.ndarray
    tt: np.ndarray
    wt: np.ndarray
    w_post: np.ndarray
    a_ref: np.ndarray


def solve_task_qp(
    base: FeetPlantedController,
    qp: TaskQP,
    G: np.ndarray,
    g: np.ndarray,
    what: str | tuple[str, float],
    memo: dict | None = None,
    soft: slice = NO_ROWS,
) -> tuple[np.ndarray, int]:
    """``min sum w (T a - t)^2 + (a - a_ref)^T diag(w_post) (a - a_ref)`` subject to the
    contact equalities ``Jc a = bc``, the ground rows ``G a <= g`` and the hinge bounds
    ``lo <= a_h <= hi`` (``qp``'s). Returns (qacc, QP iterations). The rows ``soft`` of ``G``
    are soft (:data:`.qp.SOFT`): broken where the others leave no solution, by little more
    than they force.

    With one or two planted soles (6 or 12 rows) the first sole's 6 rows fix the free root's
    accelerations given the hinges' (the root block of a sole Jacobian is a rigid-body map,
    always invertible): ``a = [r0 - K x; x]`` over the hinge accelerations ``x``, whose bounds
    are then simple bounds; a second sole's rows become 6 equality rows on ``x``. Where DAQP
    finds no solution with those rows (straight knees make them rank deficient), the
    equalities are eliminated through an SVD null space instead. ``memo``: one frame's store
    for the numpy path's objective terms, so a second solve of that frame with more ground
    rows (the lazy twist rows) reuses them (the compiled path recomputes them, cheaply)."""
    Jc, bc, lo, hi, T, tt, wt, w_post, a_ref = (qp.Jc, qp.bc, qp.lo, qp.hi, qp.T, qp.tt, qp.wt,
                                                qp.w_post, qp.a_ref)  # fmt: skip
    hinges = base.hinges
    nh = len(hinges)
    n_eq = Jc.shape[0] - 6
    qacc = None
    g_hard = g  # the rows the solution must keep
    if soft.stop > soft.start:
        g_hard = g.copy()
        g_hard[soft] = 1e30
    if n_eq in (0, 6) and base.__dict__.get("hinges_after_root", False):
        Gx, gx = (G, g) if n_eq == 0 else (np.concatenate((Jc[6:], G)), np.concatenate((bc[6:], g)))
        ng = len(gx)
        ws = _ss_workspace(base, nh, n_eq, ng)
        K, r0, Hn, fn = ws[:4]
        m = nh + ng  # the workspace's leading rows (C-contiguous views, as DAQP needs)
        GN, up, low, sense = ws[4][:ng], ws[5][:m], ws[6][:m], ws[7][:m]
        J1, b1 = (Jc, bc) if n_eq == 0 else (Jc[:6], bc[:6])
        ok = step_kernels.AVAILABLE and step_kernels.ss_qp_terms(
            J1, b1, T, tt, wt, w_post, a_ref, Gx, gx, K, r0, Hn, fn, GN, up[nh:]
        )
        if not ok:
            terms = memo.get("terms") if memo is not None else None
            if terms is None:  # a second solve of the frame only has more rows
                K, r0, Hn, fn, GN, gn = _ss_qp_terms(J1, b1, T, tt, wt, w_post, a_ref, Gx, gx)
                if memo is not None:
                    memo["terms"] = (K, r0, Hn, fn)
            else:
                K, r0, Hn, fn = terms
                GN, gn = Gx[:, 6:] - Gx[:, :6] @ K, gx - Gx[:, :6] @ r0
            up[nh:] = gn
        low[:nh] = lo
        up[:nh] = hi
        if n_eq:  # the second sole's rows are equalities
            low[nh : nh + n_eq] = up[nh : nh + n_eq]
        soft_sense = slice(nh + n_eq + soft.start, nh + n_eq + soft.stop)
        sense[soft_sense] = SOFT
        try:
            sol = solve_qp_arrays(Hn, fn, GN, low, up, base.config.qp_solver, sense)
        finally:
            sense[soft_sense] = 0  # the workspace is reused
        if sol.found:
            qacc = np.empty(Jc.shape[1])
            if step_kernels.AVAILABLE:
                if not step_kernels.ss_finish(K, r0, sol.x, G, g_hard, qacc):
                    raise QPInfeasibleError(f"{_label(what)} violates ground rows")
                return qacc, sol.iterations
            qacc[6:] = sol.x
            qacc[:6] = r0 - K @ sol.x
        elif n_eq == 0:
            raise QPInfeasibleError(f"{_label(what)} infeasible{_at_limits(base, lo, hi)}")
    if qacc is None:  # the contact equalities through an SVD null space
        WT = T.T * wt
        H = WT @ T + np.diag(w_post)
        f = -(WT @ tt) - w_post * a_ref
        a_p, N = null_space(Jc, bc)
        Hn = N.T @ H @ N + 1e-9 * np.eye(N.shape[1])
        fn = N.T @ (H @ a_p + f)
        Bh = N[hinges]
        ah_p = a_p[hinges]
        A = np.vstack([G @ N, Bh])
        up = np.concatenate([g - G @ a_p, hi - ah_p])
        low = np.concatenate([np.full(len(g), -1e30), lo - ah_p])
        sense = np.zeros(len(up), dtype=np.int32)
        sense[soft] = SOFT
        sol = solve_qp(QPProblem(Hn, fn, A, low, up, sense), base.config.qp_solver)
        if not sol.found:
            raise QPInfeasibleError(f"{_label(what)} infeasible{_at_limits(base, lo, hi)}")
        qacc = a_p + N @ sol.x
    if not np.all(G @ qacc <= g_hard + 1e-6 * (1 + np.abs(g_hard))):
        raise QPInfeasibleError(f"{_label(what)} violates ground rows")
    return qacc, sol.iterations


def _ss_workspace(base: FeetPlantedController, nh: int, n_eq: int, ng: int) -> tuple:
    """The reduced QP's arrays for ``n_eq`` equality rows, reused frame after frame (DAQP
    copies its input): ``(K, r0, Hn, fn, GN, upper, lower, sense)``, the last four with room
    for at least ``ng`` rows (grown by doubling; the lazy twist rows change the count)."""
    key = "_ss_workspace_eq6" if n_eq else "_ss_workspace_eq0"
    ws = base.__dict__.get(key)
    if ws is None or ws[4].shape[0] < ng:
        cap = max(ng, 2 * ws[4].shape[0]) if ws is not None else ng
        sense = np.zeros(nh + cap, dtype=np.int32)
        sense[nh : nh + n_eq] = EQUALITY
        ws = base.__dict__[key] = (
            np.empty((6, nh)), np.empty(6), np.empty((nh, nh)), np.empty(nh),
            np.empty((cap, nh)), np.empty(nh + cap), np.full(nh + cap, -1e30), sense,
        )  # fmt: skip
    return ws


def twist_bounded_qp(
    base: FeetPlantedController,
    twist: LazyTwistRows,
    qp: TaskQP,
    G: np.ndarray,
    g: np.ndarray,
    what: str | tuple[str, float],
    soft: slice = NO_ROWS,
) -> tuple[np.ndarray, int]:
    """:func:`solve_task_qp` with the ground rows ``G a <= g`` (in ``twist``'s buffer, ``soft``
    of them soft) and the lazy twist rows: solved again, with the rows a solution breaks, until
    it keeps them all (each pass adds a row, so at most ``len(twist)`` passes)."""
    memo: dict = {}
    while True:
        Gq, gq = twist.with_rows(len(g))
        qacc, iters = solve_task_qp(base, qp, Gq, gq, what, memo, soft)
        if twist.accept(qacc):
            return qacc, iters


def _label(what: str | tuple[str, float]) -> str:
    """``"NAME at t=T s"`` from ``(NAME, T)`` (formatted only when a failure is reported)."""
    return what if isinstance(what, str) else f"{what[0]} at t={what[1]:.2f} s"


def _ss_qp_terms(Jc: np.ndarray, bc: np.ndarray, T: np.ndarray, tt: np.ndarray, wt: np.ndarray,
                 w_post: np.ndarray, a_ref: np.ndarray, G: np.ndarray, g: np.ndarray) -> tuple:  # fmt: skip
    """Numpy form of :func:`.step_kernels.ss_qp_terms`: ``(K, r0, Hn, fn, GN, gn)``."""
    nh = Jc.shape[1] - 6
    K, r0 = _root_solve(Jc, bc)
    TN = T[:, 6:] - T[:, :6] @ K
    WTN = TN.T * wt
    w_r, w_h = w_post[:6], w_post[6:]
    Hn = WTN @ TN + (K.T * w_r) @ K
    Hn.flat[:: nh + 1] += w_h + 1e-9
    fn = WTN @ (T[:, :6] @ r0 - tt) - w_h * a_ref[6:] - K.T @ (w_r * (r0 - a_ref[:6]))
    return K, r0, Hn, fn, G[:, 6:] - G[:, :6] @ K, g - G[:, :6] @ r0


def _root_solve(Jc: np.ndarray, bc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(K, r0)`` with ``Jr K = Jh`` and ``Jr r0 = bc`` for one sole's 6 contact rows
    ``Jc = [Jr | Jh]`` (free root | hinges). MuJoCo's free joint has world linear and body
    angular velocity, so ``Jr = [[I, C], [0, R]]`` (``R`` the root's rotation) and its inverse
    is ``[[I, -C R^T], [0, R^T]]``; any other structure is solved by LU."""
    Jr = Jc[:, :6]
    if np.abs(Jr[:3, :3] - np.eye(3)).max() < 1e-12 and np.abs(Jr[3:, :3]).max() < 1e-12:
        C, Rt = Jr[:3, 3:], Jr[3:, 3:].T
        K = np.empty((6, Jc.shape[1] - 6))
        np.matmul(Rt, Jc[3:, 6:], out=K[3:])
        K[:3] = Jc[:3, 6:] - C @ K[3:]
        rb = Rt @ bc[3:]
        return K, np.concatenate([bc[:3] - C @ rb, rb])
    K_r = np.linalg.solve(Jr, np.column_stack([Jc[:, 6:], bc]))
    return K_r[:, :-1], K_r[:, -1]


def _at_limits(base: FeetPlantedController, lo: np.ndarray, hi: np.ndarray) -> str:
    """Names of the hinges whose acceleration bounds have collapsed (``lo == hi``): they reach
    their range limit still moving and cannot stop there within their acceleration bound, the
    usual reason a QP has no solution (the text is appended to the failure reason); and, with
    braking bounds, those left less than a quarter of their acceleration range because they
    must brake to stop before a range limit."""
    width = hi - lo
    names = base.character.dof_names
    pinned = np.flatnonzero(width <= 1e-9)
    text = ""
    if len(pinned):
        text = "; at a range limit, still moving: " + ", ".join(
            names[base.hinges[i]] for i in pinned
        )
    if getattr(base, "brake", False):
        braking = np.flatnonzero((width > 1e-9) & (width < 0.5 * base.config.max_joint_acc))
        if len(braking):
            text += "; braking before a range limit: " + ", ".join(
                names[base.hinges[i]] for i in braking
            )
    return text
