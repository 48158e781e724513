"""The sole's contact wrench cone: its faces against Caron et al.'s closed form and against
forces at the corners, and the LP twist check against a case solved by hand."""

import numpy as np
import pytest

from solver.wrench_cone import (
    cone_facets,
    friction_polygon,
    moment_map,
    shrink_rectangle,
    twist_excess,
    twist_rows,
)

X, Y, MU = 0.11, 0.04, 0.8


def _caron_rows(X: float, Y: float, mu: float) -> np.ndarray:
    """Caron, Pham and Nakamura (2015), eq. for a rectangle with pyramids |f_x|, |f_y| <= mu f_z,
    written out independently of the hull: friction, CoP, then the eight twist rows."""
    rows = []
    for s in (-1.0, 1.0):
        rows += [(s, 0, -mu, 0, 0, 0), (0, s, -mu, 0, 0, 0)]
        rows += [(0, 0, -Y, s, 0, 0), (0, 0, -X, 0, s, 0)]
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            # tau_z <= mu (X + Y) f_z - |Y f_x + mu tau_x| - |X f_y + mu tau_y|
            rows.append((sx * Y, sy * X, -mu * (X + Y), sx * mu, sy * mu, 1.0))
            # tau_z >= -mu (X + Y) f_z + |Y f_x - mu tau_x| + |X f_y - mu tau_y|
            rows.append((sx * Y, sy * X, -mu * (X + Y), -sx * mu, -sy * mu, -1.0))
    U = np.array(rows, float)
    return U / np.linalg.norm(U, axis=1, keepdims=True)


def _sorted_rows(U: np.ndarray) -> np.ndarray:
    return U[np.lexsort(np.round(U, 9).T[::-1])]


RECT = np.array([[-X, -Y], [X, -Y], [X, Y], [-X, Y]])


