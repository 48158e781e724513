"""Compiled assembly of the single-support QP of :mod:`.task_qp` (numba, optional).

One stance sole's six contact rows fix the free root's accelerations given the hinges'
(:func:`.task_qp._root_solve`), so the QP's variables are the hinge accelerations. Forming its
Hessian, linear term and ground rows from the task rows is a few dozen products of arrays of 3 to
35 numbers, where numpy's per-call cost dominates; :func:`ss_qp_terms` does it in one compiled
call. It computes exactly what the numpy path of :func:`.task_qp.solve_task_qp` computes (a test
holds them equal); without numba (Blender's bundled Python) the numpy path runs. The arms'
clearance rows (:mod:`.arm_clearance`: the capsule pairs' distances and rates, the choice of
near pairs, a pair's row) are compiled here too, each with its numpy twin there.
"""

import math

import numpy as np

# numba if installed and not disabled (STEPBALANCE_NUMBA=0); AVAILABLE is re-exported.
from .kernels import AVAILABLE as AVAILABLE
from .kernels import affine, ground_map, njit, project_row


@njit(cache=True)
def ss_qp_terms(
    Jc: np.ndarray,
    bc: np.ndarray,
    T: np.ndarray,
    tt: np.ndarray,
    wt: np.ndarray,
    w_post: np.ndarray,
    a_ref: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    K: np.ndarray,
    r0: np.ndarray,
    Hn: np.ndarray,
    fn: np.ndarray,
    GN: np.ndarray,
    gn: np.ndarray,
) -> bool:
    """Fill ``K, r0`` (root accelerations ``r0 - K x``), ``Hn, fn`` (objective over the hinge
    accelerations ``x``) and ``GN x <= gn`` (ground rows). False (nothing usable) if the root
    block of ``Jc`` is not ``[[I, C], [0, R]]``.

    ``Hn = TN^T W TN + K^T W_r K + diag(w_h) + 1e-9 I`` with ``TN = T_h - T_r K``,
    ``fn = TN^T W (T_r r0 - tt) - w_h a_ref_h - K^T W_r (r0 - a_ref_r)``,
    ``GN = G_h - G_r K``, ``gn = g - G_r r0`` (``_r``: the 6 root columns, ``_h``: hinges).
    """
    nv = Jc.shape[1]
    nh = nv - 6
    for i in range(3):
        for j in range(3):
            if abs(Jc[i, j] - (1.0 if i == j else 0.0)) > 1e-12 or abs(Jc[3 + i, j]) > 1e-12:
                return False
    # K = Jr^-1 Jh, r0 = Jr^-1 bc with Jr^-1 = [[I, -C R^T], [0, R^T]].
    rb = np.zeros(3)
    for i in range(3):
        s = 0.0
        for k in range(3):
            s += Jc[3 + k, 3 + i] * bc[3 + k]
        rb[i] = s
    for i in range(3):
        s = bc[i]
        for k in range(3):
            s -= Jc[i, 3 + k] * rb[k]
        r0[i] = s
        r0[3 + i] = rb[i]
    for j in range(nh):
        for i in range(3):
            s = 0.0
            for k in range(3):
                s += Jc[3 + k, 3 + i] * Jc[3 + k, 6 + j]
            K[3 + i, j] = s
        for i in range(3):
            s = Jc[i, 6 + j]
            for k in range(3):
                s -= Jc[i, 3 + k] * K[3 + k, j]
            K[i, j] = s
    # Each entry below sums its terms in index order, one entry at a time for the short sums;
    # the many entries of Hn and of the rows reduced by K are summed four side by side, which
    # the CPU overlaps where one sum alone waits on every addition (the same numbers; 9 us
    # instead of 12.6 for a single-support frame of Fig. 7).
    nt = T.shape[0]
    TN = np.empty((nt, nh))
    e = np.empty(nt)  # W (T_r r0 - tt)
    for t in range(nt):
        s = 0.0
        for k in range(6):
            s += T[t, k] * r0[k]
        e[t] = wt[t] * (s - tt[t])
    _reduce(T, K, TN)
    u = np.empty(6)  # W_r (r0 - a_ref_r)
    for k in range(6):
        u[k] = w_post[k] * (r0[k] - a_ref[k])
    for i in range(nh):
        s = -w_post[6 + i] * a_ref[6 + i]
        for t in range(nt):
            s += TN[t, i] * e[t]
        for k in range(6):
            s -= K[k, i] * u[k]
        fn[i] = s
    WTN = np.empty((nt, nh))  # W TN
    for t in range(nt):
        for i in range(nh):
            WTN[t, i] = TN[t, i] * wt[t]
    WK = np.empty((6, nh))  # W_r K
    for k in range(6):
        for i in range(nh):
            WK[k, i] = K[k, i] * w_post[k]
    for i in range(nh):
        j = i
        while j + 3 < nh:  # four entries' sums side by side
            s0 = s1 = s2 = s3 = 0.0
            for t in range(nt):
                w = WTN[t, i]
                s0 += w * TN[t, j]
                s1 += w * TN[t, j + 1]
                s2 += w * TN[t, j + 2]
                s3 += w * TN[t, j + 3]
            for k in range(6):
                w = WK[k, i]
                s0 += w * K[k, j]
                s1 += w * K[k, j + 1]
                s2 += w * K[k, j + 2]
                s3 += w * K[k, j + 3]
            Hn[i, j], Hn[i, j + 1], Hn[i, j + 2], Hn[i, j + 3] = s0, s1, s2, s3
            j += 4
        while j < nh:
            s0 = 0.0
            for t in range(nt):
                s0 += WTN[t, i] * TN[t, j]
            for k in range(6):
                s0 += WK[k, i] * K[k, j]
            Hn[i, j] = s0
            j += 1
        Hn[i, i] += w_post[6 + i] + 1e-9
        for j in range(i + 1, nh):
            Hn[j, i] = Hn[i, j]
    for r in range(G.shape[0]):
        s = g[r]
        for k in range(6):
            s -= G[r, k] * r0[k]
        gn[r] = s
    _reduce(G, K, GN)
    return True


