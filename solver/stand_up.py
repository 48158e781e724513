"""The stand-up step: the feet brought together after a lunge (world frame, Z up, SI units).

A long forward or backward step can leave the body in a lunge: balanced and still, but in a
stance too long to stand up in (the recovery reference, the highest pose the two feet allow, has
its CoM below ``StepConfig.stand_up_below`` of the standing height), the trailing leg straight.
A person then brings the feet together, and so does :func:`.stepping.simulate_stepping`, with
:class:`StandUpWatch` deciding when:

1. Once the body is nearly still (the CoM slower than ``STILL_SPEED_MPS`` for ``STILL_FRAMES``
   frames, the capture point inside the feet), the landing controller drives the capture point
   onto the sole of the straighter leg, the stance (``CP_GAIN``; in a lunge the foot that did
   not step). Toward that foot the bent leg can still extend; toward the bent leg's foot the
   straight one would have to lengthen, so the foot that stepped is the one to move. The flat
   sole cannot roll onto its toe either, so the CoM cannot get over the stance foot with both
   feet down (at a 0.7 m lunge it stalls about 0.25 m short): the other foot lifts while the
   CoM is still moving, once the capture point is within ``LIFT_CP_TOL_M`` of the stance
   sole's centre or that leg is at ``LIFT_EXTENSION`` of its length.
2. Single support follows :func:`plan_stand_up_step`: the swing foot is put down beside the
   stance foot, where the standing pose has it, after ``StepConfig.stand_up_swing_s``, while the
   CoM follows the linear pendulum about the fixed ZMP that brings its capture point over the
   stance sole at that moment, rising toward the standing height. Where no ZMP on the stance
   sole can (the weight still short of it), the foot lands short of beside it, ahead of
   where the capture point runs to.
3. The landing and settling controllers settle the body over the two feet, as after any step.

A side step leaves another stance a person closes: the feet wide apart sideways
(``StepConfig.close_wider_than_m``), the CoM high between them. Once still, it cannot be closed
here: the trailing ankle's roll is at the end of its range (the leg's sideways tilt), and the
flat sole cannot roll onto its edge, so the weight cannot move toward the other foot. So the
watch does not wait for stillness there: from the contact on (the landing leg absorbing the
impact as after any step), once the capture point is inside the feet, it is driven onto the
sole nearest it (the landed foot's, as a rule) at ``CLOSE_CP_GAIN``, and the other foot lifts
once the capture point is near that sole's centre or its own ankle's roll comes within
``LIFT_ROLL_ROOM_RAD`` of its range; then steps 2 and 3, as a person closes a side step.

A stand-up step is not a balance step: the ratio rule and the lean criterion do not apply, and
the summary lists it apart (``stand_up_steps``). If it goes wrong (the shift stalls, a balance
step or a fall follows, the body is not still after it: :func:`still_after`), the run is made
again without it (after a closing step: with closing allowed only from a later contact on,
``StandUpWatch.close_from``).
"""

import math

import mujoco
import numpy as np

from .balance import BalanceConfig
from .character import Character
from .dynamics import Dynamics
from .ipm import IPMTrajectory, SpringContact, capture_point
from .landing import LandingController, stand_com_z
from .step_config import StepConfig
from .step_plan import StepPlan, ankle_roll
from .support import SupportPolygon, sole_corners_world
from .validate import com_speed_after

