"""Balance by stepping (paper Sections 3-5): IPM plan, lower body by IK, upper body by the QP.

Pipeline of :func:`simulate_stepping` (dt = 0.01 s, world frame Z up, SI units):

1. **Feet planted first.** The feet-planted :func:`~.simulate.simulate` runs; ``auto`` timing steps
   from its ``needs_step`` frame (the capture-point prediction; from the frame its capture point
   first left the feet, ``step_at_first_exit``), but never before the reaction delay;
   ``immediate`` steps right after the delay (paper Fig. 9). The prediction runs on past the
   simulated time (``predict_s`` after the push ends), and so does a double-support phase
   whose capture point is outside the feet as the time ends, until it is decided: a run's frames
   are the start of a longer run's (up to a stand-up or closing step, which starts only with
   the time left to finish it).
2. **Plan** (:mod:`.ipm`, :mod:`.swing`). Swing leg from the fall direction; the stance ankle is
   the pendulum's pivot (at a sideways step the point of its sole under the CoM,
   ``side_pivot_under_com``); the pendulum is forward-simulated (push included) for the swing
   time; the landing ankle follows from ``alpha_c = r theta_c``. The contact comes while the stance
   ankle's predicted roll is inside its range, and the landing is one the swing ankle's roll
   can meet with the sole flat (else earlier, or narrowed). A sideways step is aimed at the
   capture point at contact (``land_toward_capture``), and so is a backward one
   (``backward_toward_capture``: the heel is short). The stepping leg must reach: the CoM is
   lowered (stance knee bends) by the dip the swing hip needs, up to ``max_dip_m``, arriving at
   rest (smoothstep); if that is not enough the foot lands earlier; if no contact time is within
   reach so, a step along the lean sinks into the step (still sinking at the contact,
   ``fall_dip_acc``: at constant acceleration from a bent stance knee, with the acceleration
   rising from zero from a nearly straight one); if even that cannot reach, the foot lands at
   the reach limit (the ratio is then not met, and more steps follow): after the shortest
   swing, or, when the rule's landing is within ``near_reach_m`` of reach along the lean, at the
   contact time whose clamped step comes nearest the rule.
3. **Single support, each frame.** One QP over all joint accelerations (paper eq. 11-15): the stance
   sole stays on its anchor, the ZMP stays in the stance foot's polygon, the contact is unilateral
   and within friction, its twist within what the sole's friction holds (``bound_twist``: the
   contact wrench cone's twist faces, handed to the QP lazily), joint bounds hold (the light swing
   leg gets a larger acceleration bound, ``swing_max_joint_acc``, and the arms, which carry the
   swing leg's yaw momentum, ``arm_max_joint_acc``). The lower-body kinematics of Section 4 are
   weighted acceleration-level IK rows: the swing sole on its B-spline (position-level rows at the
   predicted next pose), the CoM on the (dipped) IPM, the pelvis upright; the upper body returns to
   the reference posture at low weight, so its redundancy keeps the ZMP in the foot. While the ratio
   rule is met, the landing point is corrected each frame for the CoM the body will really have at
   contact, at the frame the contact will come
   (:meth:`.single_support.SingleSupportController._contact_time`).
   Touchdown: hard rows keep every swing-sole corner at ``z' >= rho z`` (never below the ground,
   descent slowing geometrically near it), and once the sole is within ``touchdown_height_m`` it
   closes on the landing point at no more than ``touchdown_catch_up_mps``, levels, descends at that
   rate to a hover height just above ``touch_tol_m`` and is put down in the frame whose alpha/theta
   comes nearest r (``contact_by_ratio``, in one frame to ``final_descent_ratio`` of the hover; a
   step clamped to reach: the planned frame). Contact is declared once the swing sole is on the
   ground (within ``touch_tol_m``) and at rest (corners slower than ``touch_speed_mps``) in the
   second half of the swing, never while it is in the air, so planting it does not demand a
   one-frame stop the joints and ground cannot supply. Joint accelerations are bounded so every
   joint can still stop before its range limit (:func:`.position_contact.braking_bounds`). The
   plan's rigid pendulum drops the radial part of the lift-off velocity; the CoM target keeps
   that difference, decaying (``offset_tau_s``).
4. **Contact.** The after-contact spring model (stiffness ``k_b``,
   :func:`~.ipm.simulate_spring_contact`) gives the impact the landing leg absorbs (its peak force
   and compression are reported, and the landing QP's CoM height follows the model's until the
   impact is absorbed); the whole-body motion then continues in double support, re-planted where
   the feet are, with a reference pose that is upright over the new support (IK within the joint
   ranges: both soles fixed, CoM over their midpoint, pelvis upright, standing upper body). First
   :class:`.landing.LandingController` brakes the CoM (capture point driven to the middle of the
   support, height held, pelvis upright), then, once the body is nearly still over that middle
   (``settle_offset_m``), the feet-planted controller settles it. If the capture point leaves the
   new support for ``capture_horizon_s`` (or no valid motion exists, or the body sinks below 60 %
   of its standing height while it is out), another step starts from the frame it left; a fall
   still mostly along the previous step is caught by the other foot (running steps), and a further
   sideways step whose stance ankle has no roll left is made by the far foot, closing toward the
   landed one (``closing_steps``). The recovery reference also raises the CoM toward the standing
   height as far as the stance allows. Throughout, single support included, the neck levels
   the head (``BalanceConfig.head_righting``, :mod:`.head_righting`). Holding it straight on the
   thorax in single support, as before, let the head go with a bending trunk: up to 62 deg from
   the vertical over the strategy map's stepped pushes (77 deg at the diagonals), 42 (54)
   levelled, 35 (50) with the rate tracked as below; the census's pushes with at most four
   steps keep every contact's ratio and lean gap verdict (docs/measured.md, *The head*). Feet
   planted, from each landing on and in the stand-up step the neck also tracks the levelling
   reference's rate (:class:`.head_righting.NeckRate`):
   the posture PD alone lagged it, and a straightening trunk threw the head back. Not in a
   balance step's swing (:class:`.single_support.SingleSupportController`).

Modules, one idea each: :mod:`.step_config` (the parameters), :mod:`.step_plan` (step 2),
:mod:`.single_support` (step 3), :mod:`.landing` (step 4), :mod:`.task_qp` (the QP those two
solve each frame), :mod:`.position_contact` (position-level contact rows and the stepping
joint bounds); this module runs them in order and reports the result. Building blocks used
from :mod:`.balance`: ``FeetPlantedController.contact_rows``, ``physics_rows``, ``acc_bounds``,
``weights``, ``hinges``, ``qidx``, and ``null_space``. :mod:`.ik` (damped pseudo-inverse, paper
Fig. 6) gives the upright recovery reference.
"""

