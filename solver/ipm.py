"""The inverted-pendulum plan of a step (paper Section 3, Fig. 2).

Before foot contact the body is a point mass on a massless rod of fixed length from the stance
ankle (the pivot) to the CoM: a spherical inverted pendulum under gravity and, while it acts, the
push (applied at the CoM). A point mass, not the upright body's inertia: the IK keeps the pelvis
upright (:mod:`.single_support`), so the body translates rather than rotates rigidly about the
ankle and its angular momentum about the CoM stays small. All positions are world frame (m), Z up.

Angles (radians, from the vertical):

* lean angle ``theta``: of the vector stance ankle -> CoM;
* stepping angle ``alpha``: of the vector swing ankle -> CoM.

Foot contact is when ``alpha = r * theta`` (paper Table 1, r = 1.20); the swing ankle then lies on
the ray from the CoM at ``alpha`` from the vertical, in the lean's horizontal direction, at ankle
height above the ground. After contact the stepping leg is a linear spring (eq. 1):
``f_g = k_b (x - x_c)`` along the leg, ``x`` the CoM-to-swing-ankle distance.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .dynamics import GRAVITY

_G = np.array([0.0, 0.0, -GRAVITY])


def capture_point(com: np.ndarray, com_vel: np.ndarray) -> np.ndarray:
    """(2,) capture point (m, world) of the linear pendulum at the CoM's height:
    ``c_xy + v_xy / omega``, ``omega = sqrt(g / c_z)``."""
    return com[:2] + com_vel[:2] / math.sqrt(9.81 / max(float(com[2]), 1e-3))


def tilt(v: np.ndarray) -> float:
    """Angle (rad) between ``v`` and +Z."""
    v = np.asarray(v, float)
    return float(np.arctan2(np.linalg.norm(v[:2]), v[2]))


@dataclass
class IPMTrajectory:
    """A forward-simulated pendulum, sampled every ``dt``.

    Attributes:
        time: (N,) s, absolute simulation time.
        com: (N, 3) CoM position (m, world).
        com_vel: (N, 3) CoM velocity (m/s).
        pivot: (3,) stance ankle (m, world).
    """

    time: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    pivot: np.ndarray

    def theta(self) -> np.ndarray:
        """(N,) lean angle (rad)."""
        r = self.com - self.pivot
        return np.arctan2(np.linalg.norm(r[:, :2], axis=1), r[:, 2])

    def _where(self, t: float) -> tuple[int, float]:
        """(sample index i, weight w) with ``t`` between samples i and i + 1 (uniform time)."""
        time = self.time
        n = len(time)
        if n < 2 or t <= time[0]:
            return 0, 0.0
        if t >= time[-1]:
            return n - 1, 0.0
        x = (t - time[0]) / (time[1] - time[0])
        i = min(int(x), n - 2)
        w = x - i
        if abs(w) < 1e-9:
            return i, 0.0
        if abs(w - 1.0) < 1e-9:
            return i + 1, 0.0
        return i, w

    def _lerp(self, a: np.ndarray, t: float) -> np.ndarray:
        i, w = self._where(t)
        if w == 0.0:
            return a[i].copy()
        return a[i] + w * (a[i + 1] - a[i])

    def sample_acc(self, t: float) -> np.ndarray:
        """CoM acceleration (m/s^2) at ``t``, from the sampled velocities."""
        if not hasattr(self, "_acc"):
            self._acc = np.gradient(self.com_vel, self.time, axis=0)
        return self._lerp(self._acc, t)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(CoM, CoM velocity) at time ``t``, linearly interpolated (held at the ends)."""
        return self._lerp(self.com, t), self._lerp(self.com_vel, t)


def simulate_ipm(
    pivot: np.ndarray,
    com: np.ndarray,
    com_vel: np.ndarray,
    mass: float,
    t0: float,
    duration_s: float,
    force_at: Callable[[float], np.ndarray],
    dt: float = 0.01,
    substeps: int = 5,
) -> IPMTrajectory:
    """Forward dynamics of the spherical inverted pendulum from ``(com, com_vel)`` at ``t0``.

    The rod keeps its initial length: the radial part of the initial velocity is dropped, and each
    substep the tangential acceleration of gravity plus ``force_at(t) / mass`` is integrated
    (semi-implicit Euler) with the rod length re-imposed.
    """
    pivot = np.asarray(pivot, float)
    r = np.asarray(com, float) - pivot
    length = float(np.linalg.norm(r))
    u = r / length
    v = np.asarray(com_vel, float)
    v = v - (v @ u) * u
    n = round(duration_s / dt) + 1
    times = t0 + dt * np.arange(n)
    coms, vels = [pivot + r], [v.copy()]
    h = dt / substeps
    for k in range(1, n):
        for j in range(substeps):
            t = times[k - 1] + j * h
            u = r / length
            acc = _G + np.asarray(force_at(t), float) / mass
            acc = acc - (acc @ u) * u - (v @ v) / length * u
            v = v + h * acc
            r = r + h * v
            r *= length / np.linalg.norm(r)
            u = r / length
            v = v - (v @ u) * u
        coms.append(pivot + r)
        vels.append(v.copy())
    return IPMTrajectory(times, np.array(coms), np.array(vels), pivot)


