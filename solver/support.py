"""The support polygon: convex hull of the planted soles' corners on the ground plane."""

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from .character import Character


@dataclass(frozen=True)
class SupportPolygon:
    """A convex polygon on z = 0 as half-planes ``normals @ p <= offsets``.

    Attributes:
        vertices: (K, 2) corners (m, world x y), counter-clockwise.
        normals: (K, 2) outward unit normals of the edges.
        offsets: (K,) edge offsets (m).
    """

    vertices: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        # Edges as Python floats: a handful of scalar operations beats numpy's per-call cost
        # for the per-frame distance queries.
        edges = tuple(zip(*self.normals.T.tolist(), self.offsets.tolist(), strict=True))
        object.__setattr__(self, "_edges", edges)

    @classmethod
    def from_points(cls, points_xy: np.ndarray) -> "SupportPolygon":
        hull = ConvexHull(points_xy)
        eq = hull.equations  # n . x + c <= 0 inside
        return cls(points_xy[hull.vertices], eq[:, :2].copy(), -eq[:, 2].copy())

    def signed_distance(self, p_xy: np.ndarray) -> float:
        """Distance (m) from ``p_xy`` to the boundary: positive inside, negative outside.

        Outside, this is the largest edge violation, a lower bound on the true (Euclidean) distance
        that equals it wherever the nearest boundary point is on an edge rather than a corner.
        """
        x, y = float(p_xy[0]), float(p_xy[1])
        best = math.inf
        for nx, ny, h in self._edges:  # a loop: cheaper than min() over a generator
            d = h - nx * x - ny * y
            if d < best:
                best = d
        return best

    def nearest_inside(self, p_xy: np.ndarray, margin: float = 0.0) -> tuple[float, float]:
        """The point (m) of the polygon shrunk by ``margin`` (m) nearest to ``p_xy``: the point
        itself when inside, else its Euclidean projection (onto an edge, or a corner)."""
        x, y = float(p_xy[0]), float(p_xy[1])
        edges = [(nx, ny, h - margin) for nx, ny, h in self._edges]

        def inside(px: float, py: float) -> bool:
            return all(h - nx * px - ny * py >= -1e-12 for nx, ny, h in edges)

        if inside(x, y):
            return x, y
        # Onto a violated edge's line (unit normals): where that lands inside, it is nearest.
        for nx, ny, h in edges:
            e = nx * x + ny * y - h
            if e > 0.0 and inside(x - e * nx, y - e * ny):
                return x - e * nx, y - e * ny
        best, out = math.inf, (x, y)
        for i, (ax, ay, ha) in enumerate(edges):  # else the nearest corner
            for bx, by, hb in edges[i + 1 :]:
                det = ax * by - ay * bx
                if abs(det) < 1e-12:
                    continue
                px, py = (ha * by - hb * ay) / det, (ax * hb - bx * ha) / det
                dist = math.hypot(px - x, py - y)
                if dist < best and inside(px, py):
                    best, out = dist, (px, py)
        return out

    def outside_distance(self, p_xy: np.ndarray) -> float:
        """Euclidean distance (m) from ``p_xy`` to the polygon; 0 inside."""
        p = np.asarray(p_xy, float)[:2]
        if self.signed_distance(p) >= 0.0:
            return 0.0
        v = self.vertices
        best = np.inf
        for a, b in zip(v, np.roll(v, -1, axis=0), strict=True):
            ab = b - a
            t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
            best = min(best, float(np.linalg.norm(a + t * ab - p)))
        return best


def sole_corners_world(
    character: Character, data: mujoco.MjData, side: str, front_fraction: float = 1.0
) -> np.ndarray:
    """(4, 3) world positions of a foot's sole corners for the state held in ``data``.

    ``front_fraction`` < 1 moves the front corners back toward the heel, to that fraction of the
    sole length: the functional support of a foot ends near the ball, since toes bend.
    """
    foot = character.feet[side]
    c = foot.corners_body.copy()  # heel-right, toe-right, toe-left, heel-left
    if front_fraction != 1.0:
        c[[1, 2], 0] = c[[0, 3], 0] + front_fraction * (c[[1, 2], 0] - c[[0, 3], 0])
    R = data.xmat[foot.body].reshape(3, 3)
    return data.xpos[foot.body] + c @ R.T


def support_polygon(
    character: Character,
    data: mujoco.MjData,
    planted: tuple[bool, bool],
    front_fraction: float = 1.0,
) -> SupportPolygon:
    """Support polygon of the planted feet (``planted`` = (left, right))."""
    pts = [
        sole_corners_world(character, data, s, front_fraction)[:, :2]
        for s, on in zip("lr", planted, strict=True)
        if on
    ]
    return SupportPolygon.from_points(np.vstack(pts))