#: The body counts as still below this CoM speed (m/s) for this many frames.
STILL_SPEED_MPS, STILL_FRAMES = 0.1, 10
#: Gain (1/s) of the landing controller's capture point law while the weight shifts (its own
#: after a contact is 1.5): at 4 the CoM reached 0.48 m/s and the capture point was still
#: 0.13 m short of the sole when the swing leg straightened (forward 250 N x 0.2 s).
CP_GAIN = 8.0
#: The swing foot lifts once the capture point is this close (m) to the stance sole's centre, or
#: its leg this extended (hip-to-ankle over the leg's length).
LIFT_CP_TOL_M, LIFT_EXTENSION = 0.03, 0.99
#: The capture point law's gain (1/s) while a closing step's weight shifts. At 8 the other
#: ankle's roll reached its range with the capture point still 8.6 cm short of the sole, and
#: the step was dropped (45 deg 300 N x 0.2 s); at 20 it is 5 cm short, and over the censuses
#: 27 cardinal and 32 diagonal pushes closed at the first try (at 40 the same counts).
CLOSE_CP_GAIN = 20.0
#: A closing step's foot also lifts once its ankle's roll is this close (rad) to its range.
LIFT_ROLL_ROOM_RAD = 0.05
#: The weight shift gives up after this long (s).
SHIFT_TIMEOUT_S = 1.5
#: Simulated time (s) a stand-up step needs from the start of the weight shift: the shift (up
#: to 0.3 s), the swing (0.5 s) and half a second of settling, so a 3 s bake has room for one.
TIME_NEEDED_S = 1.3
#: The CoM rises toward the standing height by at most this much (m) during the swing.
RISE_M = 0.05
#: Where the capture point would run more than SHORTEN_MARGIN_M (m) past the feet put down side
#: by side, the foot lands short of that, at the first place in steps of SHORTEN_STEP_M (m)
#: along the stance foot whose two soles hold it SHORTEN_MARGIN_M inside at the contact
#: (:func:`_landing_ahead_of_the_capture_point`).
SHORTEN_STEP_M, SHORTEN_MARGIN_M = 0.02, 0.03
#: A stand-up step must leave the body still: the CoM slower than this (m/s) this long (s) after
#: its contact, or at the end of the run if that comes first (the issue's "still" criterion).
STILL_AFTER_MPS, STILL_AFTER_S = 0.05, 2.0


def leg_extension(character: Character, data: mujoco.MjData, side: str) -> float:
    """Hip-to-ankle distance in ``data`` (kinematics computed) over the leg's length
    (:meth:`.skeleton.Skeleton.leg_length`): 1 for a straight leg."""
    hip = data.xpos[character.body_id(f"thigh_{side}")]
    ankle = data.xpos[character.feet[side].body]
    return float(np.linalg.norm(hip - ankle)) / character.skeleton.leg_length(side)


def stance_width(character: Character, data: mujoco.MjData) -> float:
    """Distance (m) between the ankles in ``data`` (kinematics computed) along the left
    foot's left axis: how wide the stance is sideways (0.17 standing)."""
    return abs(float(_ankles_apart(character, data) @ data.xmat[character.feet["l"].body]
                     .reshape(3, 3)[:, 1]))  # fmt: skip


def stance_length(character: Character, data: mujoco.MjData) -> float:
    """Distance (m) between the ankles in ``data`` (kinematics computed) along the left
    foot's forward axis: how long the stance is (0 standing)."""
    return abs(float(_ankles_apart(character, data) @ data.xmat[character.feet["l"].body]
                     .reshape(3, 3)[:, 0]))  # fmt: skip


def _ankles_apart(character: Character, data: mujoco.MjData) -> np.ndarray:
    feet = character.feet
    return data.xpos[feet["l"].body] - data.xpos[feet["r"].body]


def ankle_roll_room(character: Character, data: mujoco.MjData, side: str) -> float:
    """How far (rad) the ``side`` ankle's roll (``ankle_<side>_x``) is from the nearer end of
    its range in ``data``."""
    _, q, lo, hi = ankle_roll(character, data, side)
    return min(q - lo, hi - q)


