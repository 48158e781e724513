"""One step's plan (paper Section 3, :func:`plan_step`): the stance leg's inverted pendulum
forward-simulated from lift-off (push included), the contact when ``alpha_c = r theta_c``, the
landing within the leg's reach and the ankles' roll ranges, and the CoM the swing follows
(:class:`StepPlan`: the pendulum lowered by the dip, plus the decaying lift-off velocity offset).
World frame, Z up, SI units.
"""

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from .character import Character
from .ipm import (
    IPMTrajectory,
    capture_point,
    landing_ankle,
    simulate_ipm,
    tilt,
)
from .push import Push
from .step_config import REACH_SLACK_M, StepConfig
from .swing import choose_swing_leg, keep_on_side, within_reach


@dataclass
class StepPlan:
    """One planned step (world frame, m, s)."""

    stance: str
    swing: str
    t_lift: float
    t_contact: float
    ipm: IPMTrajectory
    dip_m: float
    landing_ankle: np.ndarray
    landing_site: np.ndarray
    theta_plan: float
    alpha_plan: float
    ratio_met: bool
    note: str = ""
    shortfall_m: float = 0.0
    swing_cut: str = ""
    dip_profile: str = "smooth"
    v_offset: np.ndarray | None = None
    offset_tau_s: float = 0.15
    aim_capture: bool = False
    foot_offset: np.ndarray | None = None

    def contact_angles(
        self, com: np.ndarray, stance_ankle: np.ndarray, swing_ankle: np.ndarray
    ) -> tuple[float, float]:
        """``(theta, alpha)`` (rad) of the CoM ``com`` with the swing foot down at
        ``swing_ankle``: its leans about the pendulum's pivot and about the landed foot's same
        point (``foot_offset`` from each ankle), as the rule ``alpha = r theta`` reads them."""
        off = self.foot_offset if self.foot_offset is not None else np.zeros(3)
        return tilt(com - stance_ankle - off), tilt(com - swing_ankle - off)

    def _offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration) added to the IPM at ``t``: the lift-off velocity
        the rigid pendulum dropped (``v_offset``), decaying with ``offset_tau_s``."""
        if self.v_offset is None or t < self.t_lift:
            z = np.zeros(3)
            return z, z, z
        kc, kv, ka = _offset_factors(math.exp(-(t - self.t_lift) / self.offset_tau_s),
                                     self.offset_tau_s)  # fmt: skip
        vr = self.v_offset
        return kc * vr, kv * vr, ka * vr

    def _dip(self, t: float) -> tuple[float, float, float]:
        T = self.t_contact - self.t_lift
        x = (t - self.t_lift) / T
        if self.dip_profile != "smooth":
            if x <= 0.0:
                return 0.0, 0.0, 0.0
            return _sinking_profile(x, self.dip_m, T, _SINKING_POWER[self.dip_profile])
        if x <= 0.0 or x >= 1.0:
            return self.dip_m * float(x >= 1.0), 0.0, 0.0
        return _dip_profile(x, self.dip_m, T)

    def targets(self, t: float) -> np.ndarray:
        """Rows (CoM, velocity, acceleration) of the plan at ``t``: the IPM lowered by the dip,
        plus the decaying lift-off velocity offset. At the pendulum's sample times (the
        controller's frame times) a row of a table made once per plan, shared: do not modify."""
        span = self.__dict__.get("_span")
        if span is None:  # first sample time, spacing, last sample time as floats; the table
            times = self.ipm.time
            span = self.__dict__["_span"] = (
                (float(times[0]), float(times[1] - times[0]), float(times[-1]))
                if len(times) > 1
                else (0.0, 1.0, -1.0)
            )
            self.__dict__["_table"] = self._targets_table()
        if span[0] <= t <= span[2]:
            x = (t - span[0]) / span[1]
            i = round(x)
            if abs(x - i) < 1e-9:
                return self.__dict__["_table"][i]
        c, v = self.ipm.sample(t)
        a = self.ipm.sample_acc(t)
        dz, dv, da = self._dip(t)
        c[2] -= dz
        v[2] -= dv
        a[2] -= da
        oc, ov, oa = self._offset(t)
        return np.array([c + oc, v + ov, a + oa])

    def _targets_table(self) -> np.ndarray:
        """(N, 3, 3) :meth:`targets` at the pendulum's N sample times, in one pass."""
        ipm = self.ipm
        ipm.sample_acc(float(ipm.time[0]))  # makes ipm._acc, the sampled accelerations
        table = np.stack([ipm.com, ipm.com_vel, ipm._acc], axis=1)
        s = ipm.time - self.t_lift
        if self.v_offset is not None:
            tau = self.offset_tau_s
            e = np.where(s >= 0.0, np.exp(-np.maximum(s, 0.0) / tau), 1.0)
            on = (s >= 0.0)[:, None]
            vr = self.v_offset
            for row, k in enumerate(_offset_factors(e, tau)):
                table[:, row] += np.where(on, k[:, None] * vr, 0.0)
        T = self.t_contact - self.t_lift
        x = s / T
        # The contact frame (x = 1 up to rounding) still ends the dip's deceleration.
        d = self.dip_m
        if self.dip_profile != "smooth":
            on = x > 0.0
            n = _SINKING_POWER[self.dip_profile]
            dz, dv, da = _sinking_profile(np.where(on, x, 0.0), d, T, n)
            rest = 0.0
        else:
            on = (x > 0.0) & (x < 1.0 + 1e-9)
            dz, dv, da = _dip_profile(x, d, T)
            rest = d * (x >= 1.0)  # held at its depth after the contact
        table[:, 0, 2] -= np.where(on, dz, rest)
        table[:, 1, 2] -= np.where(on, dv, 0.0)
        table[:, 2, 2] -= np.where(on, da, 0.0)
        table.flags.writeable = False
        return table

    def com_target(self, t: float) -> np.ndarray:
        """CoM of the plan at ``t`` (the IPM lowered by the dip)."""
        return self.targets(t)[0].copy()

    def com_velocity(self, t: float) -> np.ndarray:
        return self.targets(t)[1].copy()

    def com_acceleration(self, t: float) -> np.ndarray:
        return self.targets(t)[2].copy()