@njit(cache=True)
def _reduce(A: np.ndarray, K: np.ndarray, out: np.ndarray) -> None:
    """``out = A_h - A_r K`` (``A_r``: the first 6 columns, ``A_h``: the rest), each entry
    summed in the order ``A_h[r, j] - A_r[r, 0] K[0, j] - ... - A_r[r, 5] K[5, j]``."""
    nh = K.shape[1]
    for r in range(out.shape[0]):
        j = 0
        while j + 3 < nh:  # four entries side by side
            s0, s1, s2, s3 = A[r, 6 + j], A[r, 7 + j], A[r, 8 + j], A[r, 9 + j]
            for k in range(6):
                a = A[r, k]
                s0 -= a * K[k, j]
                s1 -= a * K[k, j + 1]
                s2 -= a * K[k, j + 2]
                s3 -= a * K[k, j + 3]
            out[r, j], out[r, j + 1], out[r, j + 2], out[r, j + 3] = s0, s1, s2, s3
            j += 4
        while j < nh:
            s0 = A[r, 6 + j]
            for k in range(6):
                s0 -= A[r, k] * K[k, j]
            out[r, j] = s0
            j += 1


@njit(cache=True)
def touchdown_rows(
    jp: np.ndarray,
    jr: np.ndarray,
    pos_pred: np.ndarray,
    mat_pred: np.ndarray,
    pos_now: np.ndarray,
    mat_now: np.ndarray,
    corners: np.ndarray,
    rho: float,
    dt: float,
    rows: np.ndarray,
    lims: np.ndarray,
) -> None:
    """Rows ``rows a <= lims`` for ``z' >= rho z`` at each sole corner (body frame ``corners``):
    ``z' = z_pred + dt^2 (jp_z + r_y jr_x - r_x jr_y) a`` with ``r`` the corner relative to the
    foot origin at the predicted pose (``jp, jr``: the foot body's Jacobian there), ``z`` the
    corner's height now. ``mat_*``: row-major 3x3 rotations as 9 numbers."""
    dt2 = dt * dt
    for c in range(corners.shape[0]):
        rx = mat_pred[0] * corners[c, 0] + mat_pred[1] * corners[c, 1] + mat_pred[2] * corners[c, 2]
        ry = mat_pred[3] * corners[c, 0] + mat_pred[4] * corners[c, 1] + mat_pred[5] * corners[c, 2]
        rz = mat_pred[6] * corners[c, 0] + mat_pred[7] * corners[c, 1] + mat_pred[8] * corners[c, 2]
        z_now = pos_now[2] + (
            mat_now[6] * corners[c, 0] + mat_now[7] * corners[c, 1] + mat_now[8] * corners[c, 2]
        )
        for j in range(jp.shape[1]):
            rows[c, j] = -dt2 * (jp[2, j] + ry * jr[0, j] - rx * jr[1, j])
        lims[c] = pos_pred[2] + rz - rho * max(z_now, 0.0)