class StandUpWatch:
    """When a run's stand-up step starts, and when its foot lifts (one per simulation).

    ``state``: ``idle`` (waiting for a still lunge or a wide stance), ``shift`` (the weight
    moving onto the stance foot), ``lift`` (the foot lifts this frame), ``swing`` (the step
    under way), ``done`` (taken, or not needed). ``closing``: the step closes a wide stance
    (not a lunge).
    """

    def __init__(self, character: Character, cfg: StepConfig, com_stand: float, dt: float,
                 close_from: int = 0, supports: int = 0):  # fmt: skip
        """``close_from``: the first double-support phase (counted from 1, after the first
        contact) in which a closing step may start: a run made again after a closing step
        went wrong in phase ``i`` (its weight shift in it, or its own contact's phase after
        it) tries again from phase ``i + 1``. ``supports``: the phases already begun (a run
        resumed at the start of a phase)."""
        self.character = character
        self.cfg = cfg
        self.com_stand = float(com_stand)
        self.dt = float(dt)
        self.state = "idle"
        self.stance = "l"
        self.k_shift = -1
        self.closing = False
        self.close_from = int(close_from)
        self.supports = int(supports)  # double-support phases begun
        self._still = 0

    def new_support(self) -> None:
        """A new double-support phase begins (after a contact, or again from an earlier frame
        for another step): the body has not been still in it yet."""
        self._still = 0
        self.supports += 1

    def ready(self, dyn: Dynamics, capture_margin: float, ref: np.ndarray,
              time_left_s: float) -> bool:  # fmt: skip
        """Whether the weight shift starts now (the double-support controller's ``dyn`` at this
        frame), with time left for the step: a side stance (wider than
        ``close_wider_than_m``, and no longer than it is wide) at once, or the body nearly
        still over its feet in a lunge. A still stance that is neither ends the watch
        (``done``). A long diagonal stance is a lunge: closing it moved the rear foot beside
        the front one (Fig. 7 on the metarig, 3 s: 1.1 m, and the step was dropped), where
        the stand-up step brings the front foot back."""
        width = stance_width(self.character, dyn.data)
        if (time_left_s >= TIME_NEEDED_S and capture_margin > 0.0
                and self.supports >= self.close_from and width > self.cfg.close_wider_than_m
                and width >= stance_length(self.character, dyn.data)):  # fmt: skip
            self.closing = True
            return True
        speed = float(np.linalg.norm(dyn.com_velocity()))
        still = speed < STILL_SPEED_MPS and capture_margin > 0.02
        self._still = self._still + 1 if still else 0
        if self._still < STILL_FRAMES or time_left_s < TIME_NEEDED_S:
            return False
        if stand_com_z(self.character.model, ref) >= self.cfg.stand_up_below * self.com_stand:
            self.state = "done"
            return False
        return True

    def start(self, q: np.ndarray, ref: np.ndarray, balance: BalanceConfig, anchors: dict,
              k: int, dyn: Dynamics, spring: SpringContact | None = None,
              t_contact: float = 0.0) -> LandingController:  # fmt: skip
        """The controller of the weight shift, from state ``q`` at frame ``k`` (``dyn``, the
        double-support controller's, updated to it): the landing controller driving the
        capture point onto the sole that becomes the stance: the straighter leg's in a lunge,
        the one nearest the capture point when closing. ``spring``: the last contact's
        after-contact model (at ``t_contact``, s), whose height the CoM follows while the
        landing leg is still absorbing the impact."""
        feet, data = self.character.feet, dyn.data
        if self.closing:
            xi = capture_point(dyn.com_world, dyn.com_velocity())
            gap = {s: float(np.linalg.norm(data.site_xpos[feet[s].site][:2] - xi)) for s in "lr"}
            self.stance = "l" if gap["l"] <= gap["r"] else "r"
        else:
            ext = {s: leg_extension(self.character, data, s) for s in "lr"}
            self.stance = "l" if ext["l"] >= ext["r"] else "r"
        centre = data.site_xpos[feet[self.stance].site][:2].copy()
        self.state, self.k_shift = "shift", k
        return LandingController(self.character, q, ref, balance, self.cfg, anchors, spring,
                                 t_contact, centre_xy=centre,
                                 cp_gain=CLOSE_CP_GAIN if self.closing else CP_GAIN)  # fmt: skip

    def lift_due(self, shift: LandingController) -> bool:
        """Whether the swing foot lifts now (the shift controller's state at this frame)."""
        dyn = shift.base.dyn
        xi = capture_point(dyn.com_world, dyn.com_velocity())
        swing = "r" if self.stance == "l" else "l"
        near = float(np.linalg.norm(xi - shift.centre)) < LIFT_CP_TOL_M
        if self.closing:
            due = near or ankle_roll_room(self.character, dyn.data, swing) < LIFT_ROLL_ROOM_RAD
        else:
            due = near or leg_extension(self.character, dyn.data, swing) >= LIFT_EXTENSION
        if due:
            self.state = "lift"
            return True
        return False

    def timed_out(self, k: int) -> bool:
        """Whether the weight shift has gone on too long by frame ``k``."""
        return (k - self.k_shift) * self.dt > SHIFT_TIMEOUT_S


def still_after(com: list[np.ndarray], frame: int, dt: float) -> str | None:
    """Why a stand-up step whose contact came at ``frame`` does not end still, or None: the CoM
    (``com``, one position per frame, m) slower than ``STILL_AFTER_MPS`` ``STILL_AFTER_S`` after
    the contact, or at the end of a shorter run. A diagonal one lurched 0.5 s after its contact
    (45 deg 600 N x 0.1 s: 0.56 m/s, still 0.08 m/s 2 s after)."""
    speed, k = com_speed_after(com, frame, dt, STILL_AFTER_S)
    if speed < STILL_AFTER_MPS:
        return None
    return f"the body still moved at {speed:.3f} m/s {(k - frame) * dt:.2f} s after its contact"


