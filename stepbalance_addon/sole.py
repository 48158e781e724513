"""A foot's sole measured from its skin (pure: no bpy).

Bones say where the ankle is, but a rig's heel bone is often a roll pivot rather than the back
of the heel (Blender's human metarig: ``heel.02`` 3.0 cm behind the ankle), and some rigs have
none (the heel is then extrapolated from the toe). The heel's lever is what a backward push is
caught with, so where a mesh is skinned to the foot its sole is measured from the vertices
instead: the lowest band of the foot's vertices, its rearmost and foremost points and its
width. Solver frame: x forward, y left, z up (m).
"""

import numpy as np

#: Vertices within this height (m) of the foot's lowest one make up its sole.
SOLE_BAND_M = 0.02
#: Fewer sole vertices than this, and the bones' measure stands.
MIN_SOLE_POINTS = 8
#: Sole widths (m) accepted as a foot's.
WIDTH_RANGE_M = (0.04, 0.20)


def measure_sole(points: np.ndarray, ankle: np.ndarray) -> tuple[float, float, float, float] | None:
    """``(heel_x, toe_x, mid_y, width)`` (m, solver frame) of the sole of the foot whose skin
    vertices are ``points`` ((N, 3), solver frame) and whose ankle is ``ankle`` (3,): the
    vertices within ``SOLE_BAND_M`` of the lowest, their rearmost and foremost x, the middle
    and the extent of their y.
    None when there are fewer than ``MIN_SOLE_POINTS``, when the sole does not reach from
    behind the ankle to in front of it, or when its width is outside ``WIDTH_RANGE_M``."""
    p = np.asarray(points, float).reshape(-1, 3)
    if len(p) < MIN_SOLE_POINTS:
        return None
    sole = p[p[:, 2] <= p[:, 2].min() + SOLE_BAND_M]
    if len(sole) < MIN_SOLE_POINTS:
        return None
    heel, toe = float(sole[:, 0].min()), float(sole[:, 0].max())
    lo, hi = float(sole[:, 1].min()), float(sole[:, 1].max())
    width = hi - lo
    if not (heel < ankle[0] < toe) or not (WIDTH_RANGE_M[0] <= width <= WIDTH_RANGE_M[1]):
        return None
    return heel, toe, 0.5 * (lo + hi), width