def _offset_factors(e: float | np.ndarray, tau: float) -> tuple:
    """Factors of the lift-off velocity offset ``v_offset`` in the plan's (CoM, velocity,
    acceleration) with ``e = exp(-(t - t_lift) / tau)`` (floats or arrays)."""
    return tau * (1.0 - e), e, -(e / tau)


def _dip_profile(x: float | np.ndarray, d: float, T: float) -> tuple:
    """(lowering m, its rate m/s, its acceleration m/s^2) of a smoothstep dip of depth ``d``
    (m) over a swing of ``T`` (s) at swing fraction ``x`` (floats or arrays; 0 < x < 1)."""
    return d * x * x * (3.0 - 2.0 * x), d * 6.0 * x * (1.0 - x) / T, d * (6.0 - 12.0 * x) / T**2


def _sinking_profile(x: float | np.ndarray, d: float, T: float, n: int) -> tuple:
    """(lowering m, its rate m/s, its acceleration m/s^2) of a dip sinking into the step:
    ``d x^n`` (m) over a swing of ``T`` s, reaching ``d`` at the contact (``x = 1``) still
    sinking at ``n d / T``, then going on at that speed (a late contact). Floats or arrays,
    ``x >= 0``. ``n = 2`` falls at the constant acceleration ``2 d / T^2``; ``n = 3`` ramps its
    acceleration from 0 at lift-off to ``6 d / T^2``: from a nearly straight stance knee the
    CoM height has no first-order dependence on the knee, and a dip that starts at its full
    acceleration needs ~370 rad/s^2 of knee acceleration there (4.5 m/s^2 from 0.06 rad), the
    ramp at most ~40."""
    xa = np.minimum(x, 1.0)
    late = np.maximum(x - 1.0, 0.0)
    acc = np.where(x < 1.0, n * (n - 1) * d * xa ** (n - 2) / T**2, 0.0)
    if np.ndim(x) == 0:
        xa, late, acc = float(xa), float(late), float(acc)
    return d * xa**n + n * d * late, n * d * xa ** (n - 1) / T, acc