@njit(cache=True)
def ss_finish(
    K: np.ndarray, r0: np.ndarray, x: np.ndarray, G: np.ndarray, g: np.ndarray, qacc: np.ndarray
) -> bool:
    """``qacc = [r0 - K x; x]``; True if it satisfies ``G qacc <= g`` (to ``1e-6 (1 + |g|)``)."""
    nh = x.shape[0]
    for k in range(6):
        s = r0[k]
        for j in range(nh):
            s -= K[k, j] * x[j]
        qacc[k] = s
    for j in range(nh):
        qacc[6 + j] = x[j]
    for r in range(G.shape[0]):
        s = 0.0
        for j in range(G.shape[1]):
            s += G[r, j] * qacc[j]
        if s > g[r] + 1e-6 * (1.0 + abs(g[r])):
            return False
    return True


@njit(cache=True)
def rotation_error(Rt: np.ndarray, R9: np.ndarray, out: np.ndarray) -> None:
    """World-frame rotation vector taking ``R`` (row-major, 9 numbers) to ``Rt`` (3x3) into
    ``out``: the axis-angle of ``M = Rt R^T`` (as :func:`.ik.rotation_error`)."""
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = Rt[i, 0] * R9[3 * j] + Rt[i, 1] * R9[3 * j + 1] + Rt[i, 2] * R9[3 * j + 2]
    sx, sy, sz = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
    s = np.sqrt(sx * sx + sy * sy + sz * sz)
    cs = M[0, 0] + M[1, 1] + M[2, 2] - 1.0
    if s > 1e-6 or cs > 0.0:
        k = np.arctan2(s, cs) / s if s > 1e-12 else 0.5
        out[0], out[1], out[2] = sx * k, sy * k, sz * k
        return
    # Near a half turn: the axis is the longest column of M + I (M = 2 n n^T - I).
    best, nrm = 0, -1.0
    for j in range(3):
        c = (M[0, j] + (j == 0)) ** 2 + (M[1, j] + (j == 1)) ** 2 + (M[2, j] + (j == 2)) ** 2
        if c > nrm:
            best, nrm = j, c
    nrm = np.sqrt(nrm)
    n0 = (M[0, best] + (best == 0)) / nrm
    n1 = (M[1, best] + (best == 1)) / nrm
    n2 = (M[2, best] + (best == 2)) / nrm
    if n0 * sx + n1 * sy + n2 * sz < 0.0:
        n0, n1, n2 = -n0, -n1, -n2
    a = np.arctan2(s, cs)
    out[0], out[1], out[2] = n0 * a, n1 * a, n2 * a


@njit(cache=True)
def pose_rows_rhs(
    pos0: np.ndarray,
    xpos: np.ndarray,
    R0: np.ndarray,
    xmat: np.ndarray,
    scale: float,
    out: np.ndarray,
) -> None:
    """``out`` (6,) = ``[(pos0 - xpos), rotation_error(R0, xmat)] * scale``: the right-hand
    side of a sole's position-level contact rows (``scale = 1 / dt^2``)."""
    rotation_error(R0, xmat, out[3:])
    for i in range(3):
        out[i] = (pos0[i] - xpos[i]) * scale
        out[3 + i] *= scale