def plan_stand_up_step(
    character: Character,
    data: mujoco.MjData,
    com: np.ndarray,
    com_vel: np.ndarray,
    t: float,
    stance: str,
    stand: np.ndarray,
    cfg: StepConfig,
    balance: BalanceConfig | None = None,
    closing: bool = False,
) -> StepPlan:
    """The stand-up step's plan from the state in ``data`` (kinematics computed; CoM ``com`` m,
    ``com_vel`` m/s) at time ``t`` (s): the other foot put down beside the ``stance`` foot
    where the standing pose ``stand`` has it (turned by the stance foot's heading), after
    ``cfg.stand_up_swing_s``. The CoM's plan: horizontally the linear pendulum from its state
    now about the fixed ZMP that puts its capture point over the stance sole at the contact
    (and keeps it there after), vertically a quintic rise of at most ``RISE_M`` toward the
    standing height. Where that ZMP is off the stance sole (the controllers' sole,
    ``balance``'s ``support_front_fraction`` and ``zmp_margin_m``), the foot of a lunge lands
    short of beside the stance foot and the capture point goes where the sole lets it
    (:func:`_landing_ahead_of_the_capture_point`); a ``closing`` step's (a wide side stance's)
    lands beside it all the same: along the stance foot it would not close the stance (left
    0.4 s x 160 N without the landing trim: the capture point left the feet after it). No
    ratio rule (``ratio_met`` False: the foot goes down at the planned frame)."""
    feet, model = character.feet, character.model
    swing = "r" if stance == "l" else "l"
    ds = mujoco.MjData(model)
    ds.qpos[:] = stand
    mujoco.mj_kinematics(model, ds)
    # The swing ankle's place in the stance foot's frame when standing, turned by the stance
    # foot's heading now (the feet are flat: yaw only).
    R_now = data.xmat[feet[stance].body].reshape(3, 3)
    R_stand = ds.xmat[feet[stance].body].reshape(3, 3)
    rel = R_stand.T @ (ds.xpos[feet[swing].body] - ds.xpos[feet[stance].body])
    yaw = math.atan2(R_now[1, 0], R_now[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    ankle_st = data.xpos[feet[stance].body].copy()
    target = ankle_st + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], 0.0])
    target[2] = float(ds.xpos[feet[swing].body][2])
    site_off = R_now @ model.site_pos[feet[swing].site]
    landing_site = np.array([*(target[:2] + site_off[:2]), 0.0])
    # Where the capture point goes: over the stance sole, a quarter of the way to the new foot.
    sole = data.site_xpos[feet[stance].site][:2]
    end_xy = sole + 0.25 * (landing_site[:2] - sole)
    z0 = float(com[2])
    z1 = max(z0, min(stand_com_z(model, stand) - 0.01, z0 + RISE_M))
    dt = float(model.opt.timestep)
    T = cfg.stand_up_swing_s
    times = t + dt * np.arange(round((T + cfg.max_late_s) / dt) + 1)
    s_t = np.minimum(times - t, T)
    # Horizontal: c'' = w^2 (c - p) about the fixed p with the capture point at end_xy at T.
    w = math.sqrt(9.81 / max(z0, 1e-3))
    c0, v0 = np.asarray(com, float)[:2], np.asarray(com_vel, float)[:2]
    eT = math.exp(w * T)
    p = (end_xy - (c0 + v0 / w) * eT) / (1.0 - eT)
    ahead = None
    if not closing:
        ahead = _landing_ahead_of_the_capture_point(character, data, stance, swing, target, p,
                                                    c0 + v0 / w, eT, balance or BalanceConfig())  # fmt: skip
    if ahead is not None:
        target[:2], end_xy, p = ahead
        landing_site = np.array([*(target[:2] + site_off[:2]), 0.0])
    ch, sh = np.cosh(w * s_t)[:, None], np.sinh(w * s_t)[:, None]
    pos = np.empty((len(times), 3))
    vel = np.empty((len(times), 3))
    pos[:, :2] = p + (c0 - p) * ch + v0 / w * sh
    vel[:, :2] = (c0 - p) * w * sh + v0 * ch
    after = (times - t) > T + 1e-9
    if after.any():  # a late contact: the capture point held over the sole
        i = int(np.argmax(after)) - 1
        xi = pos[i, :2] + vel[i, :2] / w
        decay = np.exp(-w * (times[after] - times[i]))[:, None]
        pos[after, :2] = xi + (pos[i, :2] - xi) * decay
        vel[after, :2] = -w * (pos[i, :2] - xi) * decay
    x = (s_t / T)[:, None]
    pos[:, 2:] = z0 + (z1 - z0) * (10 * x**3 - 15 * x**4 + 6 * x**5)
    vel[:, 2:] = (z1 - z0) * (30 * x**2 - 60 * x**3 + 30 * x**4) / T
    return StepPlan(
        stance=stance,
        swing=swing,
        t_lift=t,
        t_contact=float(times[round(T / dt)]),
        ipm=IPMTrajectory(times, pos, vel, ankle_st),
        dip_m=0.0,
        landing_ankle=target,
        landing_site=landing_site,
        theta_plan=0.0,
        alpha_plan=0.0,
        ratio_met=False,
        note="stand-up step",
        foot_offset=np.zeros(3),
    )