#: Dips that arrive at the contact still sinking (``StepPlan.dip_profile``): the power ``n``
#: of :func:`_sinking_profile`, whose peak acceleration is ``n (n - 1) d / T^2``.
_SINKING_POWER = {"falling": 2, "ramp": 3}


#: Why a contact comes before ``StepConfig.swing_s`` (``StepPlan.swing_cut``, the summary's
#: per-contact ``swing_cut``; the issue's "where the rule's landing point is out of reach, land
#: earlier"): at a later contact the rule's landing is beyond the leg's reach even with the
#: deepest dip of the plan's profile (a smoothstep first; a sinking dip only where no smoothstep
#: contact meets the rule), the stance ankle would roll past its range before it, or the
#: landing would need more swing-ankle roll than its range; or no contact time meets the rule,
#: and the step lands clamped to reach at the shortest swing, which stops the fall soonest (or,
#: nearly within reach along the lean, where the clamped step comes nearest the rule). The
#: reasons are listed latest contact first, each once.
CUT_REACH = "reach"
CUT_STANCE_ROLL = "stance ankle roll"
CUT_SWING_ROLL = "swing ankle roll"
CUT_NO_RULE = "rule beyond reach"


#: The sideways pendulum's pivot stays this far (m) inside the sole's heel and toe.
_PIVOT_INSET_M = 0.02