@njit(cache=True)
def ss_tasks(
    q: np.ndarray,
    v: np.ndarray,
    dt: float,
    sw_qadr: np.ndarray,
    sw_dofs: np.ndarray,
    sw_pos: np.ndarray,
    sw_lo: np.ndarray,
    sw_hi: np.ndarray,
    amax: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    p_next: np.ndarray,
    site_pos: np.ndarray,
    site_rot_target: np.ndarray,
    site_mat: np.ndarray,
    targets: np.ndarray,
    com: np.ndarray,
    vcom: np.ndarray,
    A3: np.ndarray,
    b3: np.ndarray,
    f_push: np.ndarray,
    mass: float,
    kc: float,
    pelvis_target: np.ndarray,
    pelvis_mat: np.ndarray,
    jdr: np.ndarray,
    kq: float,
    w0: float,
    upper: np.ndarray,
    upper_qadr: np.ndarray,
    qpos_ref: np.ndarray,
    T: np.ndarray,
    tt: np.ndarray,
    a_ref: np.ndarray,
) -> None:
    """The single-support frame's algebra around the MuJoCo queries (numpy form in
    :meth:`.single_support.SingleSupportController.step`): the own acceleration bounds ``amax``
    of the swing leg's and the arms' hinges (``sw_*``, ranges ``sw_lo, sw_hi``) into ``lo, hi``; the
    task right-hand sides ``tt`` (swing sole position and attitude at the predicted pose, CoM on
    the plan ``targets = [c, v, a]`` from the ground reaction, pelvis upright) and the CoM rows
    ``T[6:9]``; the posture reference ``a_ref``."""
    inv_dt2 = 1.0 / (dt * dt)
    for i in range(sw_pos.shape[0]):
        free = q[sw_qadr[i]] + v[sw_dofs[i]] * dt
        h = min(amax[i], (sw_hi[i] - free) * inv_dt2)
        lo[sw_pos[i]] = min(max(-amax[i], (sw_lo[i] - free) * inv_dt2), h)
        hi[sw_pos[i]] = h
    err = np.empty(3)
    for k in range(3):
        tt[k] = (p_next[k] - site_pos[k]) * inv_dt2
    rotation_error(site_rot_target, site_mat, err)
    for k in range(3):
        tt[3 + k] = err[k] * inv_dt2
    inv_m = 1.0 / mass
    dc = 2.0 * np.sqrt(kc)
    for k in range(3):
        for j in range(A3.shape[1]):
            T[6 + k, j] = A3[k, j] * inv_m
        c0 = (b3[k] + f_push[k]) * inv_m - (9.81 if k == 2 else 0.0)
        tt[6 + k] = (
            targets[2, k] + kc * (targets[0, k] - com[k]) + dc * (targets[1, k] - vcom[k]) - c0
        )
    rotation_error(pelvis_target, pelvis_mat, err)
    dq = 2.0 * np.sqrt(kq)
    for k in range(3):
        s = kq * err[k]
        for j in range(v.shape[0]):
            s -= (dq * T[9 + k, j] + jdr[k, j]) * v[j]
        tt[9 + k] = s
    for j in range(v.shape[0]):
        a_ref[j] = -2.0 * w0 * v[j]
    for i in range(upper.shape[0]):
        a_ref[upper[i]] += w0 * w0 * (qpos_ref[upper_qadr[i]] - q[upper_qadr[i]])


@njit(cache=True)
def braking_bounds(
    lo: np.ndarray,
    hi: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    amax: np.ndarray,
    dt: float,
    lo_out: np.ndarray,
    hi_out: np.ndarray,
) -> None:
    """:func:`.position_contact.braking_bounds` into ``lo_out``, ``hi_out`` (same arithmetic)."""
    for j in range(lo.shape[0]):
        ad = amax[j] * dt
        v_up = -ad + np.sqrt(ad * ad + 2.0 * amax[j] * max(q_hi[j] - q[j], 0.0))
        v_dn = ad - np.sqrt(ad * ad + 2.0 * amax[j] * max(q[j] - q_lo[j], 0.0))
        h = min(hi[j], max((v_up - v[j]) / dt, -amax[j]))
        lw = max(lo[j], min((v_dn - v[j]) / dt, amax[j]))
        hi_out[j] = h
        lo_out[j] = min(lw, h)


