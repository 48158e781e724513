"""The push: an external force on one body, constant over a time window."""

import math
from dataclasses import dataclass

import numpy as np

from .errors import InvalidInputError

DIRECTION_WORDS = {"forward": 0.0, "left": 90.0, "backward": 180.0, "right": 270.0}


def heading_to_unit(direction: str | float) -> np.ndarray:
    """Unit horizontal vector for a heading: a word or degrees about +Z (0 = +X forward, 90 = left)."""
    if isinstance(direction, str):
        word = direction.strip().lower()
        if word in DIRECTION_WORDS:
            deg = DIRECTION_WORDS[word]
        else:
            try:
                deg = float(word)
            except ValueError:
                raise InvalidInputError(
                    f"direction must be forward, backward, left, right or degrees, got {direction!r}"
                ) from None
    else:
        deg = float(direction)
    if not math.isfinite(deg):
        raise InvalidInputError(f"direction must be finite, got {direction!r}")
    rad = math.radians(deg)
    return np.array([math.cos(rad), math.sin(rad), 0.0])


@dataclass(frozen=True)
class Push:
    """A constant force applied to a point of one body during ``[start_s, start_s + duration_s)``.

    Attributes:
        body: Name of the body pushed (e.g. ``"pelvis"``).
        force_world: Force vector (N) in the world frame.
        start_s: Time the push starts (s, from the simulation start).
        duration_s: How long it lasts (s).
        point_body: Point of application (m) in the body's frame (origin at its joint centre,
            axes world-aligned in the rest pose).
    """

    body: str = "pelvis"
    force_world: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_s: float = 0.2
    duration_s: float = 0.1
    point_body: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        f = np.asarray(self.force_world, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise InvalidInputError(f"force must be 3 finite numbers (N), got {self.force_world!r}")
        p = np.asarray(self.point_body, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InvalidInputError(f"point must be 3 finite numbers (m), got {self.point_body!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s >= 0.0):
            raise InvalidInputError(f"duration must be >= 0 s, got {self.duration_s}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise InvalidInputError(f"start must be >= 0 s, got {self.start_s}")
        object.__setattr__(self, "force_world", tuple(float(x) for x in f))
        object.__setattr__(self, "point_body", tuple(float(x) for x in p))

    @classmethod
    def from_heading(
        cls,
        magnitude_n: float,
        direction: str | float = "forward",
        *,
        body: str = "pelvis",
        start_s: float = 0.2,
        duration_s: float = 0.1,
        point_body: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> "Push":
        """A horizontal push of ``magnitude_n`` newtons along a heading (see :func:`heading_to_unit`)."""
        if not (math.isfinite(magnitude_n) and magnitude_n >= 0.0):
            raise InvalidInputError(f"force must be a finite number >= 0 N, got {magnitude_n}")
        f = magnitude_n * heading_to_unit(direction)
        return cls(body, tuple(f), start_s, duration_s, point_body)

    def acts_at(self, t: float) -> bool:
        """Whether the push acts at time ``t`` (s): ``start_s <= t < start_s + duration_s``."""
        return self.start_s <= t < self.start_s + self.duration_s - 1e-9

    def force_at(self, t: float) -> np.ndarray:
        """Force (N, world) acting at time ``t`` (s)."""
        return np.array(self.force_world) if self.acts_at(t) else np.zeros(3)

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def summary(self) -> dict:
        """JSON-ready description (N, s, N s) for run summaries."""
        return {
            "body": self.body,
            "force_n": list(self.force_world),
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "impulse_ns": round(float(np.linalg.norm(self.force_world) * self.duration_s), 4),
        }