import time
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np

from .balance import BalanceConfig, ControlOutput, FeetPlantedController, integrate
from .character import Character
from .errors import FallUnstableError, InvalidInputError, QPInfeasibleError
from .ipm import SpringContact, capture_point, simulate_spring_contact
from .landing import LandingController, recovery_reference, settling_controller
from .motion_file import Motion
from .passive_fall import simulate_fall
from .push import Push
from .simulate import (
    FRAME_KEYS,
    SimulationConfig,
    SimulationResult,
    end_warning,
    peak_angles,
    record_frame,
    simulate,
)
from .single_support import SingleSupportController
from .stand_up import StandUpWatch, plan_stand_up_step, still_after
from .step_config import StepConfig
from .step_plan import StepPlan, plan_step
from .support import support_polygon
from .threads import single_threaded_blas

#: The public entry points (``StepConfig`` and the plan are re-exported: scripts and the add-on
#: import them from here).
__all__ = ["StepConfig", "StepPlan", "plan_step", "simulate_stepping"]


def _sole_speed(
    character: Character, data: mujoco.MjData, q: np.ndarray, v: np.ndarray, side: str
) -> float:
    """Largest sole-corner speed (m/s) of foot ``side`` in state ``(q, v)``."""
    m = character.model
    data.qpos[:] = q
    data.qvel[:] = v
    mujoco.mj_kinematics(m, data)
    mujoco.mj_comPos(m, data)
    foot = character.feet[side]
    R = data.xmat[foot.body].reshape(3, 3)
    jp = np.zeros((3, m.nv))
    speed = 0.0
    for c in foot.corners_body:
        mujoco.mj_jac(m, data, jp, None, data.xpos[foot.body] + R @ c, foot.body)
        speed = max(speed, float(np.linalg.norm(jp @ v)))
    return speed


def _site_height(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray, site: int) -> float:
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    return float(data.site_xpos[site][2])


_KEYS = (*FRAME_KEYS, "support")  # the feet-planted run's series, and which soles are planted