@njit(cache=True)
def speed_bounds(
    lo: np.ndarray, hi: np.ndarray, pos: np.ndarray, v: np.ndarray, vmax: float, dt: float
) -> None:
    """:func:`.position_contact.speed_bounds` (same arithmetic)."""
    for i in range(pos.shape[0]):
        j = pos[i]
        h = max(min(hi[j], (vmax - v[i]) / dt), lo[j])
        lo[j] = min(max(lo[j], (-vmax - v[i]) / dt), h)
        hi[j] = h


@njit(cache=True)
def contact_time(
    h: float,
    t: float,
    dt: float,
    t_base: float,
    z_path: np.ndarray,
    t_end: float,
    tol: float,
    t_mid: float,
    touchdown_h: float,
    t_contact: float,
    rho: float,
    h_hover: float,
) -> float:
    """``SingleSupportController._contact_time`` with the path heights ``z_path[k]`` at
    ``t_base + k dt`` (same stepping of the sole height, frame by frame)."""
    tk = t
    n = z_path.shape[0]
    while tk < t_end - 1e-9:
        if h <= tol and tk >= t_mid - 1e-9:
            return tk
        k = min(max(int(np.rint((tk + dt - t_base) / dt)), 0), n - 1)
        if h < touchdown_h and tk >= t_mid - 1e-9:
            if tk + dt >= t_contact - 1e-9:
                h = rho * h
            else:
                h = max(rho * h, h_hover)
        else:
            h = max(z_path[k], rho * h)
        tk += dt
    return t_end


@njit(cache=True)
def twist_frame(
    M: np.ndarray,
    bias: np.ndarray,
    qfrc_push: np.ndarray,
    root_pos: np.ndarray,
    root_mat: np.ndarray,
    A6: np.ndarray,
    b6: np.ndarray,
) -> None:
    """The six ground rows ``y = A6 a + b6``, ``y = [F, P_x, P_y, T_z]``: the wrench map's five
    (:func:`.kernels.ground_map`) and the moment about the world's vertical (as
    ``Dynamics.ground_twist_row``: ``L (M[:6] a + c[:6] - f_push[:6])``,
    ``L = [-o_y, o_x, 0, R[6:9]]``)."""
    ground_map(M, bias, qfrc_push, root_pos, root_mat, A6[:5], b6[:5])
    L = np.empty(6)
    L[0], L[1], L[2] = -root_pos[1], root_pos[0], 0.0
    L[3], L[4], L[5] = root_mat[6], root_mat[7], root_mat[8]
    s = 0.0
    for i in range(6):
        s += L[i] * (bias[i] - qfrc_push[i])
    b6[5] = s
    for j in range(M.shape[0]):
        s = 0.0
        for i in range(6):
            s += L[i] * M[i, j]
        A6[5, j] = s


@njit(cache=True)
def twist_check(
    P: np.ndarray,
    A6: np.ndarray,
    b6: np.ndarray,
    qacc: np.ndarray,
    active: np.ndarray,
    tol: float,
    keep: float,
) -> int:
    """How many rows ``P y <= 0`` outside ``active`` the solution ``qacc`` breaks by more than
    ``tol``; those become active. With none broken, ``active`` becomes the rows within ``keep``
    of binding (as ``lazy_twist.LazyTwistRows.accept``)."""
    y = np.empty(6)
    affine(A6, b6, qacc, y)
    R = P.shape[0]
    value = np.empty(R)
    broken = 0
    for k in range(R):
        s = 0.0
        for r in range(6):
            s += P[k, r] * y[r]
        value[k] = s
        if s > tol and not active[k]:
            broken += 1
    if broken:
        for k in range(R):
            if value[k] > tol:
                active[k] = True
        return broken
    for k in range(R):
        active[k] = value[k] > -keep
    return 0


@njit(cache=True)
def twist_rows_into(
    P: np.ndarray,
    active: np.ndarray,
    A6: np.ndarray,
    b6: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    start: int,
) -> int:
    """Write the ``active`` rows of ``P y <= 0`` as ``G a <= g`` from row ``start`` on; returns
    how many."""
    n = start
    for k in range(P.shape[0]):
        if active[k]:
            g[n] = project_row(P[k], 0.0, A6, b6, G[n])
            n += 1
    return n - start


