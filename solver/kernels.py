"""Compiled inner loop of the feet-planted controller's PD frame (numba, optional).

The controller's per-frame algebra is a few dozen operations on arrays of 5 to 35 numbers, where
numpy's per-call cost (about a microsecond each) dominates. When numba is installed, the
PD-frame algebra after the MuJoCo queries runs as one compiled function: :func:`pd_frame`. It
computes exactly what :meth:`.balance.FeetPlantedController.pd_motion` and the checks of
:meth:`~.balance.FeetPlantedController.step` compute in numpy (a test holds them equal), so the
controller uses it when :data:`AVAILABLE` and falls back to numpy otherwise (Blender's bundled
Python has no numba; ``STEPBALANCE_NUMBA=0`` in the environment forces the numpy path, for
benchmarks).

Nothing rigid-body is computed here: the mass matrix, bias forces, Jacobians and their
derivatives come from MuJoCo (:mod:`.dynamics`); this is the linear algebra that combines them.
"""

import os
from collections.abc import Callable

import numpy as np

try:
    if os.environ.get("STEPBALANCE_NUMBA", "1") == "0":  # benchmarks of the numpy path
        raise ImportError("disabled by STEPBALANCE_NUMBA=0")
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised inside Blender
    AVAILABLE = False

    def njit(*_args: object, **_kwargs: object) -> Callable:  # type: ignore[no-redef]
        return lambda f: f


#: ``pd_frame`` status: the Schur complement is rank deficient (use the SVD fallback).
RANK_DEFICIENT = 0
#: ``pd_frame`` status bits.
PHYSICS_OK, BOUNDS_OK, SOLVED = 1, 2, 4