def plan_step(
    character: Character,
    data: mujoco.MjData,
    com: np.ndarray,
    com_vel: np.ndarray,
    t: float,
    push: Push,
    cfg: StepConfig,
    support: tuple[bool, bool] = (True, True),
    last_swing: str | None = None,
) -> StepPlan:
    """Plan a step from the state held in ``data`` (kinematics and CoM computed) at time ``t``.

    ``last_swing`` is the foot that made the previous contact: a fall that is still mostly along
    the previous step (lateral part below 0.7 of the heading) is caught by the other foot, as
    in running, rather than by lifting the foot that has just landed again."""
    feet = character.feet
    ankle = {s: data.xpos[feet[s].body].copy() for s in "lr"}
    heading = com_vel[:2] if np.linalg.norm(com_vel[:2]) > 0.05 else np.asarray(push.force_world)
    left_axis = data.xmat[feet["l"].body].reshape(3, 3)[:2, 1]
    h_unit = heading / max(float(np.linalg.norm(heading[:2])), 1e-9)
    lateral = 0.3 if last_swing is None else 0.7
    # A sideways fall (the swing leg chosen by its side): the step is aimed at the capture point.
    sideways = abs(float(h_unit[:2] @ left_axis)) > lateral
    if all(support):
        swing = choose_swing_leg(heading, ankle["l"], ankle["r"], com[:2], left_axis, lateral)
        if cfg.run_past_landed_foot and swing == last_swing:
            swing = _past_the_landed_foot(character, data, com, com_vel, ankle, swing)
    else:  # only the planted foot can be the stance
        swing = "r" if support[0] else "l"
    dt = float(character.model.opt.timestep)
    n_min = round(cfg.min_swing_s / dt)
    n_max = round(cfg.swing_s / dt)
    pendulum = _Pendulums(character, data, com, com_vel, t, push, cfg, ankle, sideways)
    stance = "r" if swing == "l" else "l"
    R_st, ipm, i_roll = pendulum(stance)
    if cfg.closing_steps and sideways and all(support) and swing == last_swing and i_roll < n_min:
        # A further sideways step with the foot that has just landed: the other foot, left far
        # behind, would be the stance, its ankle already out of roll for even the shortest
        # swing (the CoM has moved across to the landed foot). The trailing foot steps instead,
        # toward the landed one (never crossing it), which is the stance: a closing step.
        R_alt, ipm_alt, i_alt = pendulum(swing)
        if i_alt >= n_min:
            swing, stance = stance, swing
            R_st, ipm, i_roll = R_alt, ipm_alt, i_alt
    aim_capture = cfg.land_toward_capture and sideways
    # A backward fall (toward the stance heel, which is short) is aimed there too.
    backward = float(h_unit[:2] @ R_st[:2, 0]) < 0.0
    aim_capture = aim_capture or (cfg.backward_toward_capture and backward)
    land = _Landing.of(character, data, cfg, ipm, ankle, swing, stance, R_st, com, com_vel,
                       aim_capture)  # fmt: skip
    top = min(n_max, max(i_roll, n_min))  # the latest contact sample the stance roll allows
    profile = "smooth"
    chosen, cut = land.meeting_rule(profile, top, n_min, n_max)
    model = character.model
    knee = float(data.qpos[model.jnt_qposadr[model.joint(f"knee_{stance}").id]])
    # Sinking into the step: at constant acceleration from a bent stance knee, with the
    # acceleration rising from zero from a nearly straight one; only along the lean (a step
    # aimed at the capture point loses the pendulum the longer it swings, and a deeper dip
    # lets it swing longer).
    sinking = () if cfg.fall_dip_acc <= 0.0 or aim_capture else (
        ("falling",) if knee >= cfg.fall_min_knee_rad else ("ramp",))  # fmt: skip
    if chosen is None and sinking:
        profile = sinking[0]
        chosen, cut = land.meeting_rule(profile, top, n_min, n_max)
    shortfall = 0.0
    if chosen is None:  # no contact time lets the rule's landing be reached
        chosen, profile, shortfall = land.clamped_to_reach(top, n_min, sinking)
        cut = [CUT_NO_RULE] if chosen[0] < n_max else []
    i, dip, target, th, al, ok, note = chosen
    hip_c = land.hip_at(i, dip)
    target, notes = land.fitted(target, hip_c)
    if notes:
        ok = False
        note = "; ".join(([note] if note else []) + notes)
    assert within_reach(target, hip_c, land.reach + REACH_SLACK_M), (
        f"landing {np.linalg.norm(target - hip_c):.3f} m from the {swing} hip, beyond its "
        f"reach of {land.reach:.3f} m"
    )
    site_off = R_st @ character.model.site_pos[feet[swing].site]
    return StepPlan(
        stance=stance,
        swing=swing,
        t_lift=t,
        t_contact=float(ipm.time[i]),
        ipm=ipm,
        dip_m=float(dip),
        landing_ankle=target,
        landing_site=np.array([*(target[:2] + site_off[:2]), 0.0]),
        theta_plan=float(th),
        alpha_plan=float(al),
        ratio_met=bool(ok),
        note=note,
        shortfall_m=float(shortfall),
        swing_cut=", ".join(cut) if i < n_max else "",
        dip_profile=profile,
        v_offset=land.v_off,
        offset_tau_s=cfg.offset_tau_s,
        aim_capture=aim_capture,
        foot_offset=land.off,
    )


def _past_the_landed_foot(
    character: Character,
    data: mujoco.MjData,
    com: np.ndarray,
    com_vel: np.ndarray,
    ankle: dict[str, np.ndarray],
    swing: str,
) -> str:
    """The swing leg when the one chosen, ``swing``, has just landed (``run_past_landed_foot``):
    it steps again only when the capture point is beyond its outer side; past its toe or heel
    (a diagonal fall), the other foot steps."""
    R_l = data.xmat[character.feet[swing].body].reshape(3, 3)
    cp = capture_point(com, com_vel)
    d = cp - ankle[swing][:2]
    outward = float(d @ R_l[:2, 1]) * (1.0 if swing == "l" else -1.0)
    if abs(float(d @ R_l[:2, 0])) > outward:
        return "r" if swing == "l" else "l"
    return swing


