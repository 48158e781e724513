"""Which leg steps, where it may land, and the swing foot's path (paper Section 4).

World frame, Z up, metres. Feet are named ``"l"``/``"r"``; their lateral axis is the stance foot's
own +Y (its left), so the rules hold for a character turned on the ground too.
"""

import numpy as np
from scipy.interpolate import make_interp_spline


def choose_swing_leg(
    heading_xy: np.ndarray,
    ankle_l: np.ndarray,
    ankle_r: np.ndarray,
    com_xy: np.ndarray,
    left_axis_xy: np.ndarray,
    lateral_threshold: float = 0.3,
) -> str:
    """Swing leg (``"l"`` or ``"r"``) for a fall toward ``heading_xy``.

    * A fall with a clear sideways component (``|heading . left| > lateral_threshold`` for a unit
      heading) steps with the leg on that side: the other leg is then the stance, and the swing leg
      moves away from it, so it never has to pass it.
    * Forward, backward: the trailing foot (the one farther behind along the heading) steps, so the
      step is the longer stride through; if the feet are level, the foot farther from the CoM's
      ground projection steps, leaving the stance under the CoM (the pendulum starts more upright);
      a tie goes to the left leg.
    """
    h = np.asarray(heading_xy, float)[:2]
    h = h / max(np.linalg.norm(h), 1e-9)
    lat = float(h @ np.asarray(left_axis_xy)[:2])
    if abs(lat) > lateral_threshold:
        return "l" if lat > 0 else "r"
    al, ar = np.asarray(ankle_l)[:2], np.asarray(ankle_r)[:2]
    dl, dr = float(h @ al), float(h @ ar)
    if abs(dl - dr) > 0.02:
        return "l" if dl < dr else "r"
    cl = np.linalg.norm(al - com_xy)
    cr = np.linalg.norm(ar - com_xy)
    if abs(cl - cr) > 1e-3:
        return "l" if cl > cr else "r"
    return "l"


def keep_on_side(
    target_xy: np.ndarray,
    stance_xy: np.ndarray,
    left_axis_xy: np.ndarray,
    swing: str,
    min_width: float,
) -> tuple[np.ndarray, bool]:
    """Move ``target_xy`` sideways so the swing foot stays ``min_width`` on its own side of the
    stance foot (lateral distance along ``left_axis_xy``). Returns (point, moved)."""
    side = 1.0 if swing == "l" else -1.0
    ax = np.asarray(left_axis_xy, float)[:2]
    rel = np.asarray(target_xy, float)[:2] - np.asarray(stance_xy, float)[:2]
    lateral = side * float(rel @ ax)
    if lateral >= min_width:
        return np.asarray(target_xy, float)[:2].copy(), False
    return np.asarray(target_xy, float)[:2] + side * (min_width - lateral) * ax, True


def within_reach(ankle: np.ndarray, hip: np.ndarray, reach: float) -> bool:
    """True if the ankle point is no farther than ``reach`` (m) from the hip joint."""
    return float(np.linalg.norm(np.asarray(ankle) - np.asarray(hip))) <= reach


class SwingPath:
    """Cubic B-spline (scipy) of the swing foot's sole centre from lift-off to contact.

    Starts and ends at rest (clamped zero velocity, knots on a minimum-jerk profile), passes
    ``clearance`` (m) above the straight line at mid-swing; its lateral course stays ``min_width`` on the swing side of the stance foot.
    """

    def __init__(
        self,
        start: np.ndarray,
        end: np.ndarray,
        t0: float,
        duration_s: float,
        clearance: float,
        stance_xy: np.ndarray,
        left_axis_xy: np.ndarray,
        swing: str,
        min_width: float,
    ):
        self.t0, self.t1 = float(t0), float(t0 + duration_s)
        start, end = np.asarray(start, float), np.asarray(end, float)
        # Knots on a minimum-jerk profile (zero velocity and acceleration at both ends), so the
        # foot leaves and reaches the ground at rest; the lift 16 x^2 (1 - x)^2 peaks at mid-swing.
        fr = np.linspace(0.0, 1.0, 11)
        prog = fr**3 * (10.0 - 15.0 * fr + 6.0 * fr**2)
        pts = start + prog[:, None] * (end - start)
        pts[:, 2] += clearance * 16.0 * fr**2 * (1.0 - fr) ** 2
        for i in range(1, len(fr) - 1):
            pts[i, :2], _ = keep_on_side(pts[i, :2], stance_xy, left_axis_xy, swing, min_width)
        self.spline = make_interp_spline(
            self.t0 + fr * duration_s, pts, k=3, bc_type=([(1, np.zeros(3))], [(1, np.zeros(3))])
        )
        self.end = end
        self.shift = np.zeros(3)  # a late correction of the landing point, blended in by progress
        self._memo: dict[int, np.ndarray] = {}
        self._d1 = self.spline.derivative(1)
        self._d2 = self.spline.derivative(2)

    def progress(self, t: float) -> float:
        """Minimum-jerk progress 0..1 of the swing at ``t``."""
        x = min(max((t - self.t0) / (self.t1 - self.t0), 0.0), 1.0)
        return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)

    def _at(self, t: float) -> np.ndarray:
        """The spline at ``t`` clamped to the swing, memoised (the controller asks for each
        frame's time twice: as the next frame's target and as the current one)."""
        t = min(max(float(t), self.t0), self.t1)
        key = round(t * 1e9)
        p = self._memo.get(key)
        if p is None:
            p = self._memo[key] = self.spline(t)
        return p

    def precompute(self, times: np.ndarray) -> None:
        """Evaluate the spline at all ``times`` at once (memoised for :meth:`__call__`)."""
        ts = np.clip(np.asarray(times, float), self.t0, self.t1)
        for t, p in zip(ts, self.spline(ts), strict=True):
            self._memo[round(float(t) * 1e9)] = p

    def __call__(self, t: float) -> np.ndarray:
        """Sole-centre position (m, world) at time ``t`` (s), held at the ends; ``shift`` (the
        landing correction) is added in proportion to the progress."""
        k = self.progress(t)
        (x, y, z), (sx, sy, sz) = self._at(t).tolist(), self.shift.tolist()
        return np.array([x + k * sx, y + k * sy, z + k * sz])  # floats: one array, not two ufuncs

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position m, velocity m/s, acceleration m/s^2) at ``t``; at rest outside the swing."""
        if t <= self.t0 or t >= self.t1:
            return self(t), np.zeros(3), np.zeros(3)
        return self.spline(t), self._d1(t), self._d2(t)