@dataclass
class _PhaseStart:
    """The stepping loop's state where a double-support phase begins (after a contact), kept
    while the stand-up watch is idle at it: a run made again without a stand-up step begun in
    this phase does the same up to here (the watch's ``ready`` only counts), so it resumes here
    instead of from the push."""

    k: int  # the contact's frame; frames 0..k-1 are recorded, each with its controller time
    q: np.ndarray
    v: np.ndarray
    stance: str  # the stance foot of the step whose contact begins the phase
    spring: SpringContact
    anchors: dict
    supports: int  # the watch's double-support phases before this one
    n_contacts: int
    n_stand_ups: int


@dataclass
class _Run:
    """What the stepping loop starts from: the recorded frames (``rec``, ``step_times``), the
    standing pose and CoM height, and either the state where stepping starts (``phase`` None)
    or a double-support phase to resume with closing steps allowed from phase ``close_from``.
    The loop appends to its lists."""

    rec: dict[str, list]
    step_times: list[float]
    q: np.ndarray
    v: np.ndarray
    anchors: dict
    stand: np.ndarray
    com_stand: float
    contacts: list[dict[str, Any]]
    stand_ups: list[dict[str, Any]]
    phase: _PhaseStart | None = None
    close_from: int = 0

    def resumed_at(self, phase: _PhaseStart, close_from: int) -> "_Run":
        """This run's start cut back to ``phase`` (recorded lists copied up to it)."""
        rec = {key: val[: phase.k] for key, val in self.rec.items()}
        return _Run(rec, self.step_times[: phase.k], phase.q, phase.v, phase.anchors,
                    self.stand, self.com_stand, self.contacts[: phase.n_contacts],
                    self.stand_ups[: phase.n_stand_ups], phase, close_from)  # fmt: skip


@single_threaded_blas
def simulate_stepping(
    character: Character,
    push: Push,
    config: SimulationConfig | None = None,
    step: StepConfig | None = None,
    initial_qpos: np.ndarray | None = None,
) -> SimulationResult:
    """Simulate a push with stepping allowed; outcome ``balanced``, ``stepped`` or ``fell``."""
    config, step = config or SimulationConfig(), step or StepConfig()
    character.body_id(push.body)
    step.check_reach(character.skeleton)
    start = _feet_planted_start(character, push, config, step, initial_qpos)
    if isinstance(start, SimulationResult):  # no step: the feet-planted run is the answer
        start.summary.update(steps=0, step_lengths_m=[], contacts=[], stand_up_steps=[])
        res = start
    else:
        res = _stepping_from(character, push, config, step, start)
    return _noting_step_config(res, step)


def _feet_planted_start(
    character: Character,
    push: Push,
    config: SimulationConfig,
    step: StepConfig,
    initial_qpos: np.ndarray | None,
) -> SimulationResult | _Run:
    """The feet-planted part: its whole result when no step comes (the caller adds the
    stepping summary's keys), else the frames before the step starts and the state it starts
    from."""
    m = character.model
    dt = float(m.opt.timestep)
    n_total = round(config.total_s / dt) + 1
    k_react = round((push.start_s + config.delay_s) / dt)
    if step.timing == "auto":
        # The prediction runs on past the simulated time (StepConfig.predict_s), so that whether
        # and when the body steps does not depend on it; balanced, it is the run of total_s.
        horizon = push.start_s + push.duration_s + step.predict_s
        pre = simulate(character, push, config, initial_qpos, decide_until_s=horizon)
        if pre.outcome == "balanced":
            return pre
        k_start = int(pre.summary["needs_step_frame"])
        if step.step_at_first_exit:
            k_start = _first_capture_exit(character, pre.motion, config.balance, k_start)
        if max(k_start, k_react) >= n_total:  # the step comes after the simulated time
            res = simulate(character, push, config, initial_qpos)  # the feet-planted motion
            res.summary.setdefault(
                "warning",
                f"the body steps at {max(k_start, k_react) * dt:.2f} s, after the simulated "
                "time (a longer total time shows how it ends)",
            )
            return res
    else:
        k_start = -1
    if k_start < k_react:
        if k_react >= n_total:  # (immediate timing: auto has returned above)
            # The simulation ends before the body can react: no step within it, the
            # feet-planted motion is the whole answer.
            return simulate(character, push, config, initial_qpos)
        # The body cannot step before it reacts: stay feet-planted until the delay has passed.
        cfg_pre = replace(config, total_s=k_react * dt, capture_horizon_s=1e3)
        pre = simulate(character, push, cfg_pre, initial_qpos)
        k_start = int(pre.summary.get("needs_step_frame", k_react))
    k_start = max(0, min(k_start, len(pre.motion.qpos) - 1))
    stand = pre.motion.qpos[0].copy()
    mot = pre.motion
    rec: dict[str, list] = {k: [] for k in _KEYS}
    for k in range(k_start):
        for key, src in (("qpos", mot.qpos), ("qvel", mot.qvel), ("qacc", mot.qacc),
                         ("phase", mot.phase), ("grf", mot.grf), ("zmp", mot.zmp),
                         ("com", mot.com), ("push_force", mot.push_force),
                         ("push_point", mot.push_point), ("body_pos", mot.body_pos),
                         ("body_quat", mot.body_quat)):  # fmt: skip
            rec[key].append(src[k])
        rec["zmp_margin"].append(pre.zmp_margin_m[k])
        rec["cp_margin"].append(np.nan)
        rec["support"].append((True, True))
    first = FeetPlantedController(character, stand, replace(config.balance, delay_s=config.delay_s))
    first.plant(stand)
    return _Run(rec, list(pre.step_times_s[:k_start]), mot.qpos[k_start].copy(),
                mot.qvel[k_start].copy(), dict(first.anchors), stand, float(mot.com[0, 2]),
                [], [])  # fmt: skip