@dataclass
class _Pendulums:
    """The stance leg's pendulum of a plan, for either foot as the stance (``__call__``)."""

    character: Character
    data: mujoco.MjData
    com: np.ndarray
    com_vel: np.ndarray
    t: float
    push: Push
    cfg: StepConfig
    ankle: dict[str, np.ndarray]
    sideways: bool

    def pivot_of(self, stance: str) -> np.ndarray:
        """The pendulum's pivot: the stance ankle, or at a sideways step the point of the
        stance sole's long axis under the CoM (``side_pivot_under_com``)."""
        a = self.ankle[stance]
        if not (self.cfg.side_pivot_under_com and self.sideways):
            return a
        foot = self.character.feet[stance]
        fwd = self.data.xmat[foot.body].reshape(3, 3)[:2, 0]
        fwd = fwd / max(float(np.linalg.norm(fwd)), 1e-9)
        cx = foot.corners_body[:, 0]
        s = float(fwd @ (self.com[:2] - a[:2]))
        s = min(max(s, float(cx.min()) + _PIVOT_INSET_M), float(cx.max()) - _PIVOT_INSET_M)
        return a + np.array([s * fwd[0], s * fwd[1], 0.0])

    def __call__(self, stance: str) -> tuple[np.ndarray, IPMTrajectory, int]:
        """(stance foot rotation, pendulum about its pivot, last contact sample its roll
        allows). The pendulum is simulated past the longest swing by the time the contact may
        come late, so the plan goes on falling (rather than stopping) while a late foot is still
        descending. The stance ankle's roll follows the stance leg's sideways tilt: the contact
        must come while the roll is still inside its range, with room to stop it (paper: the
        IPM's lean must stay one the stance foot can support; a flat foot cannot roll onto its
        edge here)."""
        ch, cfg = self.character, self.cfg
        R = self.data.xmat[ch.feet[stance].body].reshape(3, 3)
        p = simulate_ipm(self.pivot_of(stance), self.com, self.com_vel, ch.total_mass, self.t,
                         cfg.swing_s + cfg.max_late_s, self.push.force_at)  # fmt: skip
        return R, p, _last_contact_within_roll(ch, self.data, self.com, p, stance, R, cfg)


def _dip_limit(cfg: StepConfig, T: float, profile: str) -> float:
    """Deepest dip (m) over a swing of ``T`` s with the named profile: its peak acceleration at
    ``max_dip_acc`` (smoothstep, ``6 d / T^2``) or ``fall_dip_acc``."""
    if profile == "smooth":
        return min(cfg.max_dip_m, cfg.max_dip_acc * T * T / 6.0)
    n = _SINKING_POWER[profile]
    return min(cfg.max_dip_m, cfg.fall_dip_acc * T * T / (n * (n - 1)))


#: A contact chosen by the planner: ``(sample, dip m, landing ankle, theta, alpha, whether it
#: meets the rule, note)``.
_Chosen = tuple[int, float, np.ndarray, float, float, bool, str]