@njit(cache=True)
def _cholesky(A: np.ndarray, L: np.ndarray, mindiag: float) -> bool:
    """Lower Cholesky factor of symmetric ``A`` into ``L``; False if a pivot is <= mindiag."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= mindiag:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@njit(cache=True)
def _cho_solve_rows(L: np.ndarray, X: np.ndarray) -> None:
    """Overwrite each row ``x`` of ``X`` with ``(L L^T)^-1 x``."""
    n = L.shape[0]
    for r in range(X.shape[0]):
        x = X[r]
        for i in range(n):  # L y = x
            s = x[i]
            for k in range(i):
                s -= L[i, k] * x[k]
            x[i] = s / L[i, i]
        for i in range(n - 1, -1, -1):  # L^T z = y, as column updates along rows of L
            x[i] /= L[i, i]
            xi = x[i]
            for k in range(i):
                x[k] -= L[i, k] * xi


@njit(cache=True)
def _tree_ldl(M: np.ndarray, parent: np.ndarray, LD: np.ndarray) -> None:
    """``M = L^T D L`` for a kinematic-tree mass matrix (Featherstone's factorisation, as in
    MuJoCo's ``mj_factorM``): nonzeros only between a dof and its ancestors, so no fill-in.
    ``LD`` holds D on the diagonal and L below it (row k, ancestor columns)."""
    n = M.shape[0]
    for k in range(n):
        i = k
        while i >= 0:
            LD[k, i] = M[k, i]
            i = parent[i]
    for k in range(n - 1, -1, -1):
        i = parent[k]
        while i >= 0:
            tmp = LD[k, i] / LD[k, k]
            j = i
            while j >= 0:
                LD[i, j] -= tmp * LD[k, j]
                j = parent[j]
            LD[k, i] = tmp
            i = parent[i]


@njit(cache=True)
def _tree_solve_rows(LD: np.ndarray, parent: np.ndarray, X: np.ndarray) -> None:
    """Overwrite each row ``x`` of ``X`` with ``M^-1 x`` from :func:`_tree_ldl`'s factor."""
    n = LD.shape[0]
    for r in range(X.shape[0]):
        x = X[r]
        for i in range(n - 1, -1, -1):  # L^-T
            xi = x[i]
            if xi != 0.0:
                j = parent[i]
                while j >= 0:
                    x[j] -= LD[i, j] * xi
                    j = parent[j]
        for i in range(n):  # D^-1
            x[i] /= LD[i, i]
        for i in range(n):  # L^-1
            j = parent[i]
            s = x[i]
            while j >= 0:
                s -= LD[i, j] * x[j]
                j = parent[j]
            x[i] = s


@njit(cache=True)
def _pose_error(
    xpos: np.ndarray, xmat: np.ndarray, pos0: np.ndarray, R0: np.ndarray, e: np.ndarray
) -> None:
    """Planted-sole pose error into ``e`` (6,): position (m), then the rotation vector (rad)
    from the anchor attitude ``R0`` to ``xmat``, in world axes (as ``mju_subQuat``)."""
    for a in range(3):
        e[a] = xpos[a] - pos0[a]
    # R_err = R0^T R (anchor frame); its axis is the same in world axes after R.
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for l in range(3):
                s += R0[3 * l + i] * xmat[3 * l + j]
            E[i, j] = s
    vx = 0.5 * (E[2, 1] - E[1, 2])
    vy = 0.5 * (E[0, 2] - E[2, 0])
    vz = 0.5 * (E[1, 0] - E[0, 1])
    sin_t = np.sqrt(vx * vx + vy * vy + vz * vz)
    cos_t = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    scale = np.arctan2(sin_t, cos_t) / sin_t if sin_t > 1e-12 else 1.0
    vx, vy, vz = scale * vx, scale * vy, scale * vz
    for a in range(3):
        e[3 + a] = xmat[3 * a] * vx + xmat[3 * a + 1] * vy + xmat[3 * a + 2] * vz


@njit(cache=True)
def pd_frame(
    M: np.ndarray,
    parent: np.ndarray,
    bias: np.ndarray,
    qpos: np.ndarray,
    qvel: np.ndarray,
    hinge_qadr: np.ndarray,
    pd_const: np.ndarray,
    qfrc_push: np.ndarray,
    rows: np.ndarray,
    site_xpos: np.ndarray,
    site_xmat: np.ndarray,
    sites: np.ndarray,
    anchor_pos: np.ndarray,
    anchor_mat: np.ndarray,
    scalars: np.ndarray,
    P: np.ndarray,
    c: np.ndarray,
    root_pos: np.ndarray,
    root_mat: np.ndarray,
    bound_centre: np.ndarray,
    bound_radius: np.ndarray,
    edges: np.ndarray,
    com: np.ndarray,
    out: np.ndarray,
    err: np.ndarray,
    out_bc: np.ndarray,
    work: np.ndarray,
) -> int:
    """One PD frame's algebra. Shapes: ``nv`` dofs (free root first, then hinges), ``f``
    planted feet and ``k = 6 f`` contact rows, ``R`` ground rows, ``K`` polygon edges.

    Args:
        M: (nv, nv) mass matrix with the stable-PD inertia on its diagonal; ``parent`` (nv,)
            MuJoCo's ``dof_parentid``.
        bias: (nv,) bias forces c(q, qvel).
        qpos, qvel: State; ``hinge_qadr`` (nv - 6,) the hinges' qpos addresses.
        pd_const: (3, nv - 6) rows ``Kp``, ``Kd + dt Kp``, ``tau_hold + Kp q_ref``.
        qfrc_push: (nv,) generalised push force (zeros when none acts).
        rows: (1 + 2k, nv) with the soles' Jacobians J in rows 1..k, Jdot in rows k+1..2k.
        site_xpos, site_xmat: MuJoCo's site poses; ``sites`` (f,) the soles' site ids;
            ``anchor_pos`` (f, 3), ``anchor_mat`` (f, 9) where they were planted. With ``sites``
            empty the contact rows are given: J in ``rows`` and b in ``out_bc``.
        scalars: ``[contact_kp, contact_kd, dt, mass, schur_mindiag, gravity]``.
        P, c: (R, 5), (R,) ground rows ``P y <= c`` on ``y = [F, p_xy F_z]``.
        root_pos, root_mat: Root origin (3,) and flat rotation matrix (9,), world.
        bound_centre, bound_radius: (2 (nv - 6),) position-unit joint bounds (see
            ``FeetPlantedController._within_bounds``).
        edges: (K, 3) polygon edges ``[n_x, n_y, h]`` (``n . p <= h`` inside).
        com: (3,) whole-body CoM (m, world).
        out: (nv + 14,) written: PD accelerations ``a`` (nv), their ground rows ``y`` (5),
            capture point x y (m), CoM velocity x y (m/s), capture margin (m), ZMP x y (m),
            ZMP margin (m), the pendulum's omega = sqrt(g / z_com) (1/s).
        err: (k,) sole pose errors, written. out_bc: (k,) contact right-hand side b, written
            (read when the rows are given).
        work: (nv (nv + k + 1) + 2 k^2 + k,) scratch.

    Returns:
        Status bits :data:`SOLVED`, :data:`PHYSICS_OK`, :data:`BOUNDS_OK`, or
        :data:`RANK_DEFICIENT` (then only ``err``, ``out_bc`` and the capture entries are set).
    """
    nv = M.shape[0]
    nh = nv - 6
    k = err.shape[0]
    ckp, ckd, dt, mass, mindiag, gravity = (
        scalars[0], scalars[1], scalars[2], scalars[3], scalars[4], scalars[5],
    )  # fmt: skip
    o = 0
    LD = work[o : o + nv * nv].reshape(nv, nv)
    o += nv * nv
    X = work[o : o + (1 + k) * nv].reshape(1 + k, nv)  # rows: rhs, J (then M^-1 of them)
    o += (1 + k) * nv
    S = work[o : o + k * k].reshape(k, k)
    o += k * k
    Ls = work[o : o + k * k].reshape(k, k)
    o += k * k
    lam = work[o : o + k]
    a = out[:nv]
    y = out[nv : nv + 5]
    cap = out[nv + 5 :]

    # Contact right-hand side: b = -Kp e - Kd J v - Jdot v (given in out_bc when sites is empty).
    for f in range(sites.shape[0]):
        _pose_error(site_xpos[sites[f]], site_xmat[sites[f]], anchor_pos[f], anchor_mat[f],
                    err[6 * f : 6 * f + 6])  # fmt: skip
    for i in range(k if sites.shape[0] > 0 else 0):
        jv = 0.0
        jdv = 0.0
        for j in range(nv):
            jv += rows[1 + i, j] * qvel[j]
            jdv += rows[1 + k + i, j] * qvel[j]
        out_bc[i] = -ckp * err[i] - ckd * jv - jdv

    # Capture point from the linear momentum M[:3] qvel.
    vx = 0.0
    vy = 0.0
    for j in range(nv):
        vx += M[0, j] * qvel[j]
        vy += M[1, j] * qvel[j]
    vx /= mass
    vy /= mass
    omega = np.sqrt(gravity / max(com[2], 1e-3))
    xi_x = com[0] + vx / omega
    xi_y = com[1] + vy / omega
    margin = 1e300
    for e in range(edges.shape[0]):
        margin = min(margin, edges[e, 2] - edges[e, 0] * xi_x - edges[e, 1] * xi_y)
    cap[0], cap[1], cap[2], cap[3], cap[4] = xi_x, xi_y, vx, vy, margin
    cap[8] = omega

    # Right-hand side tau_hold + Kp (q_ref - q) - (Kd + dt Kp) v + f_push - c, and M^-1 [rhs; J].
    for j in range(nv):
        X[0, j] = qfrc_push[j] - bias[j]
    for h in range(nh):
        X[0, 6 + h] += pd_const[2, h] - pd_const[0, h] * qpos[hinge_qadr[h]]
        X[0, 6 + h] -= pd_const[1, h] * qvel[6 + h]
    X[1:] = rows[1 : 1 + k]
    _tree_ldl(M, parent, LD)
    _tree_solve_rows(LD, parent, X)

    # Schur complement S = J M^-1 J^T and lam = S^-1 (b - J a_free).
    for i in range(k):
        s = out_bc[i]
        for j in range(nv):
            s -= rows[1 + i, j] * X[0, j]
        lam[i] = s
        for m2 in range(i + 1):
            s = 0.0
            for j in range(nv):
                s += rows[1 + i, j] * X[1 + m2, j]
            S[i, m2] = s
            S[m2, i] = s
    if not _cholesky(S, Ls, mindiag):
        return RANK_DEFICIENT
    _cho_solve_rows(Ls, lam.reshape(1, k))
    for j in range(nv):
        s = X[0, j]
        for i in range(k):
            s += lam[i] * X[1 + i, j]
        a[j] = s

    # Ground rows: the root force the ground supplies is the root part of J^T lam.
    w = np.zeros(6)
    for r in range(6):
        s = 0.0
        for i in range(k):
            s += rows[1 + i, r] * lam[i]
        w[r] = s
    wx = root_mat[0] * w[3] + root_mat[1] * w[4] + root_mat[2] * w[5]
    wy = root_mat[3] * w[3] + root_mat[4] * w[4] + root_mat[5] * w[5]
    y[0], y[1], y[2] = w[0], w[1], w[2]
    y[3] = root_pos[0] * w[2] - wy - root_pos[2] * w[0]
    y[4] = root_pos[1] * w[2] + wx - root_pos[2] * w[1]
    if abs(y[2]) > 1e-9:
        zx, zy = y[3] / y[2], y[4] / y[2]
        zm = 1e300
        for e in range(edges.shape[0]):
            zm = min(zm, edges[e, 2] - edges[e, 0] * zx - edges[e, 1] * zy)
        cap[5], cap[6], cap[7] = zx, zy, zm
    else:
        cap[5], cap[6], cap[7] = np.nan, np.nan, np.nan
    status = SOLVED
    viol = -1e300
    for r in range(P.shape[0]):
        s = -c[r]
        for j in range(5):
            s += P[r, j] * y[j]
        viol = max(viol, s)
    if viol <= 1e-9:
        status |= PHYSICS_OK

    # Joint bounds in position units: |q + dt v + dt^2 a - centre| <= radius, |dt^2 a| <= ...
    dt2 = dt * dt
    worst = -1e300
    for h in range(nh):
        acc = dt2 * a[6 + h]
        nxt = qpos[hinge_qadr[h]] + dt * qvel[6 + h] + acc
        worst = max(worst, abs(nxt - bound_centre[h]) - bound_radius[h])
        worst = max(worst, abs(acc - bound_centre[nh + h]) - bound_radius[nh + h])
    if worst <= 1e-6 * dt2:
        status |= BOUNDS_OK
    return status


@njit(cache=True)
def ground_map(
    M: np.ndarray,
    bias: np.ndarray,
    qfrc_push: np.ndarray,
    root_pos: np.ndarray,
    root_mat: np.ndarray,
    Aw: np.ndarray,
    bw: np.ndarray,
) -> None:
    """Ground rows ``y = Aw a + bw``, ``y = [F, p_x F_z, p_y F_z]`` (as
    ``Dynamics.ground_wrench_map``): ``L (M[:6] a + c[:6] - f_push[:6])`` with ``L`` mapping the
    root's generalised force (world force; torque about the root origin in the root frame)."""
    nv = M.shape[0]
    ox, oy, oz = root_pos[0], root_pos[1], root_pos[2]
    L = np.zeros((5, 6))
    L[0, 0] = 1.0
    L[1, 1] = 1.0
    L[2, 2] = 1.0
    L[3, 0], L[3, 2] = -oz, ox
    L[4, 1], L[4, 2] = -oz, oy
    for a in range(3):
        L[3, 3 + a] = -root_mat[3 + a]
        L[4, 3 + a] = root_mat[a]
    for r in range(5):
        s = 0.0
        for i in range(6):
            s += L[r, i] * (bias[i] - qfrc_push[i])
        bw[r] = s
        for j in range(nv):
            s = 0.0
            for i in range(6):
                s += L[r, i] * M[i, j]
            Aw[r, j] = s


@njit(cache=True)
def project_row(
    p: np.ndarray, c: float, Aw: np.ndarray, bw: np.ndarray, G_row: np.ndarray
) -> float:
    """One ground row ``p y <= c`` on ``y = Aw a + bw`` as ``G_row a <= c - p bw``: fills
    ``G_row = p Aw`` and returns ``c - p bw``."""
    s = c
    for i in range(p.shape[0]):
        s -= p[i] * bw[i]
    for j in range(Aw.shape[1]):
        t = 0.0
        for i in range(p.shape[0]):
            t += p[i] * Aw[i, j]
        G_row[j] = t
    return s


@njit(cache=True)
def project_rows(
    P: np.ndarray, c: np.ndarray, Aw: np.ndarray, bw: np.ndarray, G: np.ndarray, g: np.ndarray
) -> None:
    """``G = P Aw`` and ``g = c - P bw``: the ground rows ``P y <= c`` as ``G a <= g``."""
    for r in range(P.shape[0]):
        g[r] = project_row(P[r], c[r], Aw, bw, G[r])


@njit(cache=True)
def hinge_acc_bounds(
    qpos: np.ndarray,
    qvel: np.ndarray,
    hinge_qadr: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    dt: float,
    amax: float,
    lower: np.ndarray,
    upper: np.ndarray,
) -> None:
    """Eq. 14's ``|a| <= amax`` tightened so ``q + dt v + dt^2 a`` stays in range (as
    ``FeetPlantedController.acc_bounds``), for the hinges (dofs 6..)."""
    dt2 = dt * dt
    for h in range(hinge_qadr.shape[0]):
        free = qpos[hinge_qadr[h]] + dt * qvel[6 + h]
        up = min(amax, (q_hi[h] - free) / dt2)
        upper[h] = up
        lower[h] = min(max(-amax, (q_lo[h] - free) / dt2), up)


@njit(cache=True)
def affine(A: np.ndarray, b: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """``out = A x + b`` (small arrays, in order: the same sums as the loops it replaced)."""
    for r in range(A.shape[0]):
        s = b[r]
        for j in range(x.shape[0]):
            s += A[r, j] * x[j]
        out[r] = s


@njit(cache=True)
def force_zmp(Aw: np.ndarray, bw: np.ndarray, qacc: np.ndarray, out: np.ndarray) -> None:
    """``out`` (6,) = ground force (N) and ZMP (m, z = 0; NaN without normal force) of
    ``qacc`` from the ground rows."""
    y = np.empty(5)
    affine(Aw, bw, qacc, y)
    out[0], out[1], out[2] = y[0], y[1], y[2]
    if abs(y[2]) > 1e-9:
        out[3], out[4], out[5] = y[3] / y[2], y[4] / y[2], 0.0
    else:
        out[3], out[4], out[5] = np.nan, np.nan, np.nan


@njit(cache=True)
def qp_arrays(
    M: np.ndarray,
    bias: np.ndarray,
    qfrc_push: np.ndarray,
    f_push: np.ndarray,
    root_pos: np.ndarray,
    root_mat: np.ndarray,
    P: np.ndarray,
    c: np.ndarray,
    J: np.ndarray,
    b: np.ndarray,
    weights: np.ndarray,
    follow: np.ndarray,
    a_pd: np.ndarray,
    qpos: np.ndarray,
    qvel: np.ndarray,
    hinge_qadr: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    task: np.ndarray,
    edges: np.ndarray,
    H: np.ndarray,
    f: np.ndarray,
    A: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    sense: np.ndarray,
    Aw: np.ndarray,
    bw: np.ndarray,
) -> bool:
    """The feet-planted QP's arrays (see ``FeetPlantedController._solve``), in DAQP's layout:
    ``min 0.5 x^T H x + f^T x  s.t.  lower <= [x; A x] <= upper`` with equality rows where
    ``sense == 5``.

    Args:
        M, bias, qfrc_push: Mass matrix (first 6 rows used), bias and push generalised forces.
        f_push: (3,) push force (N, world).
        root_pos, root_mat: Root origin (3,) and flat rotation (9,).
        P, c: (R, 5), (R,) ground rows ``P y <= c``.
        J, b: (k, nv), (k,) planted-sole contact rows ``J a = b``.
        weights: (nv,) diagonal of A (eq. 11) for this phase; ``follow`` (nv,) 1 where a dof is
            pinned to ``a_pd``.
        qpos, qvel, hinge_qadr, q_lo, q_hi: State, hinge qpos addresses and ranges.
        task: ``[kind, com_weight, capture_gain, capture_task_margin_m, mass, dt,
            max_joint_acc, xi_x, xi_y, v_x, v_y, omega, cop_x, cop_y, cop_weight, m g]``;
            ``kind`` 0 none, 1 the capture-point task, 2 the reaction delay's ZMP held at
            ``cop`` (``FeetPlantedController._cop_task``).
        edges: (K, 3) support-polygon edges ``[n_x, n_y, h]``.
        H, f, A, lower, upper, sense: Written: (nv, nv), (nv,), (k + R, nv), (nv + k + R,) x3.
        Aw, bw: Written: (5, nv), (5,) ground rows ``y = Aw a + bw``.

    Returns:
        Whether a task was active.
    """
    nv = M.shape[0]
    k = J.shape[0]
    R = P.shape[0]
    ground_map(M, bias, qfrc_push, root_pos, root_mat, Aw, bw)
    # Constraint rows: contact equalities, then ground rows G = P Aw, g = c - P bw.
    for i in range(k):
        for j in range(nv):
            A[i, j] = J[i, j]
        lower[nv + i] = b[i]
        upper[nv + i] = b[i]
        sense[nv + i] = 5
    project_rows(P, c, Aw, bw, A[k:], upper[nv + k :])
    for r in range(R):
        lower[nv + k + r] = -1e30
        sense[nv + k + r] = 0
    # Simple bounds: eq. 14 tightened to the joint ranges; followers pinned to PD.
    for j in range(6):
        lower[j], upper[j], sense[j] = -1e30, 1e30, 0
    hinge_acc_bounds(qpos, qvel, hinge_qadr, q_lo, q_hi, task[5], task[6], lower[6:nv],
                     upper[6:nv])  # fmt: skip
    sense[6:nv] = 0
    for j in range(nv):
        if follow[j]:
            lower[j], upper[j], sense[j] = a_pd[j], a_pd[j], 5
    # Cost: (a - a_pd)^T W (a - a_pd) (+ the capture-point task's least squares).
    for i in range(nv):
        for j in range(nv):
            H[i, j] = 0.0
        H[i, i] = weights[i]
        f[i] = -weights[i] * a_pd[i]
    if task[0] == 0.0:
        return False
    if task[0] == 2.0:  # ZMP at cop: rows (P_xy - cop F_z) / (m g), weight task[14]
        px, py, ww, mg = task[12], task[13], task[14], task[15]
        cx = (bw[3] - px * bw[2]) / mg
        cy = (bw[4] - py * bw[2]) / mg
        C = np.empty((2, nv))  # the task's two rows, formed once
        for j in range(nv):
            C[0, j] = (Aw[3, j] - px * Aw[2, j]) / mg
            C[1, j] = (Aw[4, j] - py * Aw[2, j]) / mg
        for i in range(nv):
            f[i] += ww * (C[0, i] * cx + C[1, i] * cy)
            for j in range(nv):
                H[i, j] += ww * (C[0, i] * C[0, j] + C[1, i] * C[1, j])
        return True
    cw, gain, margin, mass = task[1], task[2], task[3], task[4]
    xi_x, xi_y, vx, vy, omega = task[7], task[8], task[9], task[10], task[11]
    edge = 0
    best = 1e300
    for e in range(edges.shape[0]):
        dist = edges[e, 2] - edges[e, 0] * xi_x - edges[e, 1] * xi_y
        if dist < best:
            best, edge = dist, e
    shortfall = margin - best
    if shortfall <= 0.0:
        return False
    kk = gain * omega
    tx = omega * (-kk * shortfall * edges[edge, 0] - vx)
    ty = omega * (-kk * shortfall * edges[edge, 1] - vy)
    cx = (bw[0] + f_push[0]) / mass - tx
    cy = (bw[1] + f_push[1]) / mass - ty
    for i in range(nv):
        ci0, ci1 = Aw[0, i] / mass, Aw[1, i] / mass
        f[i] += cw * (ci0 * cx + ci1 * cy)
        for j in range(nv):
            H[i, j] += cw * (ci0 * Aw[0, j] + ci1 * Aw[1, j]) / mass
    return True