def _stepping_from(
    character: Character,
    push: Push,
    config: SimulationConfig,
    step: StepConfig,
    run: _Run,
) -> SimulationResult:
    """The stepping part, from ``run`` on to the end of the simulated time."""
    m = character.model
    dt = float(m.opt.timestep)
    n_total = round(config.total_s / dt) + 1
    rec, step_times, stand, com_stand = run.rec, run.step_times, run.stand, run.com_stand
    n_look = n_total + round(config.capture_horizon_s / dt) + 2  # see the double-support loop
    q, v, anchors = run.q.copy(), run.v.copy(), dict(run.anchors)
    k = len(rec["qpos"])
    bal = replace(config.balance, delay_s=config.delay_s)
    # After foot contact the legs absorb the landing: joint accelerations of a few hundred rad/s^2
    # (the knee flexing under the impact), more than the feet-planted bound for quiet standing.
    bal_land = replace(bal, max_joint_acc=max(bal.max_joint_acc, step.landing_max_joint_acc))
    contacts, stand_ups = run.contacts, run.stand_ups
    failure: str | None = None
    fail_frame: int | None = None
    data = mujoco.MjData(m)

    def record(out: ControlOutput, dd: mujoco.MjData, support: tuple[bool, bool]) -> None:
        record_frame(rec, q, v, out, dd)
        rec["support"].append(support)

    support = (True, True)
    # The stand-up step after a lunge (StepConfig.stand_up_step); if it goes wrong the run is
    # made again without it (``abandoned`` says why), from the phase it began in.
    watch = None
    if step.stand_up_step:
        begun = run.phase.supports if run.phase is not None else 0
        watch = StandUpWatch(character, step, com_stand, dt, run.close_from, begun)
    phases: list[_PhaseStart] = []  # where each double-support phase began, the watch idle
    resume = run.phase
    abandoned: str | None = None
    try:
        while k < n_total and failure is None and abandoned is None:
            standing_up = watch is not None and watch.state == "lift"
            if not standing_up and len(contacts) >= step.max_steps:
                failure, fail_frame = f"still not balanced after {step.max_steps} steps", k
                break
            if resume is None:
                # -- plan and swing -------------------------------------------------------------
                data.qpos[:] = q
                data.qvel[:] = v
                mujoco.mj_fwdPosition(m, data)
                jc = np.zeros((3, m.nv))
                mujoco.mj_jacSubtreeCom(m, data, jc, 1)
                com, vcom = data.subtree_com[1].copy(), jc @ v
                last = contacts[-1]["swing"] if contacts else None
                if standing_up:
                    plan = plan_stand_up_step(character, data, com, vcom, k * dt, watch.stance,
                                              stand, step, bal, watch.closing)  # fmt: skip
                    watch.state = "swing"
                else:
                    plan = plan_step(character, data, com, vcom, k * dt, push, step, support, last)
                lift_ankle = data.xpos[character.feet[plan.swing].body].copy()
                ss = SingleSupportController(character, q, stand, plan, bal, step, anchors,
                                             neck_feed_forward=standing_up)  # fmt: skip
                sup = (plan.stance == "l", plan.stance == "r")
                k_lift = k
                k_plan = k + round((plan.t_contact - plan.t_lift) / dt)
                k_late = k_plan + round(step.max_late_s / dt)
                sw_site = character.feet[plan.swing].site
                try:
                    while k < n_total:
                        if (
                            2 * (k - k_lift) >= k_plan - k_lift
                            and _site_height(m, data, q, sw_site) <= step.touch_tol_m
                            and _sole_speed(character, data, q, v, plan.swing)
                            <= step.touch_speed_mps
                        ):
                            break  # the swing sole is on the ground and at rest: foot contact
                        if k >= k_late:
                            up_mm = _site_height(m, data, q, sw_site) * 1e3
                            if up_mm > step.touch_tol_m * 1e3:
                                why = f"still {up_mm:.1f} mm above the ground"
                            else:  # down, but its sole not at rest
                                speed = _sole_speed(character, data, q, v, plan.swing)
                                why = f"on the ground but its sole moving at {speed:.2f} m/s"
                            raise QPInfeasibleError(
                                f"swing foot {why} {step.max_late_s:.2f} s after the planned "
                                "contact"
                            )
                        t0 = time.perf_counter()
                        out = ss.step(q, v, k * dt, push)
                        step_times.append(time.perf_counter() - t0)
                        record(out, ss.base.dyn.data, sup)
                        q, v = integrate(m, q, v, out.qacc, dt)
                        k += 1
                except QPInfeasibleError as err:
                    failure, fail_frame = f"no physically valid single-support motion ({err})", k
                    break
                if k >= n_total:
                    break
                k_contact, stance = k, plan.stance
                # -- contact --------------------------------------------------------------------
                data.qpos[:] = q
                data.qvel[:] = v
                mujoco.mj_fwdPosition(m, data)
                mujoco.mj_jacSubtreeCom(m, data, jc, 1)
                com, vcom = data.subtree_com[1].copy(), jc @ v
                feet = character.feet
                st_ank = data.xpos[feet[plan.stance].body].copy()
                sw_ank = data.xpos[feet[plan.swing].body].copy()
                theta_c, alpha_c = plan.contact_angles(com, st_ank, sw_ank)
                theta_ipm = float(plan.ipm.theta()[min(k_contact - round(plan.t_lift / dt),
                                                        len(plan.ipm.time) - 1)])  # fmt: skip
                spring = simulate_spring_contact(st_ank, sw_ank, com, vcom, character.total_mass,
                                                 step.leg_stiffness)  # fmt: skip
                step_length = round(float(np.linalg.norm(sw_ank[:2] - lift_ankle[:2])), 4)
                if watch is not None and watch.state == "swing":
                    watch.state = "done"
                    stand_ups.append({"frame": k, "time_s": round(k * dt, 3), "lift_frame": k_lift,
                                      "swing": plan.swing, "step_length_m": step_length,
                                      "swing_s": round(plan.t_contact - plan.t_lift, 3),
                                      "closing": watch.closing})  # fmt: skip
                else:
                    contacts.append({
                        "frame": k, "time_s": round(k * dt, 3), "lift_frame": k_lift,
                        "swing": plan.swing,
                        "theta_c": round(theta_c, 5), "alpha_c": round(alpha_c, 5),
                        "ratio": round(alpha_c / theta_c, 4) if theta_c > 1e-6 else None,
                        "theta_ipm": round(theta_ipm, 5),
                        "lean_gap": round(abs(theta_c - theta_ipm) / max(theta_ipm, 1e-6), 4),
                        "step_length_m": step_length,
                        "swing_s": round(plan.t_contact - plan.t_lift, 3),
                        "swing_cut": plan.swing_cut,
                        "dip_m": round(plan.dip_m, 4),
                        "dip_profile": plan.dip_profile,
                        "ratio_met": plan.ratio_met, "rule_shortfall_m": round(plan.shortfall_m, 4),
                        "note": plan.note, "soft_ik_frames": ss.soft_frames,
                        "spring_peak_force_n": round(spring.max_force_n, 1),
                        "spring_compression_m": round(spring.max_compression_m, 4),
                    })  # fmt: skip
            else:  # a run made again: from the phase where it began
                stance, spring, k_contact, resume = resume.stance, resume.spring, resume.k, None
            if watch is not None and watch.state == "idle":
                phases.append(_PhaseStart(k, q.copy(), v.copy(), stance, spring, dict(anchors),
                                          watch.supports, len(contacts), len(stand_ups)))  # fmt: skip
            # -- double support and recovery ----------------------------------------------------
            # The stance sole stays on its anchor, the landed one is planted where it is. First
            # brake the CoM (a QP with CoM tasks), then settle with the feet-planted controller
            # once the body is nearly still over the support.
            ref = recovery_reference(character, q, stand, step.stand_up_weight)
            held = {stance: anchors[stance]}
            if step.brake_after_landing:
                braking, ds = LandingController(character, q, ref, bal_land, step, held,
                                                spring, k * dt), None  # fmt: skip
                anchors = dict(braking.base.anchors)
            else:
                braking, ds = None, settling_controller(character, q, ref, bal_land, step, held)
                anchors = dict(ds.anchors)
            settled = 0
            support = (True, True)
            exit_frame: int | None = None
            redo = False
            lift = False  # the stand-up step's foot lifts at this frame
            if watch is not None:
                watch.new_support()
            # With the capture point outside the feet as the simulated time ends, the loop runs
            # on until that is decided (it comes back, or it has been out capture_horizon_s and
            # the body steps from where it left): a run's frames do not depend on its length.
            while (k < n_total or (exit_frame is not None and k < n_look)) and not lift:
                t0 = time.perf_counter()
                ctrl = braking if braking is not None else ds
                try:
                    out = ctrl.step(q, v, k * dt, push)
                except QPInfeasibleError:
                    exit_frame = k if exit_frame is None else exit_frame
                    redo = True
                    break
                step_times.append(time.perf_counter() - t0)
                record(out, ctrl.base.dyn.data if ctrl is braking else ds.dyn.data, support)
                shifting = watch is not None and watch.state == "shift"
                if shifting:  # the weight moving onto the stand-up step's stance foot
                    lift = watch.lift_due(braking)
                    if not lift and watch.timed_out(k):
                        abandoned = "the weight shift onto the stance foot stalled"
                        break
                elif braking is not None:
                    speed = float(np.linalg.norm(braking.base.dyn.com_velocity()))
                    off = float(np.linalg.norm(braking.base.dyn.com_world[:2] - braking.centre))
                    settled = settled + 1 if (speed < step.settle_speed_mps and
                                              out.capture_margin > 0.02 and
                                              off < step.settle_offset_m) else 0  # fmt: skip
                    if settled >= 5:
                        braking = None
                        ref = recovery_reference(character, q, stand, step.stand_up_weight)
                        ds = settling_controller(character, q, ref, bal_land, step, anchors)
                if watch is not None and watch.state == "idle":
                    dyn = braking.base.dyn if braking is not None else ds.dyn
                    if watch.ready(dyn, out.capture_margin, ref, (n_total - k) * dt):
                        # A closing step can start right after the contact: the landing leg
                        # goes on absorbing the impact (the spring's height) during the shift.
                        braking = watch.start(q, ref, bal_land, anchors, k, dyn, spring,
                                              k_contact * dt)  # fmt: skip
                if out.capture_margin < 0.0:
                    if exit_frame is None:
                        exit_frame = k
                    elif (k - exit_frame) * dt > config.capture_horizon_s:
                        redo = True
                        break
                else:
                    exit_frame = None
                if rec["com"][-1][2] < 0.6 * com_stand:
                    if exit_frame is not None:  # the capture point had left: step from there
                        redo = True
                        break
                    failure, fail_frame = "CoM fell below 60 % of standing height", k
                    break
                q, v = integrate(m, q, v, out.qacc, dt)
                k += 1
            if watch is not None and watch.state != "idle" and watch.state != "lift":
                # Once the stand-up step has begun, nothing else may follow it.
                if redo or failure is not None:
                    abandoned = failure or "the capture point left the feet after it"
            if redo and failure is None and abandoned is None:
                # Another step, from the frame the capture point left the new support.
                exit_frame = max(exit_frame, contacts[-1]["frame"])
                if exit_frame < len(rec["qpos"]):
                    q, v = rec["qpos"][exit_frame].copy(), rec["qvel"][exit_frame].copy()
                    for key in _KEYS:
                        del rec[key][exit_frame:]
                    del step_times[exit_frame:]
                    k = exit_frame
                # else: no valid double-support frame at all; (q, v) is the contact state.
    except InvalidInputError:
        raise
    except (ArithmeticError, AssertionError, LookupError, RuntimeError, ValueError) as err:
        # Never a crash: an unexpected error ends the motion as a fall that says what happened
        # (every frame recorded before it is complete and valid). Its first line only: Qhull's
        # errors, for one, run to a hundred lines of diagnostics.
        first = (str(err).strip().splitlines() or [""])[0]
        failure = f"stepping controller error ({type(err).__name__}: {first})"
        fail_frame = k

    if watch is not None and abandoned is None:
        if watch.state in ("shift", "lift", "swing"):  # fell in it, or the run ended in it
            abandoned = failure or "the simulated time ended during it"
        elif watch.k_shift >= 0 and failure is not None:
            abandoned = failure
        elif stand_ups:  # the body must be still after it, as the criterion reads it
            abandoned = still_after(rec["com"], stand_ups[-1]["frame"], dt)
    if abandoned is not None:
        # A closing step that goes wrong is dropped alone: the run made again may close the
        # stance after a later contact, or stand up from a lunge (the paper's subjects 1 and
        # 3, Fig. 7: a wide first stance, a lunge after the third step).
        closing = watch is not None and watch.closing
        again = run.resumed_at(phases[-1], watch.supports + 1 if closing else 0)
        without = step if closing else replace(step, stand_up_step=False)
        res = _stepping_from(character, push, config, without, again)
        t_up = watch.k_shift * dt if watch is not None else 0.0
        kind = "closing" if closing else "stand-up"
        note = f"{kind} step from {t_up:.2f} s abandoned: {abandoned}"
        earlier = res.summary.get("stand_up_note")
        res.summary["stand_up_note"] = f"{note}; {earlier}" if earlier else note
        return res
    for key in _KEYS:  # the frames looked at past the simulated time
        del rec[key][n_total:]
    del step_times[n_total:]
    late = None
    if failure is not None and fail_frame is not None and fail_frame >= n_total:
        # (only an unexpected error can end the look past the end; it is not within the run)
        late = f"the controllers gave up at {fail_frame * dt:.2f} s, after the simulated time"
        failure, fail_frame = None, None
    outcome = "fell" if failure is not None else "stepped"
    fall_note = None
    if failure is not None and step.passive_fall:
        fall_note = _append_fall(character, rec, q, v, fail_frame, push, n_total, dt)
    res = _result(character, push, config, rec, step_times, outcome, failure, fail_frame,
                  contacts, stand_ups)  # fmt: skip
    if fall_note is not None:
        res.summary["fall_note"] = fall_note
    if late is not None:
        res.summary["warning"] = late
    return res