def landing_ankle(
    com: np.ndarray,
    pivot: np.ndarray,
    ratio: float,
    ankle_height: float,
    toward_xy: np.ndarray | None = None,
) -> tuple[np.ndarray, float, float]:
    """Swing-ankle position at contact for CoM ``com`` over stance ankle ``pivot``.

    Returns (ankle position (3,), theta_c, alpha_c): the ankle lies at ``ankle_height`` on the ray
    from the CoM tilted ``alpha_c = ratio * theta_c`` from the vertical toward the lean (or, if
    ``toward_xy`` is given, toward that horizontal point as seen from the pivot).
    """
    cx, cy, cz = (float(x) for x in com)
    rx, ry, rz = cx - float(pivot[0]), cy - float(pivot[1]), cz - float(pivot[2])
    nrm = math.hypot(rx, ry)
    theta = math.atan2(nrm, rz)
    if toward_xy is not None:
        rx, ry = float(toward_xy[0]) - float(pivot[0]), float(toward_xy[1]) - float(pivot[1])
        nrm = math.hypot(rx, ry)
    ux, uy = (rx / nrm, ry / nrm) if nrm > 1e-9 else (1.0, 0.0)
    alpha = ratio * theta
    reach = (cz - ankle_height) * math.tan(alpha)
    return np.array([cx + reach * ux, cy + reach * uy, ankle_height]), theta, alpha


@dataclass
class SpringContact:
    """The after-contact model (paper Fig. 2 right, eq. 1): stance pendulum + spring leg.

    Attributes:
        time: (N,) s after contact.
        com: (N, 3) CoM (m, world).
        leg_force: (N,) spring force along the landing leg (N, >= 0: the spring only pushes).
        compression: (N,) ``x_c - x`` (m).
        com_vel: (N, 3) CoM velocity (m/s, world).
        com_acc: (N, 3) CoM acceleration (m/s^2, world): gravity, the spring and the stance
            rod's force.
    """

    time: np.ndarray
    com: np.ndarray
    leg_force: np.ndarray
    compression: np.ndarray
    com_vel: np.ndarray
    com_acc: np.ndarray

    @property
    def max_force_n(self) -> float:
        return float(self.leg_force.max()) if len(self.leg_force) else 0.0

    @property
    def max_compression_m(self) -> float:
        return float(self.compression.max()) if len(self.compression) else 0.0

    @property
    def stop_time_s(self) -> float:
        """When the CoM stops approaching the landing foot (the impact is absorbed), s."""
        return float(self.time[-1])


def simulate_spring_contact(
    pivot: np.ndarray,
    landing: np.ndarray,
    com: np.ndarray,
    com_vel: np.ndarray,
    mass: float,
    k_b: float,
    dt: float = 0.001,
    max_s: float = 0.6,
) -> SpringContact:
    """Forward dynamics after contact until the CoM stops closing on the landing ankle.

    The stance leg stays a rigid rod (its length is held), the landing leg is a compression-only
    spring of stiffness ``k_b`` (N/m) and rest length ``x_c`` (its length at contact).
    """
    pivot = np.asarray(pivot, float)
    landing = np.asarray(landing, float)
    c = np.asarray(com, float).copy()
    v = np.asarray(com_vel, float).copy()
    length = float(np.linalg.norm(c - pivot))
    x_c = float(np.linalg.norm(c - landing))

    def acceleration(c: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, float, float]:
        d = c - landing
        x = float(np.linalg.norm(d))
        f = max(k_b * (x_c - x), 0.0)
        acc = _G + f * d / x / mass
        u = (c - pivot) / length
        return acc - (acc @ u) * u - (v @ v) / length * u, f, x

    now = acceleration(c, v)  # at the state just reached: integrates the next step
    ts, cs, fs, xs, vs, accs = [0.0], [c.copy()], [0.0], [0.0], [v.copy()], [now[0]]
    for k in range(1, int(max_s / dt) + 1):
        acc, f, x = now
        v = v + dt * acc
        c = c + dt * v
        c = pivot + (c - pivot) * length / np.linalg.norm(c - pivot)
        u = (c - pivot) / length
        v = v - (v @ u) * u
        ts.append(k * dt)
        cs.append(c.copy())
        fs.append(f)
        xs.append(x_c - x)
        now = acceleration(c, v)
        vs.append(v.copy())
        accs.append(now[0])
        if v @ (c - landing) >= 0.0 and k > 1:  # no longer closing: absorbed
            break
    return SpringContact(np.array(ts), np.array(cs), np.array(fs), np.array(xs), np.array(vs),
                         np.array(accs))  # fmt: skip
