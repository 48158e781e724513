"""Compiled assembly of the single-support QP of :mod:`.stepping` (numba, optional).

One stance sole's six contact rows fix the free root's accelerations given the hinges'
(:func:`.stepping._root_solve`), so the QP's variables are the hinge accelerations. Forming its
Hessian, linear term and ground rows from the task rows is a few dozen products of arrays of 3 to
35 numbers, where numpy's per-call cost dominates; :func:`ss_qp_terms` does it in one compiled
call. It computes exactly what the numpy path of :func:`.stepping._task_qp` computes (a test holds
them equal); without numba (Blender's bundled Python) the numpy path runs.
"""

import numpy as np

try:
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised inside Blender
    AVAILABLE = False

    def njit(*_args, **_kwargs):  # type: ignore[no-redef]
        return lambda f: f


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
    nt = T.shape[0]
    TN = np.empty((nt, nh))
    e = np.empty(nt)  # W (T_r r0 - tt)
    for t in range(nt):
        s = 0.0
        for k in range(6):
            s += T[t, k] * r0[k]
        e[t] = wt[t] * (s - tt[t])
        for j in range(nh):
            s = T[t, 6 + j]
            for k in range(6):
                s -= T[t, k] * K[k, j]
            TN[t, j] = s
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
        for j in range(i, nh):
            s = 0.0
            for t in range(nt):
                s += TN[t, i] * wt[t] * TN[t, j]
            for k in range(6):
                s += K[k, i] * w_post[k] * K[k, j]
            if i == j:
                s += w_post[6 + i] + 1e-9
            Hn[i, j] = s
            Hn[j, i] = s
    for r in range(G.shape[0]):
        s = g[r]
        for k in range(6):
            s -= G[r, k] * r0[k]
        gn[r] = s
        for j in range(nh):
            s = G[r, 6 + j]
            for k in range(6):
                s -= G[r, k] * K[k, j]
            GN[r, j] = s
    return True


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