def _append_fall(
    character: Character,
    rec: dict[str, list],
    q: np.ndarray,
    v: np.ndarray,
    fail_frame: int,
    push: Push,
    n_total: int,
    dt: float,
) -> str | None:
    """Append to ``rec`` the passive fall (:mod:`.passive_fall`, phase ``fall``) from where the
    controllers gave up to the end of the simulated time. ``(q, v)`` is the state of frame
    ``fail_frame``; when that frame is already recorded (the CoM below 60 %), its acceleration
    carries the state one frame on. Returns why no fall was
    appended when MuJoCo's integration of it went unstable (the motion then ends as before)."""
    n = len(rec["qpos"])
    if n > fail_frame:
        q, v = integrate(character.model, q, v, rec["qacc"][-1], dt)
    if n >= n_total:
        return None
    try:
        fall = simulate_fall(character, q, v, n * dt, n_total - n, push)
    except FallUnstableError as err:
        return str(err)  # the motion ends where the controllers gave up, as without the fall
    nan3 = np.full(3, np.nan)
    for k in range(n_total - n):
        for key, val in (("qpos", fall.qpos[k]), ("qvel", fall.qvel[k]), ("qacc", fall.qacc[k]),
                         ("phase", "fall"), ("grf", fall.contact_force[k]), ("zmp", nan3),
                         ("zmp_margin", np.nan), ("cp_margin", np.nan), ("com", fall.com[k]),
                         ("push_force", fall.push_force[k]), ("push_point", fall.push_point[k]),
                         ("body_pos", fall.body_pos[k]), ("body_quat", fall.body_quat[k]),
                         ("support", (False, False))):  # fmt: skip
            rec[key].append(val)
    return None


