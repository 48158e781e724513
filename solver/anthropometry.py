"""Segment inertial parameters from de Leva (1996), kept as data in ``rigs/de_leva_1996.json``.

A segment is described by two landmarks (``from`` and ``to`` in the table's sense). Its mass is a
fraction of the total mass; its centre of mass lies on the line between the landmarks at a fraction
of the segment length from the ``from`` landmark; its principal moments of inertia follow from the
radii of gyration (fractions of segment length) about the sagittal (anteroposterior), transverse
(mediolateral) and longitudinal axes through the CoM.
"""

from dataclasses import dataclass
from functools import cache

import numpy as np

from .data import load_json
from .errors import InvalidInputError


@dataclass(frozen=True)
class SegmentInertia:
    """Inertial parameters of one segment in the world frame of the rest pose.

    Attributes:
        mass: Segment mass (kg).
        com_world: Segment centre of mass (m), world frame.
        inertia_world: 3x3 inertia tensor about the CoM (kg m^2), world axes.
    """

    mass: float
    com_world: np.ndarray
    inertia_world: np.ndarray


@cache
def _table() -> dict:
    return load_json("de_leva_1996.json")["segments"]


def segment_names() -> tuple[str, ...]:
    return tuple(_table())


def segment_inertia(
    segment: str, from_world: np.ndarray, to_world: np.ndarray, total_mass: float, sex: str = "male"
) -> SegmentInertia:
    """Inertial parameters of ``segment`` spanning ``from_world`` -> ``to_world``.

    Args:
        segment: Key of the de Leva table (``"thigh"``, ``"upper_trunk"``, ...).
        from_world: The table's ``from`` landmark (m), world frame.
        to_world: The table's ``to`` landmark (m), world frame.
        total_mass: Whole-body mass (kg).
        sex: ``"male"`` or ``"female"`` column of the table.
    """
    table = _table()
    if segment not in table:
        raise InvalidInputError(f"unknown anthropometric segment {segment!r}")
    if sex not in ("male", "female"):
        raise InvalidInputError(f"sex must be 'male' or 'female', got {sex!r}")
    row = table[segment][sex]
    a = np.asarray(from_world, float)
    b = np.asarray(to_world, float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    if not length > 1e-4:
        raise InvalidInputError(f"segment {segment!r} has zero length")
    long_axis = axis / length
    # Sagittal (anteroposterior) axis: world +X made orthogonal to the long axis; for a segment
    # along X (the foot) the vertical takes its place.
    ref = np.array([1.0, 0.0, 0.0]) if abs(long_axis[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    sag = ref - ref.dot(long_axis) * long_axis
    sag /= np.linalg.norm(sag)
    trans = np.cross(long_axis, sag)
    mass = row["mass_fraction"] * total_mass
    moments = mass * (length * np.array([row["r_sag"], row["r_trans"], row["r_long"]])) ** 2
    frame = np.column_stack([sag, trans, long_axis])
    inertia = frame @ np.diag(moments) @ frame.T
    return SegmentInertia(mass, a + row["com_fraction"] * axis, inertia)