@njit(cache=True)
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
    """:func:`.arm_clearance.capsule_gaps` (the same closest points of the capsules' axes, pair
    by pair)."""
    for i in range(pairs.shape[0]):
        a, b = pairs[i, 0], pairs[i, 1]
        d1 = np.empty(3)
        d2 = np.empty(3)
        p1 = np.empty(3)
        p2 = np.empty(3)
        for j in range(3):
            d1[j] = 2.0 * half[i, 0] * xmat[a, 3 * j + 2]
            d2[j] = 2.0 * half[i, 1] * xmat[b, 3 * j + 2]
            p1[j] = xpos[a, j] - 0.5 * d1[j]
            p2[j] = xpos[b, j] - 0.5 * d2[j]
        aa = ee = ff = cc = bb = 0.0
        for j in range(3):
            r = p1[j] - p2[j]
            aa += d1[j] * d1[j]
            ee += d2[j] * d2[j]
            ff += d2[j] * r
            cc += d1[j] * r
            bb += d1[j] * d2[j]
        den = aa * ee - bb * bb
        s = min(max((bb * ff - cc * ee) / max(den, 1e-12), 0.0), 1.0) if den > 1e-12 else 0.0
        t = (bb * s + ff) / ee
        if t < 0.0:
            s = min(max(-cc / aa, 0.0), 1.0)
        elif t > 1.0:
            s = min(max((bb - cc) / aa, 0.0), 1.0)
        t = min(max(t, 0.0), 1.0)
        diff = np.empty(3)
        for j in range(3):
            diff[j] = (p1[j] + d1[j] * s) - (p2[j] + d2[j] * t)
        axis = math.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])
        inv = 1.0 / max(axis, 1e-12)
        ba, bb_ = body[i, 0], body[i, 1]
        rate = 0.0
        for j in range(3):
            n = diff[j] * inv
            pa = p1[j] + d1[j] * s - radius[i, 0] * n
            pb = p2[j] + d2[j] * t + radius[i, 1] * n
            out[i, 1 + j], out[i, 4 + j], out[i, 7 + j] = pa, pb, n
        for j in range(3):  # v = lin + w x (p - origin), for each point
            k, l_ = (j + 1) % 3, (j + 2) % 3
            va = (
                cvel[ba, 3 + j]
                + cvel[ba, k] * (out[i, 1 + l_] - origin[l_])
                - cvel[ba, l_] * (out[i, 1 + k] - origin[k])
            )
            vb = (
                cvel[bb_, 3 + j]
                + cvel[bb_, k] * (out[i, 4 + l_] - origin[l_])
                - cvel[bb_, l_] * (out[i, 4 + k] - origin[k])
            )
            rate += out[i, 7 + j] * (va - vb)
        out[i, 0] = axis - radius[i, 0] - radius[i, 1]
        out[i, 10] = rate


@njit(cache=True)
def clearance_row(
    ja: np.ndarray,
    jb: np.ndarray,
    nrm: np.ndarray,
    room: float,
    step: float,
    amax: float,
    hardest: float,
    dt: float,
    open_tau: float,
    row: np.ndarray,
) -> float:
    """:meth:`.arm_clearance.ArmClearance.rows` for one pair (same arithmetic): fills ``row``
    with ``G`` and returns ``g``."""
    for c in range(row.shape[0]):
        row[c] = -(
            nrm[0] * (ja[0, c] - jb[0, c])
            + nrm[1] * (ja[1, c] - jb[1, c])
            + nrm[2] * (ja[2, c] - jb[2, c])
        )
    ad = amax * dt
    v_up = -ad + math.sqrt(ad * ad + 2.0 * amax * room) if room >= 0.0 else room / open_tau
    return max((step + dt * v_up) / (dt * dt), -hardest)


@njit(cache=True)
def near_pairs(
    gaps: np.ndarray, min_gap: float, amax: float, dt: float, reach: float, idx: np.ndarray
) -> int:
    """:meth:`.arm_clearance.ArmClearance.rows`' choice of pairs (same test): their indices in
    ``idx[:n]``, returns ``n``."""
    n = 0
    for i in range(gaps.shape[0]):
        closing = max(-gaps[i, 10], 0.0)
        if gaps[i, 0] - min_gap <= closing * closing / (2.0 * amax) + 2.0 * dt * closing + reach:
            idx[n] = i
            n += 1
    return n