def _noting_step_config(result: SimulationResult, step: StepConfig) -> SimulationResult:
    """``result`` with the stepping parameters asked for in its summary (``step_config``:
    ``timing``, ``alpha_ratio``, ``leg_stiffness`` N/m, ``stand_up_step``, ``passive_fall``), so
    a motion file says how it was made (the result's summary is its motion's: one dict; a
    stand-up step dropped is in ``stand_up_note``)."""
    result.summary["step_config"] = {"timing": step.timing, "alpha_ratio": step.alpha_ratio,
                                     "leg_stiffness": step.leg_stiffness,
                                     "stand_up_step": step.stand_up_step,
                                     "passive_fall": step.passive_fall}  # fmt: skip
    return result


def _first_capture_exit(
    character: Character, motion: Motion, balance: BalanceConfig, k_last: int
) -> int:
    """First frame of a feet-planted ``motion`` (that ended ``needs_step`` at ``k_last``) at
    which the capture point is outside the two feet's support polygon.

    The feet-planted run may pull the capture point back inside several times (bending at the
    hips, swinging the arms) before it leaves for good; a person who has to step anyway steps
    when it first leaves, not after folding at the hips."""
    m = character.model
    d = mujoco.MjData(m)
    jc = np.zeros((3, m.nv))
    for k in range(min(k_last, len(motion.qpos) - 1) + 1):
        d.qpos[:] = motion.qpos[k]
        d.qvel[:] = motion.qvel[k]
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_jacSubtreeCom(m, d, jc, 1)
        com, vcom = d.subtree_com[1], jc @ motion.qvel[k]
        cp = capture_point(com, vcom)
        poly = support_polygon(character, d, (True, True), balance.support_front_fraction)
        if poly.signed_distance(cp) < 0.0:
            return k
    return k_last