@dataclass
class _Landing:
    """Where the swing foot can land, for one pendulum (world frame, m): the rule's landing
    for the pendulum's CoM at a contact sample, lowered by a dip, within the leg's reach
    from the swing hip (carried with the CoM) and the ankles' roll ranges, off the stance
    leg's side."""

    cfg: StepConfig
    ipm: IPMTrajectory
    com: np.ndarray  # the CoM now
    hip: np.ndarray  # the swing hip now
    reach: float
    ankle_h: float  # the swing ankle's height
    #: The landing is for the swing foot's point at the pivot's offset from the stance ankle:
    #: its ankle is that far from where the rule puts that point.
    off: np.ndarray
    swing: str
    left_axis: np.ndarray  # the stance sole's left axis (world xy)
    roll_sw: "_SwingRoll"
    aim_capture: bool
    v_off: np.ndarray | None  # the lift-off velocity the rigid pendulum drops

    @classmethod
    def of(
        cls,
        character: Character,
        data: mujoco.MjData,
        cfg: StepConfig,
        ipm: IPMTrajectory,
        ankle: dict[str, np.ndarray],
        swing: str,
        stance: str,
        R_st: np.ndarray,
        com: np.ndarray,
        com_vel: np.ndarray,
        aim_capture: bool,
    ) -> "_Landing":
        off = ipm.pivot - ankle[stance]
        off[2] = 0.0
        hip = data.xpos[character.body_id(f"thigh_{swing}")].copy()
        v_off = np.asarray(com_vel, float) - ipm.com_vel[0] if cfg.offset_tau_s > 0 else None
        # The swing foot lands flat, so its ankle roll must take the swing leg's sideways tilt
        # at the landing point: a wide side step needs more roll than the ankle has.
        roll_sw = _SwingRoll(character, data, swing, R_st, hip, cfg.roll_margin_rad)
        return cls(cfg, ipm, com, hip, cfg.reach_fraction * character.skeleton.leg_length(swing),
                   float(ankle[swing][2]), off, swing, R_st[:2, 1], roll_sw, aim_capture,
                   v_off)  # fmt: skip

    def aim(self, i: int, c_d: np.ndarray) -> np.ndarray | None:
        """Where the step is aimed at sample ``i`` with the CoM at ``c_d``: the capture point,
        or None (the lean)."""
        if not self.aim_capture:
            return None
        ipm = self.ipm
        v = ipm.com_vel[i] + (self.v_off if self.v_off is not None else 0.0) * math.exp(
            -float(ipm.time[i] - ipm.time[0]) / self.cfg.offset_tau_s
        )
        return capture_point(c_d, v)

    def rule(self, i: int, dip: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """``(CoM, landing ankle, theta, alpha)`` of the rule at sample ``i`` with the CoM
        lowered by ``dip``."""
        c_d = self.ipm.com[i] - np.array([0.0, 0.0, dip])
        target, th, al = landing_ankle(c_d, self.ipm.pivot, self.cfg.alpha_ratio, self.ankle_h,
                                       self.aim(i, c_d))  # fmt: skip
        return c_d, target - self.off, th, al

    def hip_at(self, i: int, dip: float) -> np.ndarray:
        """The swing hip at sample ``i`` with the CoM lowered by ``dip``."""
        return self.hip + (self.ipm.com[i] - np.array([0.0, 0.0, dip]) - self.com)

    def fitted(self, target: np.ndarray, hip_c: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """The landing narrowed to the swing ankle's roll range and kept off the stance leg's
        side, with the notes saying which (none: unchanged)."""
        target, notes = target.copy(), []
        xy, moved = self.roll_sw.clamp(target, hip_c)
        if moved:
            target[:2] = xy
            notes.append("landing narrowed to the swing ankle's roll range")
        xy, moved = keep_on_side(target[:2], self.ipm.pivot[:2], self.left_axis, self.swing,
                                 self.cfg.min_width_m)  # fmt: skip
        if moved:
            target[:2] = xy
            notes.append("landing moved to avoid crossing the stance leg")
        return target, notes

    def meeting_rule(
        self, profile: str, top: int, n_min: int, n_max: int
    ) -> tuple[_Chosen | None, list[str]]:
        """The latest contact sample from ``top`` down to ``n_min`` at which the rule's landing
        is within reach (with a dip of the named profile) and fits the swing ankle's roll, and
        why each later sample up to ``n_max`` (``swing_s``) was not taken (``CUT_*``)."""
        cut = [CUT_STANCE_ROLL] if top < n_max else []
        reach, ipm = self.reach, self.ipm
        for i in range(top, n_min - 1, -1):
            dip = 0.0
            for _ in range(4):  # landing point and dip depend on each other
                _, target, th, al = self.rule(i, dip)
                hip_c = self.hip_at(i, dip)
                need = target - hip_c
                horiz2 = float(need[:2] @ need[:2])
                if horiz2 >= reach**2:
                    dip = np.inf
                    break
                # Lower the hip until the ankle is within reach.
                dip = max(0.0, dip + (-need[2]) - np.sqrt(reach**2 - horiz2) + 1e-3)
            T = float(ipm.time[i] - ipm.time[0])
            if dip > _dip_limit(self.cfg, T, profile):
                why = CUT_REACH
            elif not self.roll_sw.fits(target, hip_c):
                why = CUT_SWING_ROLL
            else:
                return (i, dip, target, th, al, True, ""), cut
            if why not in cut:
                cut.append(why)
        return None, cut

    def clamped_to_reach(
        self, top: int, n_min: int, sinking: tuple[str, ...]
    ) -> tuple[_Chosen, str, float]:
        """Where no contact time lets the rule's landing be reached: ``(the contact, its dip
        profile, shortfall m)``. The step lands at the reach limit, at the contact time (and
        dip) whose clamped landing comes nearest the rule (the largest alpha/theta below r).
        The shortfall is how much longer than the leg the rule's landing is at best (over every
        contact time, with the deepest dip allowed there): the evidence that the rule cannot be
        met."""
        cfg, ipm, reach = self.cfg, self.ipm, self.reach
        shortfall = np.inf
        best, first = None, None
        for j in range(n_min, top + 1):
            T = float(ipm.time[j] - ipm.time[0])
            for prof in ("smooth", *sinking):
                dip_j = _dip_limit(cfg, T, prof)
                c_d, tgt, th_j, al_j = self.rule(j, dip_j)
                hip_c = self.hip_at(j, dip_j)
                shortfall = min(shortfall, float(np.linalg.norm(tgt - hip_c)) - reach)
                vert = hip_c[2] - self.ankle_h
                horiz = np.sqrt(max(reach**2 - vert**2, 0.0))
                dxy = tgt[:2] - hip_c[:2]
                if float(np.linalg.norm(dxy)) > horiz:
                    tgt[:2] = hip_c[:2] + dxy / max(float(np.linalg.norm(dxy)), 1e-9) * horiz
                ratio_j = tilt(c_d - self.fitted(tgt, hip_c)[0] - self.off) / max(th_j, 1e-9)
                cand = (ratio_j, (j, dip_j, tgt, th_j, al_j, False, ""), prof)
                if first is None and prof == "smooth":
                    first = cand
                if best is None or ratio_j > best[0] + 1e-9:
                    best = cand
        # Nearly within reach, a step along the lean lands when the clamped step is nearest
        # the rule. Far beyond it the rule's timing means nothing, and a step aimed at the
        # capture point (sideways, backward) loses the pendulum the longer it swings: the
        # shortest swing stops the fall soonest.
        wait = shortfall <= cfg.near_reach_m and not self.aim_capture
        _, chosen, profile = best if wait else first
        why = "landing clamped to leg reach"
        if shortfall <= 0.0:  # some contact time was within reach: the roll ranges ruled it out
            why += " (the rule's landings within reach need more ankle roll)"
        return (*chosen[:6], why), profile, float(shortfall)


def ankle_roll(
    character: Character, data: mujoco.MjData, side: str
) -> tuple[int, float, float, float]:
    """``(joint id, angle, lower, upper)`` (rad) of the ``side`` ankle's roll joint
    (``ankle_<side>_x``) in ``data``."""
    m = character.model
    jid = m.joint(f"ankle_{side}_x").id
    lo, hi = (float(x) for x in m.jnt_range[jid])
    return jid, float(data.qpos[m.jnt_qposadr[jid]]), lo, hi


class _SwingRoll:
    """The swing ankle's roll (rad) when the swing foot lands flat at a point.

    The swing sole keeps the stance sole's attitude (flat), so its roll joint (axis along the
    foot's +X) turns by the change of the swing leg's sideways tilt, ankle to hip, measured in
    the stance foot's frame: ``q = q0 + sgn (tilt(hip_c - ankle) - tilt(hip - ankle_0))``, the
    same model as the stance ankle's (:func:`_last_contact_within_roll`). The landing fits if
    ``q`` is ``margin`` (rad) inside the ankle's range."""

    def __init__(self, character: Character, data: mujoco.MjData, swing: str, R_st: np.ndarray,
                 hip: np.ndarray, margin: float):  # fmt: skip
        jid, self.q0, lo, hi = ankle_roll(character, data, swing)
        foot = character.feet[swing].body
        R_sw = data.xmat[foot].reshape(3, 3)
        self.sgn = 1.0 if float(data.xaxis[jid] @ R_sw[:, 0]) >= 0.0 else -1.0
        self.y, self.z = R_st[:, 1].copy(), R_st[:, 2].copy()
        self.tilt0 = self._tilt(np.asarray(hip, float) - data.xpos[foot])
        self.lo, self.hi = lo + margin, hi - margin

    def _tilt(self, leg: np.ndarray) -> float:
        return math.atan2(float(leg @ self.y), float(leg @ self.z))

    def roll(self, ankle: np.ndarray, hip_c: np.ndarray) -> float:
        """Predicted roll (rad) for the ankle at ``ankle`` and the swing hip at ``hip_c``."""
        return self.q0 + self.sgn * (self._tilt(np.asarray(hip_c) - ankle) - self.tilt0)

    def fits(self, ankle: np.ndarray, hip_c: np.ndarray) -> bool:
        return self.lo <= self.roll(ankle, hip_c) <= self.hi

    def clamp(self, ankle: np.ndarray, hip_c: np.ndarray) -> tuple[np.ndarray, bool]:
        """The landing point moved along the stance foot's lateral axis until the roll fits
        (its forward part kept). Returns (point xy, moved)."""
        q = self.roll(ankle, hip_c)
        if self.lo <= q <= self.hi:
            return np.asarray(ankle, float)[:2].copy(), False
        q_t = min(max(q, self.lo), self.hi)
        tilt = self.tilt0 + self.sgn * (q_t - self.q0)
        leg = np.asarray(hip_c, float) - ankle
        # Keep the leg's height along the foot's z; put the ankle at that tilt from the hip.
        dy = float(leg @ self.z) * math.tan(tilt) - float(leg @ self.y)
        return np.asarray(ankle, float)[:2] - dy * self.y[:2], True


def _last_contact_within_roll(
    character: Character,
    data: mujoco.MjData,
    com: np.ndarray,
    ipm: IPMTrajectory,
    stance: str,
    R_st: np.ndarray,
    cfg: StepConfig,
) -> int:
    """Index of the last IPM sample at which the stance ankle's predicted roll (plus the
    distance to stop it at ``roll_stop_acc``) is still ``roll_margin_rad`` inside its range.

    With the pelvis upright the stance leg (ankle to hip) tilts sideways as the CoM moves: the
    hip follows the CoM at the offset it has now, so the leg's tilt toward the stance foot's +Y
    at CoM ``c`` is ``atan2((c - o - ankle) . y, (c - o - ankle) . z)``, ``o = com - hip``; the
    roll joint (axis along the foot's +X, in the foot body) turns by that tilt's change."""
    jid, q0, lo, hi = ankle_roll(character, data, stance)
    axis = data.xaxis[jid]
    sgn = 1.0 if float(axis @ R_st[:, 0]) >= 0.0 else -1.0
    hip = data.xpos[character.body_id(f"thigh_{stance}")]
    leg = ipm.com - (com - hip) - data.xpos[character.feet[stance].body]
    y = R_st[:, 1]
    tilt_y = np.arctan2(leg @ y, leg[:, 2])
    q = q0 + sgn * (tilt_y - tilt_y[0])
    dt = float(ipm.time[1] - ipm.time[0]) if len(ipm.time) > 1 else 0.01
    w = np.gradient(q, dt) if len(q) > 1 else np.zeros(1)
    stop = w * np.abs(w) / (2.0 * cfg.roll_stop_acc)  # signed stopping distance
    reach_q = q + stop
    ok = (reach_q <= hi - cfg.roll_margin_rad) & (reach_q >= lo + cfg.roll_margin_rad)
    ok[0] = True
    bad = np.flatnonzero(~ok)
    return int(bad[0] - 1) if len(bad) else len(q) - 1