def _landing_ahead_of_the_capture_point(
    character: Character,
    data: mujoco.MjData,
    stance: str,
    swing: str,
    beside: np.ndarray,
    zmp: np.ndarray,
    capture_now: np.ndarray,
    growth: float,
    balance: BalanceConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(swing ankle xy, capture point at the contact, ZMP)`` (m, world) for a stand-up step
    whose plan needs its fixed ZMP ``zmp`` off the stance sole, or None where it is on it or
    no landing below helps. ``beside``: the swing ankle beside the stance foot (m, world);
    ``capture_now``: the capture point at lift-off (m, world xy); ``growth``: ``e^(w T)`` of
    the swing.

    The foot of a lunge lifts once the front leg is straight (``LIFT_EXTENSION``), the weight
    maybe still short of the stance sole. With the ZMP at the nearest it can be, ``zmp_ok`` on
    the controllers' sole, the capture point runs on to ``zmp_ok + (capture_now - zmp_ok)
    growth`` at the contact; the feet put down side by side left it beyond their toes, and
    the body fell forward after the step (the paper's subject 2, Fig. 7: the CoM 14 cm ahead
    of the soles' centres; the step was dropped, and the motion ended in its lunge, the ankles
    0.81 m apart, at 0.897 of standing height). So the foot lands short of beside the stance
    foot, along the stance foot's heading toward that capture point, at the first place
    (``SHORTEN_STEP_M`` apart, no farther than where the foot is) whose two soles hold it
    ``SHORTEN_MARGIN_M`` inside: a shorter stance a person stands up in. Where the feet side
    by side leave it less than ``SHORTEN_MARGIN_M`` beyond their edge, the plan stays as it
    was: the landing's and the settling's controllers take it from there (the 1.44 m bodies
    of ``body_sizes.py``, 45 kg after forward 300 N x 0.1 s and 60 kg after 150 N x 0.4 s,
    stood up so, and failed to from 4 cm farther, the capture point predicted 3 cm inside)."""
    front = balance.support_front_fraction
    sole = SupportPolygon.from_points(sole_corners_world(character, data, stance, front)[:, :2])
    zmp_ok = np.array(sole.nearest_inside(zmp, balance.zmp_margin_m))
    if float(np.linalg.norm(zmp_ok - zmp)) <= 1e-9:
        return None
    capture = zmp_ok + (capture_now - zmp_ok) * growth
    feet = character.feet
    heading = data.xmat[feet[stance].body].reshape(3, 3)[:2, 0]
    u = heading / np.linalg.norm(heading)
    centre = data.site_xpos[feet[stance].site][:2]
    if float((capture - centre) @ u) < 0.0:
        u = -u
    now = data.xpos[feet[swing].body][:2]
    swing_sole = sole_corners_world(character, data, swing, front)[:, :2] - now
    farthest = float((now - beside[:2]) @ u)
    for d in np.arange(0.0, farthest + 1e-9, SHORTEN_STEP_M):
        ankle = beside[:2] + d * u
        both = SupportPolygon.from_points(np.vstack([sole.vertices, swing_sole + ankle]))
        inside = both.signed_distance(capture)
        if d == 0.0 and inside >= -SHORTEN_MARGIN_M:
            return None  # beside, the capture point is at the soles' edge or inside: as planned
        if inside >= SHORTEN_MARGIN_M:
            return ankle, capture, zmp_ok
    return None