def _sole(yaw: float, centre: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return centre + RECT @ np.array([[c, s], [-s, c]])


def test_pyramid_cone_is_caron_closed_form():
    pyramid = MU * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    U = cone_facets(RECT, pyramid)
    assert U.shape == (16, 6)
    np.testing.assert_allclose(_sorted_rows(U), _sorted_rows(_caron_rows(X, Y, MU)), atol=1e-9)


def _corner_wrench(rng, corners: np.ndarray) -> np.ndarray:
    """World ground rows y = [F, P_x, P_y, T_z] of random forces in the octagonal friction
    cones (world axes) at ``corners``."""
    poly = friction_polygon(MU)
    F, tau = np.zeros(3), np.zeros(3)
    for cx, cy in corners:
        w = rng.dirichlet(np.ones(len(poly)))  # a point of the polygon
        f = np.array([*(w @ poly), 1.0]) * rng.uniform(0, 100)
        F += f
        tau += np.cross(np.array([cx, cy, 0.0]), f)
    return np.array([F[0], F[1], F[2], -tau[1], tau[0], tau[2]])  # P_x = -tau_y, P_y = tau_x


@pytest.mark.parametrize("yaw", [0.0, 0.4, -2.0])
def test_twist_rows_hold_for_corner_forces_and_are_tight(yaw):
    rng = np.random.default_rng(7)
    corners = _sole(yaw, np.array([0.3, -0.2]))
    P = twist_rows(corners, MU)
    if yaw == 0.0:
        assert len(P) == 68  # 80 faces of the octagonal cone, less 8 friction and 4 CoP ones
    worst = max(float((P @ _corner_wrench(rng, corners)).max()) for _ in range(300))
    assert worst <= 1e-9
    # One corner at a friction polygon's vertex, the others unloaded: on the cone's boundary.
    f = np.array([*friction_polygon(MU)[2], 1.0]) * 300.0
    tau = np.cross(np.array([*corners[2], 0.0]), f)
    y = np.array([*f, -tau[1], tau[0], tau[2]])
    assert abs(float((P @ y).max())) < 1e-9
    # And twisting that wrench further leaves the cone.
    y[5] += 5.0
    assert float((P @ y).max()) > 0.1


def test_two_soles_hold_more_twist_than_one():
    """Two soles 0.3 m apart resist by opposite shear a twist that one sole cannot hold."""
    left, right = _sole(0.0, np.array([0.0, 0.15])), _sole(0.0, np.array([0.0, -0.15]))
    F = np.array([0.0, 0.0, 700.0])
    y = np.array([*F, 0.0, 0.0, 0.12 * MU * F[2]])  # CoP at the origin, twist 67 N m
    assert float((twist_rows(np.vstack([left, right]), MU) @ y).max()) < 0.0
    one = _sole(0.0, np.zeros(2))
    assert float((twist_rows(one, MU) @ y).max()) > 0.0
    rng = np.random.default_rng(11)
    both = np.vstack([left, right])
    P = twist_rows(both, MU)
    assert max(float((P @ _corner_wrench(rng, both)).max()) for _ in range(300)) <= 1e-9


# Two soles as a prototype controller left them in double support (forward 350 N x 0.1 s): their
# edges 0.4 um out of line, on which Qhull's merging fails ("wide merge").
NEARLY_ALIGNED = np.array([
    [0.454894024119283, 0.1529269845981378], [0.6788940241009189, 0.15292737811343007],
    [0.6788938835572904, 0.2329273781130895], [0.45489388357565447, 0.23292698459779723],
    [-0.10674466516056473, -0.12500059934558713], [0.11725533483929575, -0.12500034984139557],
    [0.1172552457306578, -0.04500034984145445], [-0.10674475426920267, -0.04500059934564603],
])  # fmt: skip


def test_twist_rows_of_nearly_aligned_soles():
    """Qhull fails on these corners as they are; the rows come from the corners on a 1 um grid,
    so corner forces satisfy them to within the twist that 1 um of lever gives."""
    from scipy.spatial import ConvexHull, QhullError

    from solver.wrench_cone import _ray_points

    rel = NEARLY_ALIGNED - NEARLY_ALIGNED.mean(axis=0)
    shear = tuple(map(tuple, friction_polygon(MU)))
    with pytest.raises(QhullError):
        ConvexHull(_ray_points(tuple(map(tuple, rel)), shear))
    P = twist_rows(NEARLY_ALIGNED, MU)
    assert 0 < len(P) < 400
    rng = np.random.default_rng(5)
    for _ in range(300):
        y = _corner_wrench(rng, NEARLY_ALIGNED)
        # |row| = 1 and the row's twist entry <= 1: a corner 0.7 um off moves P y by at most
        # that lever times the shear (<= mu F_z).
        assert float((P @ y).max()) <= 0.7e-6 * MU * y[2] * 2
    # The cone is not loosened: a twist beyond what the corners give is still cut off.
    F = np.array([0.0, 0.0, 700.0])
    c = NEARLY_ALIGNED.mean(axis=0)
    y = np.array([*F, c[0] * F[2], c[1] * F[2], 0.0])
    assert float((P @ y).max()) <= 1e-9
    y[5] = MU * F[2] * 2.0  # a 2 m lever of full friction: far beyond both soles
    assert float((P @ y).max()) > 0.1


def test_moment_map_moves_the_moment_to_a_point():
    centre = np.array([0.5, 0.25])
    rng = np.random.default_rng(3)
    F = rng.normal(size=3)
    tau0 = rng.normal(size=3)  # about the world origin
    y = np.array([*F, -tau0[1], tau0[0], tau0[2]])
    tau_c = tau0 - np.cross(np.array([*centre, 0.0]), F)
    np.testing.assert_allclose(moment_map(centre) @ y, np.concatenate([F, tau_c]), atol=1e-12)


def test_shrink_rectangle_moves_each_side_in():
    corners = _sole(0.9, np.array([1.0, 2.0]))
    small = shrink_rectangle(corners, 0.01)
    sides = np.linalg.norm(np.roll(small, -1, axis=0) - small, axis=1)
    np.testing.assert_allclose(sides, [2 * X - 0.02, 2 * Y - 0.02, 2 * X - 0.02, 2 * Y - 0.02])
    np.testing.assert_allclose(small.mean(axis=0), corners.mean(axis=0), atol=1e-12)


def test_twist_excess_against_a_case_by_hand():
    """A centred vertical load F_z and a pure twist tau: Coulomb cones at the four corners, each at
    distance |r| from the centre, hold at most mu F_z |r| (each corner shears tangentially)."""
    corners = np.array([[sx * X, sy * Y, 0.0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    corners[:, :2] += (1.0, -0.5)  # anywhere in the world
    centre = np.array([1.0, -0.5, 0.0])
    fz, arm = 600.0, np.hypot(X, Y)
    F = np.array([0.0, 0.0, fz])
    for tau_z, expect in ((0.5 * MU * fz * arm, 0.0), (1.5 * MU * fz * arm, 0.5 * MU * fz * arm)):
        torque = np.cross(centre, F) + np.array([0.0, 0.0, tau_z])
        excess = twist_excess(F, torque, corners, MU)
        # The 32-sided cone is inscribed: it holds up to cos(pi / 32) less.
        assert expect <= excess <= expect + (1 - np.cos(np.pi / 32)) * MU * fz * arm + 1e-6
    # A realisable wrench from random corner forces: no excess.
    rng = np.random.default_rng(5)
    y = _corner_wrench(rng, corners[:, :2])
    torque = np.array([y[4], -y[3], y[5]])
    assert twist_excess(y[:3], torque, corners, MU) < 1e-6
    # A CoP outside the sole: not this check's business.
    torque = np.cross(centre + np.array([0.5, 0.0, 0.0]), F)
    assert np.isnan(twist_excess(F, torque, corners, MU))
