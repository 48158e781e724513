"""The contact wrench cone of a flat rectangular sole, and the rows bounding the sole's twist.

A sole on the ground can push, shear and tilt (the CoP inside the sole), and it can also resist a
*twist*: a moment about the vertical, made by shear in opposite directions at its two ends. The
balance QPs' ZMP and friction rows bound the first three; a twist needs rows of its own, and they
couple it to the rest: a sole already shearing at its friction limit, or tilted onto an edge,
has less twist left.

The wrenches a flat sole can exert are those of forces at its four corners, each inside its
friction cone (a point force's moment is linear in the point, so the corners span the sole;
Caron, Pham and Nakamura 2015, "Stability of surface contacts for humanoid robots: closed-form
formulae of the contact wrench cone for rectangular support areas"). With the QPs' friction
polygon (:func:`friction_polygon`) at each corner that cone is polyhedral: :func:`cone_facets`
finds its faces from its 4 x k edge rays (scipy's Qhull). With an axis-aligned friction pyramid
they are Caron et al.'s sixteen closed-form rows, which the tests check.

:func:`twist_rows` writes the faces that involve the twist on the world ground rows
``y = [F_x, F_y, F_z, P_x, P_y, T_z]`` (``P = p F_z`` the scaled ZMP, ``T_z`` the ground's moment
about the vertical through the world origin; N, N m), for a sole lying flat with any heading.
:func:`twist_excess` checks a wrench against the Coulomb (circular) cones instead, by linear
programming: a check that shares nothing with the rows it checks.
"""

from functools import lru_cache

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError


def friction_polygon(mu: float, sides: int = 8) -> np.ndarray:
    """(sides, 2) vertices ``f_t / f_z`` of the friction polygon inscribed in the Coulomb circle
    of radius ``mu``, with edge normals at angles ``2 pi k / sides`` (the QPs' friction rows
    ``d . f_t <= mu cos(pi / sides) f_z``)."""
    ang = np.pi / sides + 2.0 * np.pi * np.arange(sides) / sides
    return mu * np.column_stack([np.cos(ang), np.sin(ang)])


def _ray_points(corners: tuple, shear: tuple) -> np.ndarray:
    """(n k, 5) the cone's edge rays ``(f_x, f_y, tau)`` at ``f_z = 1``."""
    pts = []
    for cx, cy in corners:
        r = np.array([cx, cy, 0.0])
        for fx, fy in shear:
            tau = np.cross(r, np.array([fx, fy, 1.0]))
            pts.append((fx, fy, tau[0], tau[1], tau[2]))
    return np.array(pts)


def _hull_equations(corners: tuple, shear: tuple) -> np.ndarray:
    """Qhull's facets ``n . p + c <= 0`` of the rays' points (:func:`_ray_points`).

    Two soles whose edges are nearly but not exactly in line (0.4 um apart at a heading of 1e-6
    rad, as a landed foot can be) make Qhull fail to merge the near-coplanar facets ("wide
    merge"); exactly in line, or clearly apart, it succeeds. Then the corners are put on a 1 um
    grid (and, should that split a pair, on the grid offset by half a cell), which lines them
    up: the cone moves by at most ``mu F_z 0.7e-6`` m of twist, well below what the validity
    check resolves. Joggled input (``QJ``, rows valid to ~1e-10 but about three times as many)
    is the last resort."""
    pts = _ray_points(corners, shear)
    try:
        return ConvexHull(pts).equations
    except QhullError:
        pass
    for offset in (0.0, 5e-7):
        snapped = tuple((round(x + offset, 6) - offset, round(y + offset, 6) - offset)
                        for x, y in corners)  # fmt: skip
        try:
            return ConvexHull(_ray_points(snapped, shear)).equations
        except QhullError:
            continue
    return ConvexHull(pts, qhull_options="QJ").equations


@lru_cache(maxsize=64)
def _facets(corners: tuple, shear: tuple) -> np.ndarray:
    eq = _hull_equations(corners, shear)  # n . p + c <= 0 inside, p at f_z = 1
    rows = np.column_stack([eq[:, 0], eq[:, 1], eq[:, 5], eq[:, 2], eq[:, 3], eq[:, 4]])
    rows /= np.linalg.norm(rows, axis=1, keepdims=True)
    # Qhull splits each face into simplices: one row per face.
    _, keep = np.unique(np.round(rows, 9), axis=0, return_index=True)
    rows = rows[np.sort(keep)]
    rows.setflags(write=False)
    return rows


def cone_facets(corners_xy: np.ndarray, shear_vertices: np.ndarray) -> np.ndarray:
    """(R, 6) unit rows ``U w <= 0``: the cone of the wrenches ``w = (f, tau)`` (N, N m; the
    moment about the origin of ``corners_xy``) that forces at the contact points ``corners_xy``
    ((n, 2) m, on the ground plane) can exert, each inside the friction polygon
    ``shear_vertices`` ((k, 2), ``f_t / f_z``, same axes). Cached by its arguments."""
    corners = tuple((float(x), float(y)) for x, y in np.asarray(corners_xy, float))
    shear = tuple((float(x), float(y)) for x, y in np.asarray(shear_vertices, float))
    return _facets(corners, shear)


