"""The skeleton description the character builder takes: named landmarks of a standing rest pose.

Landmarks are joint centres (and segment end points) in metres in the solver's world frame:
Z up, ground z = 0, the character facing +X with its left toward +Y. The default character lives
in ``rigs/default_character.json``; the Blender add-on measures the same landmarks from an
armature's rest pose, so nothing here assumes the default's proportions.
"""

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .data import load_json
from .errors import InvalidInputError

SIDES = ("l", "r")

#: Landmarks every skeleton must provide (``_l``/``_r`` for both sides).
AXIAL_LANDMARKS = ("pelvis", "lumbar", "thorax", "neck", "head_top")
LIMB_LANDMARKS = (
    "shoulder",
    "elbow",
    "wrist",
    "hand_end",
    "hip",
    "knee",
    "ankle",
    "heel",
    "toe",
)
REQUIRED_LANDMARKS = AXIAL_LANDMARKS + tuple(f"{n}_{s}" for n in LIMB_LANDMARKS for s in SIDES)


@dataclass(frozen=True)
class Skeleton:
    """A humanoid described by its rest-pose landmarks.

    Attributes:
        landmarks: Name -> position (m, world frame) for every name in ``REQUIRED_LANDMARKS``.
            ``pelvis`` is the root (the mid-point of the hip joints), ``heel``/``toe`` are the
            back and front of the sole on the foot's midline.
        mass_kg: Total body mass (kg).
        foot_width_m: Width of the box sole (m).
        sex: Column of the anthropometric table to use.
        name: Free text, for messages.
    """

    landmarks: dict[str, np.ndarray]
    mass_kg: float
    foot_width_m: float
    sex: Literal["male", "female"] = "male"
    name: str = "character"
    notes: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [n for n in REQUIRED_LANDMARKS if n not in self.landmarks]
        if missing:
            raise InvalidInputError(
                f"skeleton {self.name!r} lacks landmark(s): {', '.join(missing)}"
            )
        lm = {}
        for n in REQUIRED_LANDMARKS:
            p = np.asarray(self.landmarks[n], dtype=float)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise InvalidInputError(f"landmark {n!r} must be 3 finite numbers, got {p!r}")
            lm[n] = p
        object.__setattr__(self, "landmarks", lm)
        if not (np.isfinite(self.mass_kg) and 1.0 <= self.mass_kg <= 1000.0):
            raise InvalidInputError(f"mass_kg must be in [1, 1000] kg, got {self.mass_kg}")
        if not (np.isfinite(self.foot_width_m) and self.foot_width_m > 0.0):
            raise InvalidInputError(f"foot_width_m must be positive, got {self.foot_width_m}")
        if self.sex not in ("male", "female"):
            raise InvalidInputError(f"sex must be 'male' or 'female', got {self.sex!r}")
        for s in SIDES:
            sign = 1.0 if s == "l" else -1.0
            for n in ("hip", "shoulder", "ankle"):
                if sign * (lm[f"{n}_{s}"][1] - lm["pelvis"][1]) <= 0.0:
                    raise InvalidInputError(
                        f"landmark '{n}_{s}' is on the wrong side: the character must face +X "
                        f"with its left toward +Y"
                    )
            if not lm[f"toe_{s}"][0] > lm[f"heel_{s}"][0]:
                raise InvalidInputError(f"landmark 'toe_{s}' must be in front (+X) of 'heel_{s}'")
            if not lm[f"hip_{s}"][2] > lm[f"knee_{s}"][2] > lm[f"ankle_{s}"][2]:
                raise InvalidInputError(
                    f"leg '{s}': hip, knee and ankle must be in descending height"
                )
        if not lm["head_top"][2] > lm["neck"][2] > lm["pelvis"][2]:
            raise InvalidInputError("head_top, neck and pelvis must be in descending height")

    def leg_length(self, side: str) -> float:
        """Length (m) of the ``side`` leg, straight: hip to knee plus knee to ankle."""
        lm = self.landmarks
        return float(np.linalg.norm(lm[f"hip_{side}"] - lm[f"knee_{side}"])
                     + np.linalg.norm(lm[f"knee_{side}"] - lm[f"ankle_{side}"]))  # fmt: skip

    @property
    def height_m(self) -> float:
        """Standing height (m): head top above the lowest sole point."""
        sole = min(self.landmarks[f"{n}_{s}"][2] for n in ("heel", "toe") for s in SIDES)
        return float(self.landmarks["head_top"][2] - sole)

    def scaled(self, factor: float) -> "Skeleton":
        """The same skeleton with every length multiplied by ``factor`` (about the origin)."""
        return Skeleton(
            {k: v * factor for k, v in self.landmarks.items()},
            self.mass_kg,
            self.foot_width_m * factor,
            self.sex,
            self.name,
        )


def skeleton_from_dict(d: dict, *, mass_kg: float | None = None) -> Skeleton:
    """Build a :class:`Skeleton` from the JSON layout of ``rigs/default_character.json``."""
    return Skeleton(
        landmarks={k: np.asarray(v, float) for k, v in d["landmarks"].items()},
        mass_kg=float(d["mass_kg"] if mass_kg is None else mass_kg),
        foot_width_m=float(d["foot_width_m"]),
        sex=d.get("sex", "male"),
        name=d.get("name", "character"),
    )


def default_skeleton() -> Skeleton:
    """The bundled default character: a 1.70 m, 60 kg adult."""
    return skeleton_from_dict(load_json("default_character.json"))