def _result(
    character: Character,
    push: Push,
    config: SimulationConfig,
    rec: dict[str, list],
    step_times: list[float],
    outcome: str,
    failure: str | None,
    fail_frame: int | None,
    contacts: list[dict[str, Any]],
    stand_ups: list[dict[str, Any]] | None = None,
) -> SimulationResult:
    n = len(rec["qpos"])
    arr = {k: np.asarray(rec[k]) for k in _KEYS}
    motion = Motion(
        time=np.arange(n) * float(character.model.opt.timestep),
        qpos=arr["qpos"], qvel=arr["qvel"], qacc=arr["qacc"], model_xml=character.xml,
        dof_names=list(character.dof_names), body_names=list(character.body_names),
        body_pos=arr["body_pos"], body_quat=arr["body_quat"], push_force=arr["push_force"],
        push_point=arr["push_point"], phase=arr["phase"].astype(str),
        support=arr["support"].astype(bool), com=arr["com"], zmp=arr["zmp"], grf=arr["grf"],
    )  # fmt: skip
    st = np.asarray(step_times)
    is_step = motion.phase == "step"
    s: dict[str, Any] = {
        "outcome": outcome,
        "strategies": list(dict.fromkeys(motion.phase.tolist())),
        "min_zmp_margin_m": round(float(np.nanmin(arr["zmp_margin"])), 5)
        if np.any(np.isfinite(arr["zmp_margin"])) else None,
        "steps": len(contacts),
        "step_lengths_m": [c["step_length_m"] for c in contacts],
        "contacts": contacts,
        "stand_up_steps": stand_ups or [],
        "qp_frames": int(np.sum(motion.phase == "qp")),
        "step_frames": int(np.sum(is_step)),
        "duration_s": round(float(motion.time[-1]), 3) if n else 0.0,
        "push": push.summary(),
        "peak_angles_deg": {k: round(v, 2) for k, v in peak_angles(character, motion.qpos).items()},
        "controller_time_s": round(float(st.sum()), 5),
        "step_time_median_us": round(float(np.median(st) * 1e6), 1) if len(st) else None,
        "stepping_time_median_us": round(float(np.median(st[is_step[: len(st)]]) * 1e6), 1)
        if np.any(is_step[: len(st)]) else None,
        "qp_solver": config.balance.qp_solver,
    }  # fmt: skip
    if failure is not None:
        s["reason"] = failure
        s["fell_frame"] = int(fail_frame) if fail_frame is not None else n - 1
    elif (warning := end_warning(arr["cp_margin"], motion.phase)) is not None:
        s["warning"] = warning
    if n > 1:
        s["final_com_speed_mps"] = round(float(np.linalg.norm(motion.com[-1] - motion.com[-2])
                                               / motion.dt), 4)  # fmt: skip
        s["final_com_height_ratio"] = round(float(motion.com[-1, 2] / motion.com[0, 2]), 4)
    motion.summary = s
    return SimulationResult(motion, outcome, s, st, arr["zmp_margin"])