def moment_map(ref_xy: np.ndarray) -> np.ndarray:
    """(6, 6) ``W`` with ``(f, tau_ref) = W y``: the ground wrench with its moment about the
    point ``ref_xy`` (m) of the ground, from the world ground rows
    ``y = [F_x, F_y, F_z, P_x, P_y, T_z]`` (the moment about the origin is ``(P_y, -P_x, T_z)``
    on the ground plane, and ``tau_ref = tau_0 - ref x F``)."""
    cx, cy = float(ref_xy[0]), float(ref_xy[1])
    W = np.zeros((6, 6))
    W[:3, :3] = np.eye(3)
    W[3] = (0.0, 0.0, -cy, 0.0, 1.0, 0.0)
    W[4] = (0.0, 0.0, cx, -1.0, 0.0, 0.0)
    W[5] = (cy, -cx, 0.0, 0.0, 0.0, 1.0)
    return W


def shrink_rectangle(corners_xy: np.ndarray, margin: float) -> np.ndarray:
    """(4, 2) the corners of a rectangle (in order around it, m) moved ``margin`` (m) inward
    along both of its sides."""
    c = np.asarray(corners_xy, float)
    d = c - c.mean(axis=0)
    e1 = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
    e2 = np.array([-e1[1], e1[0]])
    return c - margin * (np.sign(d @ e1)[:, None] * e1 + np.sign(d @ e2)[:, None] * e2)


def twist_rows(corners_xy: np.ndarray, mu: float) -> np.ndarray:
    """(R, 6) rows ``P y <= 0`` on the world ground rows ``y = [F, P_x, P_y, T_z]``: the faces
    that involve the twist of the wrench cone of flat soles with these corners ((n, 2) m, world;
    one sole's four or two soles' eight), with the QPs' octagonal friction polygon of ``mu``
    (world axes, :func:`friction_polygon`) at each. The other faces are the QPs' friction and
    CoP rows: on the ground plane a force's horizontal moment depends on its normal part and its
    point alone, so nothing but the twist couples shear and CoP."""
    corners = np.asarray(corners_xy, float)
    ref = corners.mean(axis=0)  # moments about the middle keep the hull well conditioned
    U = cone_facets(corners - ref, friction_polygon(mu))
    U = U[np.abs(U[:, 5]) > 1e-9]
    return U @ moment_map(ref)


def twist_excess(
    force: np.ndarray, torque_origin: np.ndarray, corners: np.ndarray, mu: float, sides: int = 32
) -> float:
    """How far (N m) the ground's twist lies outside what the soles with ``corners`` can exert.

    Args:
        force: (3,) total ground reaction (N, world).
        torque_origin: (3,) its moment about the world origin (N m).
        corners: (n, 3) the planted soles' corners (m, world, on the ground); the cone of a flat
            sole is that of its corners, since a point force's moment is linear in the point.
        mu: Coulomb friction coefficient; each corner's cone is the inscribed ``sides``-gon.
        sides: Sides of the polygonal cone (32: within 0.5 % of the circular one).

    Returns:
        0 when corner forces in their cones produce the wrench exactly; else the smallest
        extra moment about the vertical (N m) they would need. NaN when no corner forces give
        even the force and the horizontal moment (a CoP outside, or shear beyond friction: the
        other checks' business).
    """
    n = len(corners)
    r = np.asarray(corners, float)
    # Variables: n corner forces (3 each), then the missing twist s+ and s- (>= 0).
    nx = 3 * n + 2
    A_eq = np.zeros((6, nx))
    for i in range(n):
        A_eq[0:3, 3 * i : 3 * i + 3] = np.eye(3)
        x, y, z = r[i]
        # (r x f) = (y f_z - z f_y, z f_x - x f_z, x f_y - y f_x)
        A_eq[3, 3 * i : 3 * i + 3] = (0.0, -z, y)
        A_eq[4, 3 * i : 3 * i + 3] = (z, 0.0, -x)
        A_eq[5, 3 * i : 3 * i + 3] = (-y, x, 0.0)
    A_eq[5, -2:] = (1.0, -1.0)
    b_eq = np.concatenate([force, torque_origin])
    ang = 2.0 * np.pi * (np.arange(sides) + 0.5) / sides
    cone = np.column_stack([np.cos(ang), np.sin(ang), np.full(sides, -mu * np.cos(np.pi / sides))])
    A_ub = np.zeros((n * sides, nx))
    for i in range(n):
        A_ub[i * sides : (i + 1) * sides, 3 * i : 3 * i + 3] = cone
    bounds = [(None, None), (None, None), (0.0, None)] * n + [(0.0, None)] * 2
    cost = np.zeros(nx)
    cost[-2:] = 1.0
    res = linprog(cost, A_ub=A_ub, b_ub=np.zeros(len(A_ub)), A_eq=A_eq, b_eq=b_eq,
                  bounds=bounds, method="highs")  # fmt: skip
    return float(res.fun) if res.status == 0 else float("nan")
