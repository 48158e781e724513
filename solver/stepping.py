"""Balance by stepping (paper Sections 3-5): IPM plan, lower body by IK, upper body by the QP.

Pipeline of :func:`simulate_stepping` (dt = 0.01 s, world frame Z up, SI units):

1. **Feet planted first.** The feet-planted :func:`~.simulate.simulate` runs; ``auto`` timing steps
   from its ``needs_step`` frame (the capture-point prediction), but never before the reaction
   delay; ``immediate`` steps right after the delay (paper Fig. 9).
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
   contact, at the frame the contact will come (:meth:`SingleSupportController._contact_time`).
   Touchdown: hard rows keep every swing-sole corner at ``z' >= rho z`` (never below the ground,
   descent slowing geometrically near it), and once the sole is within ``touchdown_height_m`` it
   closes on the landing point at no more than ``touchdown_catch_up_mps``, levels, descends at that
   rate to a hover height just above ``touch_tol_m`` and is put down in the frame whose alpha/theta
   comes nearest r (``contact_by_ratio``, in one frame to ``final_descent_ratio`` of the hover; a
   step clamped to reach: the planned frame). Contact is declared once the swing sole is on the
   ground (within ``touch_tol_m``) and at rest (corners slower than ``touch_speed_mps``) in the
   second half of the swing, never while it is in the air, so planting it does not demand a
   one-frame stop the joints and ground cannot supply. Joint accelerations are bounded so every
   joint can still stop before its range limit (:func:`braking_bounds`). The plan's rigid pendulum
   drops the radial part of the lift-off velocity; the CoM target keeps that difference, decaying
   (``offset_tau_s``).
4. **Contact.** The after-contact spring model (stiffness ``k_b``, :func:`~.ipm.simulate_spring_contact`)
   gives the impact the landing leg absorbs (its peak force and compression are reported, and
   the landing QP's CoM height follows the model's until the impact is absorbed); the
   whole-body motion then continues in double support, re-planted where the feet are, with a
   reference pose that is upright over the new support (IK within the joint ranges: both soles
   fixed, CoM over their midpoint, pelvis upright, standing upper body). First
   :class:`LandingController` brakes the CoM (capture point driven to the middle of the
   support, height held, pelvis upright), then, once the body is nearly still over that middle
   (``settle_offset_m``), the feet-planted controller settles it. If the capture point leaves
   the new support for ``capture_horizon_s`` (or no valid motion exists, or the body sinks
   below 60 % of its standing height while it is out), another step starts from the frame it
   left; a fall still mostly along the previous step is caught by the other foot (running
   steps), and a further sideways step whose stance ankle has no roll left is made by the far
   foot, closing toward the landed one (``closing_steps``). The recovery reference also raises
   the CoM toward the standing height as far as the stance allows. From the landing on the neck
   levels the head (``BalanceConfig.head_righting``, :mod:`.head_righting`); single support holds
   it straight on the thorax, as the head's motion would move the CoM by a few mm, about a
   frame's worth of alpha/theta at contact.

Building blocks used from :mod:`.balance`: ``FeetPlantedController.contact_rows``,
``physics_rows``, ``acc_bounds``, ``weights``, ``hinges``, ``qidx``, and ``null_space``.
:mod:`.ik` (damped pseudo-inverse, paper Fig. 6) gives the upright recovery reference.
"""

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Literal

import mujoco
import numpy as np

from . import step_kernels
from .balance import BalanceConfig, ControlOutput, FeetPlantedController, integrate, null_space
from .character import Character
from .errors import InvalidInputError, QPInfeasibleError
from .ik import IKTask, LegIK, rotation_error
from .ipm import (
    IPMTrajectory,
    SpringContact,
    landing_ankle,
    simulate_ipm,
    simulate_spring_contact,
    tilt,
)
from .lazy_twist import LazyTwistRows
from .motion_file import Motion
from .push import Push
from .qp import EQUALITY, QPProblem, solve_qp, solve_qp_arrays
from .simulate import SimulationConfig, SimulationResult, end_warning, peak_angles, simulate
from .support import support_polygon
from .swing import SwingPath, choose_swing_leg, keep_on_side, within_reach
from .threads import single_threaded_blas

LEGS = ("hip", "knee", "ankle")


@dataclass
class StepConfig:
    """Stepping parameters (SI units).

    Attributes:
        timing: ``"auto"`` (step when feet-planted balance is predicted lost) or ``"immediate"``
            (step right after the reaction delay).
        alpha_ratio: r = alpha_c / theta_c at foot contact (paper Table 1).
        leg_stiffness: k_b of the landing leg's spring (N/m, paper Fig. 4): the CoM height
            after a contact follows the after-contact model with it (:class:`LandingController`).
        swing_s: Swing time from lift-off to contact (s).
        min_swing_s: Shortest swing when landing earlier for reach (s).
        reach_fraction: Longest hip-to-ankle distance as a fraction of the straight leg.
        max_dip_m: How far the CoM may be lowered below the pendulum to let the leg reach (m).
        max_dip_acc: Peak vertical acceleration of that lowering (m/s^2): a dip of d over a
            swing of T that arrives at rest (smoothstep) needs ``6 d / T^2``, and the ground
            cannot pull, so it stays well below g.
        fall_dip_acc: Where no smoothstep dip lets the rule's landing be reached, a step along
            the lean (not aimed at the capture point) may sink into the step, arriving at the
            contact still sinking; the landing leg takes that speed. From a bent stance knee
            (``fall_min_knee_rad``) the body falls into it: the dip at this constant downward
            acceleration (m/s^2, so the ground still carries ``1 - a / g`` of the weight),
            ``d = a T^2 / 2`` (three times the smoothstep's depth at the same peak). Before the
            twist was bounded Fig. 7's third contact (0.23 s swing, 5.6 cm) met the rule so,
            where the smoothstep's 1.7 cm left it 1.8 cm short (alpha/theta 1.03); now a
            smoothstep reaches it there, and no step of the strategy map falls into its step.
            From a nearly straight one the dip ramps: its acceleration rises from 0 to this at
            the contact, ``d = a T^2 / 6``
            (:func:`_sinking_profile` with ``n = 3``; forward 350 N x 0.1 s: 4.4 cm in 0.3 s,
            alpha/theta 1.21, where the smoothstep's 3.7 cm left it 5 mm short, 1.16). 0 off.
        near_reach_m: When no contact time lets the rule's landing be reached, the landing is
            clamped to the leg's reach. If the rule's landing is at best this little (m) beyond
            reach, a step along the lean (not aimed at the capture point) lands at the contact
            time whose clamped step comes nearest the rule (forward 200 N x 0.2 s: 1 mm short,
            alpha/theta 1.217 at a 0.3 s swing, against 0.975 at the shortest); otherwise at
            the shortest swing (``min_swing_s``), which stops the fall soonest. Sideways and
            backward steps always take the shortest: landing later there (backward 550 N x
            0.1 s, 0.3 s) let the CoM leave the IPM by 15 % and the body was still moving 2 s
            after the contact.
        fall_min_knee_rad: Falling into the step needs the stance knee bent at least this much
            (rad) at lift-off; below it the dip ramps. From a nearly straight knee the CoM
            height has no first-order dependence on the knee, so the QP cannot lower it at the
            start of the swing: falling from standing (knee 0.06 rad, forward 250 N x 0.4 s)
            the knee straightened to its range limit instead, the ground force swung between
            0.05 and 4.9 body weights, the foot came down 5 frames after the planned contact
            and the body fell in the next swing.
        clearance_m: Swing-foot lift at mid-swing (m).
        min_width_m: The swing ankle stays this far to its own side of the stance ankle (m):
            along the swing path, at the planned landing and after the late landing correction.
        max_steps: Steps allowed before the outcome is ``fell``.
        swing_max_joint_acc: Acceleration bound of the swing leg's hinges (rad/s^2); a fast
            swing's knee reaches a few hundred (the feet-planted bound is for the loaded body).
        landing_max_joint_acc: The same bound in double support after a contact (rad/s^2).
        path_fraction: The swing path reaches the ground at this fraction of the swing time, so
            the tracked foot (which lags its path a little) is down by the planned contact.
        max_retarget_m: Largest late correction of the landing point during the swing (m).
        max_retarget_run_m: The correction may be larger by the drift the rigid pendulum is
            known to have (the horizontal lift-off velocity it dropped times the swing time), up
            to this (m): at a running step the plan is off by ~10 cm, at a step from standing
            by millimetres (there a larger late correction sideways overreaches the leg).
        touch_tol_m: Foot contact is declared once the swing sole centre is this close to the
            ground (m), never while it is higher: a foot is not planted in the air.
        land_below_m: The swing path ends this far below the ground (m), so the tracked foot
            reaches it with a small downward speed instead of creeping toward it.
        max_late_s: How long after the planned contact the swing may keep descending (s).
        touchdown_ratio: Hard rule on the swing sole's height each frame, ``z' >= rho z``
            (dimensionless, 0..1): never below the ground, and the descent speed decays near it,
            so the foot arrives at ``(1 - rho) touch_tol_m / dt`` or slower instead of being
            stopped by the contact in one frame.
        touchdown_height_m: Below this sole-centre height (m), in the swing's second half, the
            swing foot stops horizontally where it is and levels (high weight on its attitude).
        touch_speed_mps: Foot contact also needs every sole corner slower than this (m/s): the
            contact then removes at most this much velocity in one frame.
        stand_up_weight: IK weight (per m of CoM height error, against 10 on the soles) of the
            recovery reference's CoM height toward the standing height; 0 keeps the crouch.
        brake_at_limits: Bound joint accelerations so every joint can still stop before its
            range limit (:func:`braking_bounds`), in single support and after a landing. Without
            it the single-support QP drives cheap joints (the trunk's side bend with the
            human-like feet-planted weights) into their range at speed, and the frame where they
            arrive has no solution (Fig. 7 fell at 0.68 s).
        roll_margin_rad: The planned contact comes while the stance ankle's predicted roll,
            plus the distance to stop it at ``roll_stop_acc`` (rad/s^2), is this far (rad)
            inside its range (:func:`_last_contact_within_roll`); the swing ankle's roll that a
            flat landing needs (the swing leg's sideways tilt) is kept as far inside its range
            (:class:`_SwingRoll`). Without the swing check a wide side step (left 400 N x 0.1 s:
            0.58 m, swing leg tilted 0.43 rad against the ankle's 0.4) pinned the swing ankle
            at its limit, and levelling the sole at touchdown rolled the body over the stance
            ankle until its QP had no solution.
        brake_after_landing: After each contact, brake the CoM with :class:`LandingController`
            (CoM and pelvis tasks in a whole-body QP) before the feet-planted controller settles
            the body; off, the feet-planted controller takes over at contact.
        settle_speed_mps: The feet-planted controller takes over once the CoM is slower than
            this (m/s) with the capture point inside the support, and within
            ``settle_offset_m`` of the support's middle, for 5 frames.
        settle_offset_m: The handover also needs the CoM horizontally this close (m) to the
            middle of the two soles, where the feet-planted controller's reference pose puts
            it; until then the landing controller goes on. The CoM is first slow where the
            landing's braking stops it, up to ~13 cm from the middle (backward 250 N x 0.2 s).
            Handed over there, the feet-planted controller's PD moved it the rest of the way,
            its ZMP held on the feet's edge by its QP for ~1.3 s, then at up to 0.18 m/s once
            the PD motion was valid again (a lurch 1.8 s after the contact). Handed over
            within 1 cm, its reference is where the body already is.
        offset_tau_s: The pendulum of the plan has a rigid rod, so it drops the radial part of
            the CoM velocity at lift-off; the body cannot (at a running step, lifting off as the
            other foot lands, it is ~0.3 m/s toward the new stance ankle, and tracking the rigid
            pendulum demanded >10 m/s^2 of CoM acceleration in the first frames, the ZMP pinned
            on the toe). The plan's CoM keeps that velocity difference, decaying with this time
            constant (s): the CoM target is the IPM plus ``dv tau (1 - exp(-t / tau))``. 0 off.
        hover_frames: A step whose plan meets the ratio rule has its swing path reach the
            ground this many frames before the planned contact; the foot then hovers just above
            the ground (within ``touch_tol_m / touchdown_ratio``) and is put down in the planned
            contact frame (or, ``contact_by_ratio``, in the frame nearest the rule), so the
            contact frame is known in advance and the landing point is chosen for the CoM of
            that frame (one frame late changes alpha/theta by ~0.07 at a
            running step, against the rule's +-0.02). Not with the ramp dip (``fall_dip_acc``):
            the hip then keeps sinking toward the hovering foot at the end of a nearly straight
            swing leg, which it cannot do at first order, and the CoM stalls above its plan
            (forward 350 N x 0.1 s: alpha/theta 1.265 with the hover, 1.209 without). The
            falling dip keeps it (Fig. 7's third contact before the twist was bounded: 1.189
            with, 1.167 without).
        contact_by_ratio: A rule step's foot is put down, from its hover just above the ground,
            in the frame whose alpha/theta comes nearest ``alpha_ratio`` (the paper's rule read
            as the contact's timing: "foot contact when the stepping angle reaches r theta"),
            rather than in the planned frame. Off, the landing point chosen for the planned
            frame missed the rule wherever the body left the plan: a sideways first step lands
            with its CoM 1-2 cm farther out than planned and alpha/theta was 1.23-1.30 (left
            350-400 N x 0.1 s, 200-250 N x 0.2 s); timed by the ratio it is 1.18-1.20. The
            ratio changes by up to ~0.08 per frame there, which bounds how near it comes.
        land_toward_capture: At a sideways step (the swing leg chosen by the fall's side, see
            :func:`~.swing.choose_swing_leg`) the landing lies at the rule's distance
            ``alpha_c = r theta_c`` but in the direction of the capture point at contact
            (``c + v / omega``, seen from the pendulum's pivot) rather than of the lean. The
            lean is across the stance foot while the CoM may also move along it; stepping along
            the lean put the new foot ahead of where the capture point went, the capture point
            left the two feet behind and the landing could not brake it (left 450 N x 0.1 s
            fell after one step, when the reaction delay still let the body drift backward). A
            forward step keeps the lean's direction (the paper's rule, Fig. 7's 4 steps); a
            backward one, see ``backward_toward_capture``.
        side_pivot_under_com: At a sideways step the pendulum's pivot is the point of the stance
            sole's long axis (through the ankle) under the CoM at lift-off, kept ``2 cm`` inside
            the heel and toe, not the ankle: the flat foot holds its ZMP under the CoM along its
            length, so the body does not fall about the ankle in that direction. The standing
            CoM is ~6 cm ahead of the ankles; about the ankle a purely sideways fall was also a
            forward lean (IPM falling forward, theta inflated) and the rule put the landing
            ankle ~14 cm ahead of the stance ankle (left 250 N x 0.2 s: x +0.087 against
            -0.057), so the swing foot travelled forward, its stop at touchdown (~-500 N along
            x) drove the CoM backward at 0.15-0.18 m/s, and the capture point was behind the
            feet at contact. The landing is for the swing foot's point at the same offset from
            its ankle (its ankle lands level with the stance ankle in a purely sideways fall),
            and the contact's ``theta_c``/``alpha_c`` are measured about those two points.
        backward_toward_capture: A backward step (the fall heading, the CoM velocity at
            lift-off, toward the stance foot's heel) is aimed at the capture point at contact
            in the same way, at the rule's distance. The sole reaches 0.055 m behind the ankle
            and 0.18 m ahead of it (to the ball, ``support_front_fraction``), so a capture point
            the landing ankle misses is still inside the new foot after a forward step, but
            behind its heel after a backward one. And a backward running step (lifting off as
            the other foot lands, the CoM still in front of that foot and about to pass over
            it) has its lean pointing forward, against the fall: backward 200 N x 0.4 s put
            the second foot 0.24 m ahead of the first while the body fell backward at
            0.45 m/s, and fell after two steps. Forward steps keep the lean's direction.
        closing_steps: A further sideways step (a previous contact made, the fall still mostly
            sideways) is by the leg on the fall's side, the foot that has just landed; if the
            other foot, the stance then, has its ankle roll (:func:`_last_contact_within_roll`)
            out of range before even ``min_swing_s``, the trailing foot steps instead, toward
            the landed foot and never across it, with the landed foot as the stance (a closing
            step, as people shuffle sideways). The CoM has by then moved across to the landed
            foot: with the far foot as the stance its leg is tilted to the roll limit at lift-off
            (left 500 N x 0.1 s: +0.400 rad of 0.4) and no single-support motion exists.
        run_past_landed_foot: A further step whose heading picks the foot that has just
            landed (a fall still mostly sideways) is taken by the other foot when the capture
            point is farther past the landed foot's toe or heel than beyond its outer side: a
            diagonal fall carried on past that foot, caught by a running step. Lifting the
            landed foot again left the far foot as the stance, its leg tilted toward its roll
            limit (forward-left 45 deg 200 N x 0.4 s fell in that second swing).
        bound_twist: The stance sole's twist (the ground's moment about the vertical) stays in
            its contact wrench cone (:func:`.wrench_cone.twist_rows`: the QP's octagonal
            friction polygon at the corners of the support rectangle shrunk by the ZMP margin).
            Without it the floor may hold the foot against a twist no sole could: the swing
            leg's yaw momentum then needs nothing from the arms (the unbounded motions of the
            strategy map twisted their soles by up to 530 N m more than friction gives).
            Double support (the landing QP) bounds the two soles' joint twist the same way.
        arm_max_joint_acc: Acceleration bound of the shoulders and elbows in single support
            (rad/s^2; eq. 14's ``max_joint_acc`` elsewhere): with the twist bounded, swinging
            the arms against the swing leg is how the body keeps its yaw momentum, and at
            eq. 14's 80 they were pinned at the bound through most of Fig. 7's swings.
        touchdown_catch_up_mps: Once the swing sole skims the ground (``touchdown_height_m``) it
            goes on closing on the retargeted landing point at no more than this speed (m/s)
            instead of stopping where it is: with the twist bounded the sole arrives a few mm
            short, which moved alpha_c/theta_c by ~0.02 (Fig. 9: 1.176 against 1.188).
        final_descent_ratio: A rule step's hovering sole goes down to this fraction of its
            height in one frame (the touchdown rows allow it in that frame), so the contact
            comes in the frame chosen for the ratio; at ``touchdown_ratio`` the hover had to sit
            within 0.25 mm of the contact tolerance, and the QP's height tracking, looser with
            the twist bounded, put the sole down a frame early or late.
        arm_max_speed: In single support and in the landing QP the shoulders and elbows move
            no faster than this (rad/s; ``inf`` off), a physiological cap: swung at
            ``arm_max_joint_acc`` against the swing leg's yaw momentum they reached 24 rad/s in
            Fig. 7's first step. Capped at 15, Fig. 7 takes a fourth step, with lean gaps of at
            most 3.5 % (6.3 % before), and the running step of forward 400 N x 0.2 s leaves the
            pendulum by 14.5 % (25 %). At 10 two pushes of the census missed the ratio rule.
            Uncapped in the landing QP, the arms braked sideways 350 N x 0.2 s at 23 rad/s;
            capped, it takes a second step.
    """

    timing: Literal["auto", "immediate"] = "auto"
    alpha_ratio: float = 1.20
    leg_stiffness: float = 18.5e3
    swing_s: float = 0.30
    min_swing_s: float = 0.20
    reach_fraction: float = 0.98
    max_dip_m: float = 0.06
    max_dip_acc: float = 2.5
    clearance_m: float = 0.05
    min_width_m: float = 0.10
    max_steps: int = 4
    swing_max_joint_acc: float = 250.0
    landing_max_joint_acc: float = 250.0
    path_fraction: float = 1.0
    max_retarget_m: float = 0.05
    max_retarget_run_m: float = 0.10
    touch_tol_m: float = 5e-4
    land_below_m: float = 0.0
    max_late_s: float = 0.1
    touchdown_ratio: float = 0.4
    touchdown_height_m: float = 0.01
    touch_speed_mps: float = 0.2
    stand_up_weight: float = 0.1
    brake_at_limits: bool = True
    roll_margin_rad: float = 0.05
    roll_stop_acc: float = 80.0
    brake_after_landing: bool = True
    settle_speed_mps: float = 0.1
    settle_offset_m: float = 0.01
    step_at_first_exit: bool = True
    offset_tau_s: float = 0.15
    hover_frames: int = 2
    land_toward_capture: bool = True
    side_pivot_under_com: bool = True
    backward_toward_capture: bool = True
    closing_steps: bool = True
    run_past_landed_foot: bool = True
    contact_by_ratio: bool = True
    fall_dip_acc: float = 4.5
    fall_min_knee_rad: float = 0.2
    near_reach_m: float = 0.01
    bound_twist: bool = True
    arm_max_joint_acc: float = 200.0
    touchdown_catch_up_mps: float = 0.1
    final_descent_ratio: float = 0.2
    arm_max_speed: float = 15.0

    def __post_init__(self) -> None:
        if self.timing not in ("auto", "immediate"):
            raise InvalidInputError(f"step timing must be auto or immediate, got {self.timing!r}")
        for name in ("alpha_ratio", "leg_stiffness", "swing_s", "min_swing_s", "reach_fraction"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise InvalidInputError(f"{name} must be a finite number > 0, got {v}")
        if self.min_swing_s > self.swing_s:
            raise InvalidInputError("min_swing_s must not exceed swing_s")
        if not self.arm_max_speed > 0.0:  # inf (no cap) allowed, NaN not
            raise InvalidInputError(f"arm_max_speed must be > 0 rad/s, got {self.arm_max_speed}")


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


def _offset_factors(e, tau: float) -> tuple:
    """Factors of the lift-off velocity offset ``v_offset`` in the plan's (CoM, velocity,
    acceleration) with ``e = exp(-(t - t_lift) / tau)`` (floats or arrays)."""
    return tau * (1.0 - e), e, -(e / tau)


def _dip_profile(x, d: float, T: float) -> tuple:
    """(lowering m, its rate m/s, its acceleration m/s^2) of a smoothstep dip of depth ``d``
    (m) over a swing of ``T`` (s) at swing fraction ``x`` (floats or arrays; 0 < x < 1)."""
    return d * x * x * (3.0 - 2.0 * x), d * 6.0 * x * (1.0 - x) / T, d * (6.0 - 12.0 * x) / T**2


def _sinking_profile(x, d: float, T: float, n: int) -> tuple:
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


#: The sideways pendulum's pivot stays this far (m) inside the sole's heel and toe.
_PIVOT_INSET_M = 0.02


def upright_with_yaw(xmat: np.ndarray) -> np.ndarray:
    """(3, 3) the upright rotation (Z up) with the heading (yaw about Z) of ``xmat`` (a body's
    world rotation, 9 numbers or 3x3): the target of the pelvis-upright tasks."""
    R = np.asarray(xmat, float).reshape(3, 3)
    yaw = np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _task_posture_weights(
    character: Character, base: FeetPlantedController
) -> tuple[np.ndarray, np.ndarray]:
    """``(upper-body hinges, w_post)`` of a task-QP controller: the posture term's
    weights are the feet-planted ``weights`` on the upper body, 0.01 on the legs (their
    motion comes from the tasks) and 1e-4 on the root."""
    lower = lower_body_dofs(character)[6:]
    upper = np.array([i for i in base.hinges if i not in set(lower.tolist())])
    w = np.zeros(character.nv)
    w[upper] = base.weights[upper]
    w[lower] = 0.01
    w[:6] = 1e-4
    return upper, w


def _frame_rows(base: "PositionContactController", q: np.ndarray, v: np.ndarray, t: float,
                push: Push) -> tuple:  # fmt: skip
    """The start of a task-QP frame at state ``(q, v)``, time ``t``: ``(f_push, push point,
    contact rows Jc, bc at the predicted pose, ground wrench map, generalised push force)``."""
    dyn = base.dyn
    dyn.update(q, v)
    f_push = push.force_at(t)
    p_push = dyn.push_point_world(push)
    qfrc_push = dyn.push_generalized_force(push, f_push, p_push)
    Jc, bc = base.contact_rows()
    return f_push, p_push, Jc, bc, dyn.ground_wrench_map(qfrc_push), qfrc_push


def _leg_dofs(character: Character, side: str) -> list[int]:
    return character.dofs(*(f"{g}_{side}" for g in LEGS))


def lower_body_dofs(character: Character) -> np.ndarray:
    """The lower body's dofs, in order: the free root's six, then both legs' hinges (the IK's
    dofs, :func:`recovery_reference`)."""
    legs = sorted(_leg_dofs(character, "l") + _leg_dofs(character, "r"))
    return np.concatenate([np.arange(6), np.array(legs)])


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
            # The foot that has just landed again: only when the capture point is beyond its
            # outer side. Past its toe or heel (a diagonal fall), the other foot steps.
            R_l = data.xmat[feet[swing].body].reshape(3, 3)
            cp = com[:2] + com_vel[:2] / math.sqrt(9.81 / max(float(com[2]), 1e-3))
            d = cp - ankle[swing][:2]
            outward = float(d @ R_l[:2, 1]) * (1.0 if swing == "l" else -1.0)
            if abs(float(d @ R_l[:2, 0])) > outward:
                swing = "r" if swing == "l" else "l"
    else:  # only the planted foot can be the stance
        swing = "r" if support[0] else "l"
    mass = character.total_mass
    dt = float(character.model.opt.timestep)
    n_min = round(cfg.min_swing_s / dt)
    n_max = round(cfg.swing_s / dt)

    def pivot_of(stance: str) -> np.ndarray:
        """The pendulum's pivot: the stance ankle, or at a sideways step the point of the
        stance sole's long axis under the CoM (``side_pivot_under_com``)."""
        a = ankle[stance]
        if not (cfg.side_pivot_under_com and sideways):
            return a
        fwd = data.xmat[feet[stance].body].reshape(3, 3)[:2, 0]
        fwd = fwd / max(float(np.linalg.norm(fwd)), 1e-9)
        cx = feet[stance].corners_body[:, 0]
        s = float(fwd @ (com[:2] - a[:2]))
        s = min(max(s, float(cx.min()) + _PIVOT_INSET_M), float(cx.max()) - _PIVOT_INSET_M)
        return a + np.array([s * fwd[0], s * fwd[1], 0.0])

    def pendulum(stance: str) -> tuple[np.ndarray, IPMTrajectory, int]:
        """(stance foot rotation, pendulum about its pivot, last contact sample its roll
        allows). The pendulum is simulated past the longest swing by the time the contact may
        come late, so the plan goes on falling (rather than stopping) while a late foot is still
        descending. The stance ankle's roll follows the stance leg's sideways tilt: the contact
        must come while the roll is still inside its range, with room to stop it (paper: the
        IPM's lean must stay one the stance foot can support; a flat foot cannot roll onto its
        edge here)."""
        R = data.xmat[feet[stance].body].reshape(3, 3)
        p = simulate_ipm(pivot_of(stance), com, com_vel, mass, t, cfg.swing_s + cfg.max_late_s,
                         push.force_at)  # fmt: skip
        return R, p, _last_contact_within_roll(character, data, com, p, stance, R, cfg)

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
    pivot = ipm.pivot
    # The landing is for the swing foot's point at the pivot's offset from the stance ankle:
    # its ankle is that far from where the rule puts that point.
    off = pivot - ankle[stance]
    off[2] = 0.0
    left_axis = R_st[:2, 1]
    hip = data.xpos[character.body_id(f"thigh_{swing}")].copy()
    lm = character.skeleton.landmarks
    leg = np.linalg.norm(lm[f"hip_{swing}"] - lm[f"knee_{swing}"]) + np.linalg.norm(
        lm[f"knee_{swing}"] - lm[f"ankle_{swing}"]
    )
    reach = cfg.reach_fraction * leg
    ankle_h = float(ankle[swing][2])
    v_off = np.asarray(com_vel, float) - ipm.com_vel[0] if cfg.offset_tau_s > 0 else None
    # The swing foot lands flat, so its ankle roll must take the swing leg's sideways tilt at
    # the landing point: a wide side step needs more roll than the ankle has.
    roll_sw = _SwingRoll(character, data, swing, R_st, hip, cfg.roll_margin_rad)
    aim_capture = cfg.land_toward_capture and sideways
    # A backward fall (toward the stance heel, which is short) is aimed there too.
    backward = float(h_unit[:2] @ R_st[:2, 0]) < 0.0
    aim_capture = aim_capture or (cfg.backward_toward_capture and backward)

    def aim(ipm: IPMTrajectory, i: int, c_d: np.ndarray) -> np.ndarray | None:
        """Where the step is aimed at sample ``i``: the capture point, or None (the lean)."""
        if not aim_capture:
            return None
        v = ipm.com_vel[i] + (v_off if v_off is not None else 0.0) * math.exp(
            -float(ipm.time[i] - ipm.time[0]) / cfg.offset_tau_s
        )
        return c_d[:2] + v[:2] / math.sqrt(9.81 / max(float(c_d[2]), 1e-3))

    def fitted(target: np.ndarray, hip_c: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """The landing narrowed to the swing ankle's roll range and kept off the stance leg's
        side, with the notes saying which (none: unchanged)."""
        target, notes = target.copy(), []
        xy, moved = roll_sw.clamp(target, hip_c)
        if moved:
            target[:2] = xy
            notes.append("landing narrowed to the swing ankle's roll range")
        xy, moved = keep_on_side(target[:2], pivot[:2], left_axis, swing, cfg.min_width_m)
        if moved:
            target[:2] = xy
            notes.append("landing moved to avoid crossing the stance leg")
        return target, notes

    def dip_limit(T: float, profile: str) -> float:
        """Deepest dip (m) over a swing of ``T`` s with the named profile: its peak
        acceleration at ``max_dip_acc`` (smoothstep, ``6 d / T^2``) or ``fall_dip_acc``."""
        if profile == "smooth":
            return min(cfg.max_dip_m, cfg.max_dip_acc * T * T / 6.0)
        n = _SINKING_POWER[profile]
        return min(cfg.max_dip_m, cfg.fall_dip_acc * T * T / (n * (n - 1)))

    def contact_meeting_rule(profile: str):
        """The latest contact sample at which the rule's landing is within reach (with a dip)
        and fits the swing ankle's roll, as ``(i, dip, target, theta, alpha, True, "")``, or
        None."""
        for i in range(min(n_max, max(i_roll, n_min)), n_min - 1, -1):
            c_c = ipm.com[i]
            dip = 0.0
            for _ in range(4):  # landing point and dip depend on each other
                c_d = c_c - np.array([0.0, 0.0, dip])
                target, th, al = landing_ankle(c_d, pivot, cfg.alpha_ratio, ankle_h,
                                               aim(ipm, i, c_d))  # fmt: skip
                target = target - off
                hip_c = hip + (c_d - com)
                need = target - hip_c
                horiz2 = float(need[:2] @ need[:2])
                if horiz2 >= reach**2:
                    dip = np.inf
                    break
                # Lower the hip until the ankle is within reach.
                dip = max(0.0, dip + (-need[2]) - np.sqrt(reach**2 - horiz2) + 1e-3)
            T = float(ipm.time[i] - ipm.time[0])
            if dip <= dip_limit(T, profile) and roll_sw.fits(target, hip_c):
                return (i, dip, target, th, al, True, "")
        return None

    profile = "smooth"
    chosen = contact_meeting_rule(profile)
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
        chosen = contact_meeting_rule(profile)
    shortfall = 0.0
    if chosen is None:  # no contact time lets the rule's landing be reached
        # Land at the reach limit, at the contact time (and dip) whose clamped landing comes
        # nearest the rule (the largest alpha/theta below r). ``shortfall`` is how much longer
        # than the leg the rule's landing is at best (over every contact time, with the deepest
        # dip allowed there): the evidence that the rule cannot be met.
        shortfall = np.inf
        best, first = None, None
        for j in range(n_min, min(n_max, max(i_roll, n_min)) + 1):
            T = float(ipm.time[j] - ipm.time[0])
            for prof in ("smooth", *sinking):
                dip_j = dip_limit(T, prof)
                c_d = ipm.com[j] - np.array([0.0, 0.0, dip_j])
                tgt, th_j, al_j = landing_ankle(c_d, pivot, cfg.alpha_ratio, ankle_h,
                                                aim(ipm, j, c_d))  # fmt: skip
                tgt = tgt - off
                hip_c = hip + (c_d - com)
                shortfall = min(shortfall, float(np.linalg.norm(tgt - hip_c)) - reach)
                vert = hip_c[2] - ankle_h
                horiz = np.sqrt(max(reach**2 - vert**2, 0.0))
                dxy = tgt[:2] - hip_c[:2]
                if float(np.linalg.norm(dxy)) > horiz:
                    tgt[:2] = hip_c[:2] + dxy / max(float(np.linalg.norm(dxy)), 1e-9) * horiz
                ratio_j = tilt(c_d - fitted(tgt, hip_c)[0] - off) / max(th_j, 1e-9)
                cand = (ratio_j, (j, dip_j, tgt, th_j, al_j, False, ""), prof)
                if first is None and prof == "smooth":
                    first = cand
                if best is None or ratio_j > best[0] + 1e-9:
                    best = cand
        # Nearly within reach, a step along the lean lands when the clamped step is nearest
        # the rule. Far beyond it the rule's timing means nothing, and a step aimed at the
        # capture point (sideways, backward) loses the pendulum the longer it swings: the
        # shortest swing stops the fall soonest.
        wait = shortfall <= cfg.near_reach_m and not aim_capture
        _, chosen, profile = best if wait else first
        why = "landing clamped to leg reach"
        if shortfall <= 0.0:  # some contact time was within reach: the roll ranges ruled it out
            why += " (the rule's landings within reach need more ankle roll)"
        chosen = (*chosen[:6], why)
    i, dip, target, th, al, ok, note = chosen
    hip_c = hip + (ipm.com[i] - np.array([0.0, 0.0, dip]) - com)
    target, notes = fitted(target, hip_c)
    if notes:
        ok = False
        note = "; ".join(([note] if note else []) + notes)
    assert within_reach(target, hip_c, reach + 0.02)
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
        dip_profile=profile,
        v_offset=v_off,
        offset_tau_s=cfg.offset_tau_s,
        aim_capture=aim_capture,
        foot_offset=off,
    )


class _SwingRoll:
    """The swing ankle's roll (rad) when the swing foot lands flat at a point.

    The swing sole keeps the stance sole's attitude (flat), so its roll joint (axis along the
    foot's +X) turns by the change of the swing leg's sideways tilt, ankle to hip, measured in
    the stance foot's frame: ``q = q0 + sgn (tilt(hip_c - ankle) - tilt(hip - ankle_0))``, the
    same model as the stance ankle's (:func:`_last_contact_within_roll`). The landing fits if
    ``q`` is ``margin`` (rad) inside the ankle's range."""

    def __init__(self, character, data, swing: str, R_st: np.ndarray, hip: np.ndarray,
                 margin: float):  # fmt: skip
        m = character.model
        jid = m.joint(f"ankle_{swing}_x").id
        foot = character.feet[swing].body
        R_sw = data.xmat[foot].reshape(3, 3)
        self.sgn = 1.0 if float(data.xaxis[jid] @ R_sw[:, 0]) >= 0.0 else -1.0
        self.y, self.z = R_st[:, 1].copy(), R_st[:, 2].copy()
        self.q0 = float(data.qpos[m.jnt_qposadr[jid]])
        self.tilt0 = self._tilt(np.asarray(hip, float) - data.xpos[foot])
        lo, hi = (float(x) for x in m.jnt_range[jid])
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
    m = character.model
    jid = m.joint(f"ankle_{stance}_x").id
    axis = data.xaxis[jid]
    sgn = 1.0 if float(axis @ R_st[:, 0]) >= 0.0 else -1.0
    q0 = float(data.qpos[m.jnt_qposadr[jid]])
    lo, hi = (float(x) for x in m.jnt_range[jid])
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


def braking_bounds(
    lo: np.ndarray,
    hi: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    amax: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Tighten hinge acceleration bounds ``lo <= qacc <= hi`` so that each joint can still stop
    before its range limit with deceleration ``amax`` (rad/s^2): after the step (semi-implicit
    Euler, ``v' = v + dt a``, ``q' = q + dt v'``) ``v' <= sqrt(2 amax (q_hi - q'))``, likewise at
    ``q_lo``. The one-step range bound alone lets a joint arrive at its limit still moving, and
    stopping it then needs more than ``amax`` in one frame: the QP is infeasible there. Never
    widens a bound; where braking would need more than ``amax``, ``-amax`` (``+amax``) is kept.
    """
    if step_kernels.AVAILABLE:
        lo2, hi2 = np.empty(len(lo)), np.empty(len(lo))
        step_kernels.braking_bounds(lo, hi, q, v, q_lo, q_hi, np.asarray(amax, float), dt, lo2,
                                    hi2)  # fmt: skip
        return lo2, hi2
    ad = amax * dt
    v_up = -ad + np.sqrt(ad * ad + 2.0 * amax * np.maximum(q_hi - q, 0.0))
    v_dn = ad - np.sqrt(ad * ad + 2.0 * amax * np.maximum(q - q_lo, 0.0))
    hi2 = np.minimum(hi, np.maximum((v_up - v) / dt, -amax))
    lo2 = np.maximum(lo, np.minimum((v_dn - v) / dt, amax))
    lo2 = np.minimum(lo2, hi2)
    return lo2, hi2


def speed_bounds(
    lo: np.ndarray,
    hi: np.ndarray,
    pos: np.ndarray,
    v: np.ndarray,
    vmax: float,
    dt: float,
) -> None:
    """Tighten the hinge acceleration bounds ``lo <= qacc <= hi`` in place at hinge positions
    ``pos`` (joint velocities ``v``, rad/s) so that those joints move no faster than ``vmax``
    after the step (``|v + dt a| <= vmax``). Never outside the given bounds: a joint already
    faster slows as fast as they allow."""
    if step_kernels.AVAILABLE:
        step_kernels.speed_bounds(lo, hi, pos, v, vmax, dt)
        return
    h = np.maximum(np.minimum(hi[pos], (vmax - v) / dt), lo[pos])
    lo[pos] = np.minimum(np.maximum(lo[pos], (-vmax - v) / dt), h)
    hi[pos] = h


def _anchor_matrix(rot0) -> np.ndarray:
    """Rotation matrix of a planted-foot anchor (a scipy Rotation or a w x y z quaternion)."""
    if hasattr(rot0, "as_matrix"):
        return rot0.as_matrix()
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(rot0, float))
    return R.reshape(3, 3)


class PositionContactController(FeetPlantedController):
    """Feet-planted controller whose contact rows put each planted sole exactly back on its
    anchor after the semi-implicit Euler step (first order in ``dt^2 qacc``).

    Rows ``J(q_pred) qacc = (anchor - x(q_pred)) / dt^2`` with ``q_pred = q (+) dt qvel`` (the
    pose reached with ``qacc = 0``): the acceleration-level rows with PD drift feedback leave a
    discretisation error ~ dt^2 Jdot qvel per step, which the fast swing makes exceed 1 mm.
    """

    #: Apply :func:`braking_bounds` to the hinge acceleration bounds.
    brake = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._pred = mujoco.MjData(self.character.model)
        self._pred_qpos = self._pred.qpos  # a view (reading the attribute makes a new array)
        self._anchor_list: list = []
        self._rows_buf: tuple = (np.empty((0, self.character.nv)), np.empty(0))
        self._inv_dt2 = 1.0 / self.dt**2
        #: The hinges are exactly the dofs after the free root (the single-support QP's form).
        self.hinges_after_root = bool(np.array_equal(self.hinges, np.arange(6, self.character.nv)))
        self._jp = np.zeros((3, self.character.nv))
        self._jr = np.zeros((3, self.character.nv))

    def acc_bounds(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = super().acc_bounds(q, v)
        if not self.brake:
            return lo, hi
        amax = np.full(len(lo), self.config.max_joint_acc)
        return braking_bounds(lo, hi, q[self.qidx[self.hinges]], v[self.hinges], self.q_lo,
                              self.q_hi, amax, self.dt)  # fmt: skip

    def contact_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Position-level rows at the predicted pose (buffers, valid until the next call)."""
        m, p = self.character.model, self._pred
        q_pred = self._pred_qpos
        q_pred[:] = self.dyn.qpos
        mujoco.mj_integratePos(m, q_pred, self.dyn.qvel, self.dt)
        mujoco.mj_kinematics(m, p)
        mujoco.mj_comPos(m, p)
        # Per planted sole: site, anchor position and rotation matrix, views of the predicted
        # site pose, and the rows' buffers; rebuilt only when an anchor is replaced.
        if self.anchors_changed("position rows"):
            n = len(self.anchors)
            self._rows_buf = (np.empty((6 * n, self.character.nv)), np.empty(6 * n))
            self._anchor_list = [(self.character.feet[s].site, np.asarray(pos0, float),
                                  np.ascontiguousarray(_anchor_matrix(rot0)),
                                  p.site_xpos[self.character.feet[s].site],
                                  p.site_xmat[self.character.feet[s].site])
                                 for s, (pos0, rot0) in self.anchors.items()]  # fmt: skip
        J, b = self._rows_buf
        if step_kernels.AVAILABLE:
            for i, (site, pos0, R0, xpos, xmat) in enumerate(self._anchor_list):
                r = 6 * i
                mujoco.mj_jacSite(m, p, J[r : r + 3], J[r + 3 : r + 6], site)
                step_kernels.pose_rows_rhs(pos0, xpos, R0, xmat, self._inv_dt2, b[r : r + 6])
            return J, b
        for i, (site, pos0, R0, xpos, xmat) in enumerate(self._anchor_list):
            r = 6 * i
            mujoco.mj_jacSite(m, p, J[r : r + 3], J[r + 3 : r + 6], site)
            np.subtract(pos0, xpos, out=b[r : r + 3])
            b[r + 3 : r + 6] = rotation_error(R0, xmat.reshape(3, 3))
        b *= self._inv_dt2
        return J, b


class SingleSupportController:
    """One frame of single support: a whole-body QP over joint accelerations with the
    lower-body kinematic tasks (paper Section 4) as weighted acceleration-level IK rows.

    Hard constraints: the stance sole stays on its anchor (position-level rows), the ground
    reaction keeps its ZMP inside the stance foot's polygon, unilateral and within friction, and
    the joint-range/acceleration bounds (eq. 14). Tasks, highest weight first: the swing sole
    follows its B-spline (position and flat attitude), the CoM follows the (dipped) IPM, the
    pelvis stays upright; the upper body returns to the reference posture at low weight, so it
    is what the QP bends first to keep the ZMP in the foot (paper Section 5).

    Why tasks and not a joint-space IK target held exactly (the paper's scheme: the lower body
    on an IK pose each frame, the upper body by the QP): ``experiments/ik_choice.py`` runs that
    scheme over five pushes' swings. With the pseudo-inverse IK, 44 of its 230 frames have no
    upper-body acceleration that keeps the ground reaction valid: 17 of Fig. 7's 102 and 22
    of forward 400 N x 0.2 s's 50. With mink's IK it is 45. Its legs peak at 280-5900
    rad/s^2 (per push), against the 250 bound here. An earlier version held the IK pose and
    fell back when the QP had no solution; the fallback let the swing foot lag its path and
    land in the air. As weighted rows with PD feedback each task degrades gracefully and
    recovers its error in later frames. Every frame stays valid, at task errors of up to 3 cm
    at the swing sole and 9 cm at the CoM (forward 400 N x 0.2 s).
    """

    #: Task gains (1/s^2) and weights (dimensionless, per row of m/s^2 or rad/s^2). With the
    #: twist bounded (``bound_twist``) the QP gave up the CoM first (at 30, 30 Fig. 7's running
    #: step left its pendulum by 47 %, the CoM 12 cm above its plan, pushing the sole down for
    #: the twist friction that normal force buys); at 90, 40 the lean gaps over the strategy
    #: map's contacts are within 10 % at all but 4 of 65 (16 of 69 unbounded at 30, 30).
    SWING_W, SWING_ROT_W = 30.0, 1.0
    COM_KP, COM_W, COM_Z_W = 100.0, 90.0, 40.0
    #: The swing sole's height row while it skims the ground: it hovers, and goes down, in the
    #: frame the ratio rule picks. At SWING_W the other tasks let it sink onto the ground three
    #: frames early (left 0.4 s x 200 N: alpha/theta 1.348) or stay a frame up (150 N: 1.154).
    TOUCHDOWN_Z_W = 300.0
    #: The pelvis may tilt a little while stepping: at weight 10 its upright task held back
    #: the CoM on the IPM (lean gap 0.10-0.15 at Fig. 7's running steps), at 3 it stays < 0.06.
    PELVIS_KP, PELVIS_W = 200.0, 3.0
    POSTURE_W0 = 6.0

    def __init__(
        self,
        character: Character,
        qpos: np.ndarray,
        qpos_ref: np.ndarray,
        plan: StepPlan,
        balance: BalanceConfig,
        cfg: StepConfig,
        anchors: dict | None = None,
    ):
        self.character = character
        self.plan = plan
        self.cfg = cfg
        planted = (plan.stance == "l", plan.stance == "r")
        self.base = PositionContactController(character, qpos_ref, balance, planted=planted)
        self.base.brake = cfg.brake_at_limits
        self.base.plant(qpos)
        if anchors and plan.stance in anchors:  # the stance foot stays where it was planted
            self.base.anchors[plan.stance] = anchors[plan.stance]
        # plant() leaves the reference pose in dyn.data: read the feet at the current pose.
        self.base.dyn.update(qpos, np.zeros(character.nv))
        d = self.base.dyn.data
        m = character.model
        self.model = m
        self.dt = self.base.dt
        self.qpos_ref = np.asarray(qpos_ref, float)
        self.polygon = support_polygon(character, d, planted, balance.support_front_fraction)
        self._twist = LazyTwistRows.of_soles(character, d, plan.stance, balance, cfg.bound_twist)
        feet = character.feet
        st, sw = feet[plan.stance], feet[plan.swing]
        self.stance_site_pos = np.array(self.base.anchors[plan.stance][0], float)
        self.stance_site_rot = d.site_xmat[st.site].reshape(3, 3).copy()
        self.swing_site = sw.site
        pelvis = character.body_id("pelvis")
        self.pelvis_rot = upright_with_yaw(d.xmat[pelvis])
        self.pelvis = pelvis
        self.upper, self.w_post = _task_posture_weights(character, self.base)
        self.swing_dofs = np.array(_leg_dofs(character, plan.swing))
        self._swing_pos = np.searchsorted(self.base.hinges, self.swing_dofs)
        # Braking deceleration per hinge: the swing leg's own (larger) bound, eq. 14's elsewhere.
        self._brake_amax = np.full(len(self.base.hinges), balance.max_joint_acc)
        self._brake_amax[self._swing_pos] = cfg.swing_max_joint_acc
        # The arms' own bound (they carry much of the swing leg's yaw momentum, bound_twist).
        self._arm_dofs = np.array(character.dofs("shoulder", "elbow"))
        self._arm_pos = np.searchsorted(self.base.hinges, self._arm_dofs)
        self._brake_amax[self._arm_pos] = cfg.arm_max_joint_acc
        # The hinges with their own bound (swing leg, arms): positions, dofs, qpos addresses,
        # ranges and bounds.
        self._own_pos = np.concatenate([self._swing_pos, self._arm_pos])
        self._own_dofs = self.base.hinges[self._own_pos]
        self._own_qadr = self.base.qidx[self._own_dofs]
        self._own_lo = self.base.q_lo[self._own_pos].copy()
        self._own_hi = self.base.q_hi[self._own_pos].copy()
        self._own_amax = self._brake_amax[self._own_pos].copy()
        self.path = SwingPath(
            d.site_xpos[sw.site].copy(),
            plan.landing_site - np.array([0.0, 0.0, cfg.land_below_m]),
            plan.t_lift,
            cfg.path_fraction * (plan.t_contact - plan.t_lift)
            - (
                cfg.hover_frames * character.model.opt.timestep
                if plan.ratio_met and plan.dip_profile != "ramp"
                else 0.0
            ),
            cfg.clearance_m,
            self.stance_site_pos[:2],
            self.stance_site_rot[:2, 1],
            plan.swing,
            cfg.min_width_m,
        )
        nv = m.nv
        self._jr = np.zeros((3, nv))
        self._jp = np.zeros((3, nv))
        self._jdr = np.zeros((3, nv))
        self._T = np.zeros((12, nv))
        self._sw_body = sw.body
        self._sw_corners = np.ascontiguousarray(sw.corners_body)
        # Views the frame reads (MjData arrays never move): task-row blocks, the swing sole at
        # the current and the predicted pose, the pelvis.
        self._T_swing_pos, self._T_swing_rot = self._T[0:3], self._T[3:6]
        self._T_pelvis = self._T[9:12]
        pr = self.base._pred
        self._sole_now = d.site_xpos[sw.site]
        self._pred_sole_pos, self._pred_sole_mat = pr.site_xpos[sw.site], pr.site_xmat[sw.site]
        self._pelvis_pos, self._pelvis_mat = d.xpos[pelvis], d.xmat[pelvis]
        #: The swing foot's body pose, predicted and now: the touchdown rows' inputs.
        self._sw_pose_views = (pr.xpos[sw.body], pr.xmat[sw.body], d.xpos[sw.body],
                               d.xmat[sw.body])  # fmt: skip
        self._pivot = tuple(float(x) for x in plan.ipm.pivot)
        off = plan.foot_offset if plan.foot_offset is not None else np.zeros(3)
        self._foot_off = (float(off[0]), float(off[1]))
        self._land_xy = (float(plan.landing_ankle[0]), float(plan.landing_ankle[1]))
        self._land_z = float(plan.landing_ankle[2])
        self._upper_qadr = self.base.qidx[self.upper]
        self._a_ref = np.zeros(nv)
        # Every frame's swing target at once (one spline evaluation for the whole swing).
        n_frames = round((plan.t_contact - plan.t_lift + cfg.max_late_s) / self.dt) + 3
        self.path.precompute(plan.t_lift + self.dt * np.arange(n_frames))
        self._tt = np.zeros(12)
        self._wt = np.array([self.SWING_W] * 3 + [self.SWING_ROT_W] * 3
                            + [self.COM_W, self.COM_W, self.COM_Z_W] + [self.PELVIS_W] * 3)  # fmt: skip
        self._wt_touchdown = False  # _wt holds the weights off touchdown
        self._t_mid = 0.5 * (plan.t_lift + plan.t_contact)
        # Hover just above the ground until the planned contact, then one frame down to within
        # touch_tol_m: the contact comes at a known frame (the landing point is chosen for the
        # CoM at that frame; one frame of error is ~0.07 in alpha/theta at a running step). At
        # 0.8 touch_tol / touchdown_ratio (1 mm) one frame at touchdown_ratio still ends within
        # touch_tol_m, and the hover sits 0.5 mm clear of it (at 0.6 the QP's height tracking,
        # looser with the twist bounded, let the sole touch a frame early).
        self._h_hover = 0.8 * cfg.touch_tol_m / cfg.touchdown_ratio
        self._z_frames: np.ndarray | None = None  # the path's heights at the frame times
        # The late correction of the landing may be larger by how far the rigid pendulum is
        # known to be off (the horizontal lift-off velocity it dropped, over the swing), up to
        # max_retarget_run_m: a running step lifts off as the other foot lands.
        v_off = plan.v_offset if plan.v_offset is not None else np.zeros(3)
        self._max_shift = min(
            cfg.max_retarget_m + float(np.linalg.norm(v_off[:2])) * (plan.t_contact - plan.t_lift),
            max(cfg.max_retarget_run_m, cfg.max_retarget_m),
        )
        # The corrected landing keeps the plan's side rule (keep_on_side): min_width_m on the
        # swing side of the stance foot, along the stance sole's left axis from the pivot.
        side = 1.0 if plan.swing == "l" else -1.0
        self._side_axis = (side * float(self.stance_site_rot[0, 1]),
                           side * float(self.stance_site_rot[1, 1]))  # fmt: skip
        self._min_width = float(cfg.min_width_m)
        self.soft_frames = 0  # kept for the summary: frames where a task was given up (none)

    def _retarget(self, t: float, com: np.ndarray, vcom: np.ndarray, now: np.ndarray) -> None:
        """Move the landing point so ``alpha_c = r theta_c`` holds for the CoM the body will
        really have at contact: the plan's, offset by the current deviation from it (position
        and velocity, extrapolated to the contact). ``now``: the plan's targets at ``t``."""
        plan = self.plan
        t_c = self._contact_time(t)
        rest = max(t_c - t, 0.0)
        at_c = plan.targets(t_c)
        (ctx, cty, ctz), (vtx, vty, vtz) = now[0].tolist(), now[1].tolist()
        ccx, ccy, ccz = at_c[0].tolist()
        (x, y, z), (vx, vy, vz) = com.tolist(), vcom.tolist()
        cx = ccx + (x - ctx) + (vx - vtx) * rest
        cy = ccy + (y - cty) + (vy - vty) * rest
        cz = ccz + (z - ctz) + (vz - vtz) * rest
        # landing_ankle() for that CoM (in floats: this runs every single-support frame).
        px, py, pz = self._pivot
        rx, ry = cx - px, cy - py
        nrm = math.hypot(rx, ry)
        theta = math.atan2(nrm, cz - pz)
        if plan.aim_capture:  # aimed at the capture point at contact
            v_c = at_c[1].tolist()
            w = math.sqrt(9.81 / max(cz, 1e-3))
            rx = rx + (v_c[0] + vx - vtx) / w
            ry = ry + (v_c[1] + vy - vty) / w
            nrm = math.hypot(rx, ry)
        ux, uy = (rx / nrm, ry / nrm) if nrm > 1e-9 else (1.0, 0.0)
        reach = (cz - self._land_z) * math.tan(self.cfg.alpha_ratio * theta)
        dx = cx + reach * ux - self._foot_off[0] - self._land_xy[0]
        dy = cy + reach * uy - self._foot_off[1] - self._land_xy[1]
        n = math.hypot(dx, dy)
        k = self._max_shift / n if n > self._max_shift else 1.0
        dx, dy = dx * k, dy * k
        # Never across the stance foot: a late correction toward a CoM falling past the stance
        # leg took a landing to 1.5 cm beside it, the soles overlapping (heading 298 deg,
        # 208 N x 0.3 s at the thorax).
        ux, uy = self._side_axis
        short = self._min_width - ((self._land_xy[0] + dx - px) * ux
                                   + (self._land_xy[1] + dy - py) * uy)  # fmt: skip
        if short > 0.0:
            dx, dy = dx + short * ux, dy + short * uy
        shift = self.path.shift
        shift[0], shift[1] = dx, dy

    def _contact_time(self, t: float) -> float:
        """When the swing sole will be declared down (s), by following its height frame by frame
        from now as :meth:`step` commands it: along the path's height (never faster than the
        touchdown rule ``z' >= rho z``), then in the touchdown phase down at that rate to the
        hover height, held there until the frame before the planned contact, and dropped
        within ``touch_tol_m`` (at the latest the time limit)."""
        plan, cfg, dt = self.plan, self.cfg, self.dt
        h = float(self._sole_now[2])
        tol = cfg.touch_tol_m
        t_end = plan.t_contact + cfg.max_late_s
        if step_kernels.AVAILABLE:
            if self._z_frames is None:  # the plan is this controller's for its lifetime
                n = round((t_end - plan.t_lift) / dt) + 2
                self._z_frames = np.array([self.path._at(plan.t_lift + k * dt)[2]
                                           for k in range(n)])  # fmt: skip
            return step_kernels.contact_time(
                h, t, dt, plan.t_lift, self._z_frames, t_end, tol, self._t_mid,
                cfg.touchdown_height_m, plan.t_contact, cfg.touchdown_ratio, self._h_hover,
            )  # fmt: skip
        tk = t
        while tk < t_end - 1e-9:
            if h <= tol and tk >= self._t_mid - 1e-9:
                return tk
            h = self._next_height(tk, h, float(self.path._at(tk + dt)[2]))
            tk += dt
        return t_end

    def _next_height(self, t: float, h: float, h_path: float) -> float:
        """Sole-centre height (m) commanded for ``t + dt`` from height ``h`` at ``t``."""
        cfg = self.cfg
        rho = cfg.touchdown_ratio
        if h < cfg.touchdown_height_m and t >= self._t_mid - 1e-9:
            if t + self.dt >= self.plan.t_contact - 1e-9:
                return rho * h
            return max(rho * h, self._h_hover)
        return max(h_path, rho * h)

    def _height_by_rule(
        self, t: float, h: float, com: np.ndarray, vcom: np.ndarray
    ) -> tuple[float, bool]:
        """``(height, down)``: the sole-centre height (m) commanded for ``t + dt`` in the
        touchdown phase of a rule step (``contact_by_ratio``), and whether that is the final
        descent. The sole hovers until the frame whose alpha/theta (the CoM carried on at its
        velocity, the landed ankle where the sole is now) comes nearest ``r``, then goes down
        to ``final_descent_ratio`` of its height (the contact is declared the frame it
        arrives). The ratio falls as the CoM moves toward the landing point, so a ratio already
        below ``r`` puts it down at once; at the latest it goes down ``max_late_s`` after the
        planned contact."""
        cfg, plan = self.cfg, self.plan
        rho = cfg.touchdown_ratio
        d = self.base.dyn.data
        st = d.xpos[self.character.feet[plan.stance].body]
        sw = d.xpos[self.character.feet[plan.swing].body].copy()
        sw[2] = plan.landing_ankle[2]  # the ankle as it will be with the sole down
        r = cfg.alpha_ratio

        def ratio(c):
            th, al = plan.contact_angles(c, st, sw)
            return al / th if th > 1e-6 else np.inf

        now, nxt = ratio(com + vcom * self.dt), ratio(com + 2.0 * vcom * self.dt)
        late = t + self.dt >= self.plan.t_contact + cfg.max_late_s - 2.0 * self.dt
        if late or now <= r or abs(now - r) <= abs(nxt - r):
            return cfg.final_descent_ratio * h, True
        return max(rho * h, self._h_hover), False

    def _ground_rows(self, wmap, qfrc_push: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``G a <= g``: the stance sole's ground reaction rows (``physics_rows``) followed by
        the swing sole's touchdown rows, at the head of the lazy twist rows' buffer (reused
        frame after frame), which also takes the frame's rows for the twist."""
        k = len(self._sw_corners)
        G, g = self._twist.ground_rows(self.base, self.polygon, wmap, qfrc_push, extra=k)
        self._touchdown_rows(G[len(g) - k :], g[len(g) - k :])
        return G, g

    def _touchdown_rows(self, rows: np.ndarray, lims: np.ndarray) -> None:
        """Fill ``rows qacc <= lims`` with ``z' >= rho z`` for each swing sole corner:
        ``z' = z(q_pred) + dt^2 J_z qacc`` at the predicted pose (computed by
        ``contact_rows``), ``z`` its height now (m). On all four corners, so the sole also
        arrives flat, not rotating onto its heel or toe.

        One body Jacobian serves the four corners: a point ``x + r`` of the foot moves with
        ``v_z = v_x,z + w_x r_y - w_y r_x``."""
        m, pr = self.model, self.base._pred
        b, corners = self._sw_body, self._sw_corners
        jp, jr = self._jp, self._jr
        mujoco.mj_jacBody(m, pr, jp, jr, b)
        if step_kernels.AVAILABLE:
            step_kernels.touchdown_rows(jp, jr, *self._sw_pose_views, corners,
                                        self.cfg.touchdown_ratio, self.dt, rows, lims)  # fmt: skip
        else:
            z_now = self._corner_heights()
            r = corners @ pr.xmat[b].reshape(3, 3).T  # corners relative to the origin
            np.multiply(r[:, 1:2], jr[0], out=rows)
            rows -= r[:, 0:1] * jr[1]
            rows += jp[2]
            rows *= -(self.dt**2)
            lims[:] = pr.xpos[b][2] + r[:, 2] - self.cfg.touchdown_ratio * np.maximum(z_now, 0.0)

    def _corner_heights(self) -> np.ndarray:
        """Heights (m) of the swing sole's corners now (the last ``step`` state)."""
        d, b = self.base.dyn.data, self._sw_body
        return d.xpos[b][2] + self._sw_corners @ d.xmat[b][6:9]

    def swing_height(self) -> float:
        """Height (m) of the swing sole centre above the ground in the last ``step`` state."""
        return float(self.base.dyn.data.site_xpos[self.swing_site][2])

    def step(self, q: np.ndarray, v: np.ndarray, t: float, push: Push) -> ControlOutput:
        """Accelerations for state ``(q, v)`` at time ``t`` (s)."""
        base, m = self.base, self.model
        dyn = base.dyn
        d = dyn.data
        f_push, p_push, Jc, bc, wmap, qfrc_push = _frame_rows(base, q, v, t, push)
        G, g = self._ground_rows(wmap, qfrc_push)
        # With braking on, the bounds are braked once below, with the swing leg's own amax
        # (braking twice gives the same bounds).
        braking = self.cfg.brake_at_limits
        lo, hi = FeetPlantedController.acc_bounds(base, q, v) if braking else base.acc_bounds(q, v)
        # Task rows T a = tt with weights wt (preallocated, filled in place).
        T, tt, wt = self._T, self._tt, self._wt
        # Swing sole: on its B-spline and flat at the next frame (position-level rows at the
        # predicted pose q (+) dt qvel, like the stance contact rows: no overshoot, no lag when
        # feasible).
        sw = self.swing_site
        com = dyn.com_world_view  # read only this frame (no copy)
        vcom = dyn.com_velocity()
        tg = self.plan.targets(t)  # (CoM, velocity, acceleration) of the plan now
        if self.plan.ratio_met:
            self._retarget(t, com, vcom, tg)
        pr = base._pred  # kinematics at q (+) dt qvel, computed by contact_rows()
        mujoco.mj_jacSite(m, pr, self._T_swing_pos, self._T_swing_rot, sw)
        p_next = self.path(t + self.dt)
        # Touchdown: once the sole is nearly down, it stops where it is (no sliding back to the
        # planned point while skimming the ground) and levels, so the contact that plants it
        # has little velocity left to remove in one frame.
        sole = self._sole_now
        h_sole = float(sole[2])
        touchdown = h_sole < self.cfg.touchdown_height_m and t >= self._t_mid
        if touchdown:
            # Skimming the ground, the sole closes on the (retargeted) landing point at no more
            # than touchdown_catch_up_mps instead of stopping where it is.
            gap_x, gap_y = float(p_next[0] - sole[0]), float(p_next[1] - sole[1])
            gap = math.hypot(gap_x, gap_y)
            step = self.cfg.touchdown_catch_up_mps * self.dt
            frac = min(1.0, step / gap) if gap > 1e-12 else 0.0
            p_next[0], p_next[1] = sole[0] + frac * gap_x, sole[1] + frac * gap_y
            if self.cfg.contact_by_ratio and self.plan.ratio_met:
                p_next[2], down = self._height_by_rule(t, h_sole, com, vcom)
                if down:  # this frame's touchdown rows allow the final descent
                    rho_f = self.cfg.final_descent_ratio
                    g[-len(self._sw_corners) :] += (self.cfg.touchdown_ratio - rho_f) * np.maximum(
                        self._corner_heights(), 0.0
                    )
            else:
                p_next[2] = self._next_height(t, h_sole, float(p_next[2]))
        if touchdown != self._wt_touchdown:  # the swing rows' weights switch at touchdown
            self._wt_touchdown = touchdown
            wt[3:6] = self.SWING_W if touchdown else self.SWING_ROT_W
            wt[2] = self.TOUCHDOWN_Z_W if touchdown else self.SWING_W
        # Pelvis upright (its angular Jacobian and Jacobian derivative).
        mujoco.mj_jacBody(m, d, None, self._T_pelvis, self.pelvis)
        mujoco.mj_jacDot(m, d, None, self._jdr, self._pelvis_pos, self.pelvis)
        kc, kq, w0 = self.COM_KP, self.PELVIS_KP, self.POSTURE_W0
        mass = base.mass
        amax, own = self._own_amax, self._own_pos
        if step_kernels.AVAILABLE:
            a_ref = self._a_ref
            step_kernels.ss_tasks(q, v, self.dt, self._own_qadr, self._own_dofs, own, self._own_lo,
                                  self._own_hi, amax, lo, hi, p_next, self._pred_sole_pos,
                                  self.stance_site_rot, self._pred_sole_mat, tg, com, vcom,
                                  wmap.A, wmap.b, f_push, mass, kc, self.pelvis_rot,
                                  self._pelvis_mat, self._jdr, kq, w0, self.upper,
                                  self._upper_qadr, self.qpos_ref, T, tt, a_ref)  # fmt: skip
            if braking:  # in place: lo and hi are this frame's own arrays
                step_kernels.braking_bounds(lo, hi, q[base._hinge_qadr], v[6:], base.q_lo,
                                            base.q_hi, self._brake_amax, self.dt, lo, hi)  # fmt: skip
        else:
            # The swing leg is light and moves fast, the arms carry yaw momentum: their own
            # (larger) acceleration bounds.
            free = q[self._own_qadr] + v[self._own_dofs] * self.dt
            inv_dt2 = 1.0 / self.dt**2
            h_own = np.minimum(amax, (self._own_hi - free) * inv_dt2)
            hi[own] = h_own
            lo[own] = np.minimum(np.maximum(-amax, (self._own_lo - free) * inv_dt2), h_own)
            if braking:
                lo, hi = braking_bounds(lo, hi, q[base._hinge_qadr], v[6:], base.q_lo, base.q_hi,
                                        self._brake_amax, self.dt)  # fmt: skip
            tt[0:3] = (p_next - pr.site_xpos[sw]) * inv_dt2
            rot = rotation_error(self.stance_site_rot, pr.site_xmat[sw].reshape(3, 3))
            tt[3:6] = rot * inv_dt2
            # CoM on the IPM (from the ground reaction: m c'' = F + f_push + m g).
            c_t, v_t, a_t = tg
            np.multiply(wmap.A[:3], 1.0 / mass, out=T[6:9])
            c0 = (wmap.b[:3] + f_push) / mass
            c0[2] -= 9.81
            tt[6:9] = a_t + kc * (c_t - com) + 2.0 * np.sqrt(kc) * (v_t - vcom) - c0
            err = rotation_error(self.pelvis_rot, d.xmat[self.pelvis].reshape(3, 3))
            tt[9:12] = kq * err - (2.0 * np.sqrt(kq) * T[9:12] + self._jdr) @ v
            a_ref = _posture_reference(q, v, w0, self.upper, self._upper_qadr, self.qpos_ref)
        speed_bounds(lo, hi, self._arm_pos, v[self._arm_dofs], self.cfg.arm_max_speed, self.dt)
        qacc, iters = _twist_bounded_qp(base, self._twist, Jc, bc, G, g, lo, hi, T, tt, wt,
                                        self.w_post, a_ref, ("single-support QP", t))  # fmt: skip
        cx, cy, cz = com.tolist()
        omega = math.sqrt(9.81 / max(cz, 1e-3))
        cp = (cx + float(vcom[0]) / omega, cy + float(vcom[1]) / omega)
        return _task_output("step", qacc, iters, wmap, self.polygon, cp, f_push,
                            p_push)  # fmt: skip


def _posture_reference(
    q: np.ndarray,
    v: np.ndarray,
    w0: float,
    upper: np.ndarray,
    upper_qadr: np.ndarray,
    qpos_ref: np.ndarray,
) -> np.ndarray:
    """Posture accelerations (rad/s^2): the upper body back to the reference pose, every dof
    damped (critically, natural frequency ``w0`` in 1/s)."""
    a_ref = -2.0 * w0 * v
    a_ref[upper] += w0**2 * (qpos_ref[upper_qadr] - q[upper_qadr])
    return a_ref


def _task_output(
    phase: str,
    qacc: np.ndarray,
    iterations: int,
    wmap,
    polygon,
    capture_xy: np.ndarray,
    f_push: np.ndarray,
    push_point: np.ndarray,
) -> ControlOutput:
    """The frame's :class:`ControlOutput` for a task-QP controller's accelerations."""
    grf, zmp = wmap.evaluate(qacc)
    return ControlOutput(
        qacc=qacc,
        phase=phase,
        grf=grf,
        zmp=zmp,
        zmp_margin=polygon.signed_distance(zmp[:2]),
        capture_margin=polygon.signed_distance(capture_xy),
        push_force=f_push,
        push_point=push_point,
        qp_iterations=iterations,
    )


def _task_qp(
    base: FeetPlantedController,
    Jc: np.ndarray,
    bc: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    T: np.ndarray,
    tt: np.ndarray,
    wt: np.ndarray,
    w_post: np.ndarray,
    a_ref: np.ndarray,
    what: str | tuple[str, float],
    memo: dict | None = None,
) -> tuple[np.ndarray, int]:
    """``min sum w (T a - t)^2 + (a - a_ref)^T diag(w_post) (a - a_ref)`` subject to the
    contact equalities ``Jc a = bc``, the ground rows ``G a <= g`` and the hinge bounds
    ``lo <= a_h <= hi``. Returns (qacc, QP iterations).

    With one or two planted soles (6 or 12 rows) the first sole's 6 rows fix the free root's
    accelerations given the hinges' (the root block of a sole Jacobian is a rigid-body map,
    always invertible): ``a = [r0 - K x; x]`` over the hinge accelerations ``x``, whose bounds
    are then simple bounds; a second sole's rows become 6 equality rows on ``x``. Where DAQP
    finds no solution with those rows (straight knees make them rank deficient), the
    equalities are eliminated through an SVD null space instead. ``memo``: one frame's store
    for the numpy path's objective terms, so a second solve of that frame with more ground
    rows (the lazy twist rows) reuses them (the compiled path recomputes them, cheaply)."""
    hinges = base.hinges
    nh = len(hinges)
    n_eq = Jc.shape[0] - 6
    qacc = None
    if n_eq in (0, 6) and base.__dict__.get("hinges_after_root", False):
        Gx, gx = (G, g) if n_eq == 0 else (np.concatenate((Jc[6:], G)), np.concatenate((bc[6:], g)))
        ng = len(gx)
        ws = _ss_workspace(base, nh, n_eq, ng)
        K, r0, Hn, fn = ws[:4]
        m = nh + ng  # the workspace's leading rows (C-contiguous views, as DAQP needs)
        GN, up, low, sense = ws[4][:ng], ws[5][:m], ws[6][:m], ws[7][:m]
        J1, b1 = (Jc, bc) if n_eq == 0 else (Jc[:6], bc[:6])
        ok = step_kernels.AVAILABLE and step_kernels.ss_qp_terms(
            J1, b1, T, tt, wt, w_post, a_ref, Gx, gx, K, r0, Hn, fn, GN, up[nh:]
        )
        if not ok:
            terms = memo.get("terms") if memo is not None else None
            if terms is None:  # a second solve of the frame only has more rows
                K, r0, Hn, fn, GN, gn = _ss_qp_terms(J1, b1, T, tt, wt, w_post, a_ref, Gx, gx)
                if memo is not None:
                    memo["terms"] = (K, r0, Hn, fn)
            else:
                K, r0, Hn, fn = terms
                GN, gn = Gx[:, 6:] - Gx[:, :6] @ K, gx - Gx[:, :6] @ r0
            up[nh:] = gn
        low[:nh] = lo
        up[:nh] = hi
        if n_eq:  # the second sole's rows are equalities
            low[nh : nh + n_eq] = up[nh : nh + n_eq]
        sol = solve_qp_arrays(Hn, fn, GN, low, up, base.config.qp_solver, sense)
        if sol.found:
            qacc = np.empty(Jc.shape[1])
            if step_kernels.AVAILABLE:
                if not step_kernels.ss_finish(K, r0, sol.x, G, g, qacc):
                    raise QPInfeasibleError(f"{_label(what)} violates ground rows")
                return qacc, sol.iterations
            qacc[6:] = sol.x
            qacc[:6] = r0 - K @ sol.x
        elif n_eq == 0:
            raise QPInfeasibleError(f"{_label(what)} infeasible{_at_limits(base, lo, hi)}")
    if qacc is None:  # the contact equalities through an SVD null space
        WT = T.T * wt
        H = WT @ T + np.diag(w_post)
        f = -(WT @ tt) - w_post * a_ref
        a_p, N = null_space(Jc, bc)
        Hn = N.T @ H @ N + 1e-9 * np.eye(N.shape[1])
        fn = N.T @ (H @ a_p + f)
        Bh = N[hinges]
        ah_p = a_p[hinges]
        A = np.vstack([G @ N, Bh])
        up = np.concatenate([g - G @ a_p, hi - ah_p])
        low = np.concatenate([np.full(len(g), -1e30), lo - ah_p])
        sol = solve_qp(QPProblem(Hn, fn, A, low, up), base.config.qp_solver)
        if not sol.found:
            raise QPInfeasibleError(f"{_label(what)} infeasible{_at_limits(base, lo, hi)}")
        qacc = a_p + N @ sol.x
    if not np.all(G @ qacc <= g + 1e-6 * (1 + np.abs(g))):
        raise QPInfeasibleError(f"{_label(what)} violates ground rows")
    return qacc, sol.iterations


def _ss_workspace(base: FeetPlantedController, nh: int, n_eq: int, ng: int) -> tuple:
    """The reduced QP's arrays for ``n_eq`` equality rows, reused frame after frame (DAQP
    copies its input): ``(K, r0, Hn, fn, GN, upper, lower, sense)``, the last four with room
    for at least ``ng`` rows (grown by doubling; the lazy twist rows change the count)."""
    key = "_ss_workspace_eq6" if n_eq else "_ss_workspace_eq0"
    ws = base.__dict__.get(key)
    if ws is None or ws[4].shape[0] < ng:
        cap = max(ng, 2 * ws[4].shape[0]) if ws is not None else ng
        sense = np.zeros(nh + cap, dtype=np.int32)
        sense[nh : nh + n_eq] = EQUALITY
        ws = base.__dict__[key] = (
            np.empty((6, nh)), np.empty(6), np.empty((nh, nh)), np.empty(nh),
            np.empty((cap, nh)), np.empty(nh + cap), np.full(nh + cap, -1e30), sense,
        )  # fmt: skip
    return ws


def _twist_bounded_qp(base, twist: LazyTwistRows, Jc, bc, G, g, lo, hi, T, tt, wt, w_post,
                      a_ref, what) -> tuple[np.ndarray, int]:  # fmt: skip
    """:func:`_task_qp` with the ground rows ``G a <= g`` (in ``twist``'s buffer) and the lazy
    twist rows: solved again, with the rows a solution breaks, until it keeps them all (each
    pass adds a row, so at most ``len(twist)`` passes)."""
    memo: dict = {}
    while True:
        Gq, gq = twist.with_rows(len(g))
        qacc, iters = _task_qp(base, Jc, bc, Gq, gq, lo, hi, T, tt, wt, w_post, a_ref, what,
                               memo)  # fmt: skip
        if twist.accept(qacc):
            return qacc, iters


def _label(what: str | tuple[str, float]) -> str:
    """``"NAME at t=T s"`` from ``(NAME, T)`` (formatted only when a failure is reported)."""
    return what if isinstance(what, str) else f"{what[0]} at t={what[1]:.2f} s"


def _ss_qp_terms(Jc, bc, T, tt, wt, w_post, a_ref, G, g) -> tuple:
    """Numpy form of :func:`.step_kernels.ss_qp_terms`: ``(K, r0, Hn, fn, GN, gn)``."""
    nh = Jc.shape[1] - 6
    K, r0 = _root_solve(Jc, bc)
    TN = T[:, 6:] - T[:, :6] @ K
    WTN = TN.T * wt
    w_r, w_h = w_post[:6], w_post[6:]
    Hn = WTN @ TN + (K.T * w_r) @ K
    Hn.flat[:: nh + 1] += w_h + 1e-9
    fn = WTN @ (T[:, :6] @ r0 - tt) - w_h * a_ref[6:] - K.T @ (w_r * (r0 - a_ref[:6]))
    return K, r0, Hn, fn, G[:, 6:] - G[:, :6] @ K, g - G[:, :6] @ r0


def _root_solve(Jc: np.ndarray, bc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(K, r0)`` with ``Jr K = Jh`` and ``Jr r0 = bc`` for one sole's 6 contact rows
    ``Jc = [Jr | Jh]`` (free root | hinges). MuJoCo's free joint has world linear and body
    angular velocity, so ``Jr = [[I, C], [0, R]]`` (``R`` the root's rotation) and its inverse
    is ``[[I, -C R^T], [0, R^T]]``; any other structure is solved by LU."""
    Jr = Jc[:, :6]
    if np.abs(Jr[:3, :3] - np.eye(3)).max() < 1e-12 and np.abs(Jr[3:, :3]).max() < 1e-12:
        C, Rt = Jr[:3, 3:], Jr[3:, 3:].T
        K = np.empty((6, Jc.shape[1] - 6))
        np.matmul(Rt, Jc[3:, 6:], out=K[3:])
        K[:3] = Jc[:3, 6:] - C @ K[3:]
        rb = Rt @ bc[3:]
        return K, np.concatenate([bc[:3] - C @ rb, rb])
    K_r = np.linalg.solve(Jr, np.column_stack([Jc[:, 6:], bc]))
    return K_r[:, :-1], K_r[:, -1]


def _at_limits(base: FeetPlantedController, lo: np.ndarray, hi: np.ndarray) -> str:
    """Names of the hinges whose acceleration bounds have collapsed (``lo == hi``): they reach
    their range limit still moving and cannot stop there within their acceleration bound, the
    usual reason a QP has no solution (the text is appended to the failure reason); and, with
    braking bounds, those left less than a quarter of their acceleration range because they
    must brake to stop before a range limit."""
    width = hi - lo
    names = base.character.dof_names
    pinned = np.flatnonzero(width <= 1e-9)
    text = ""
    if len(pinned):
        text = "; at a range limit, still moving: " + ", ".join(
            names[base.hinges[i]] for i in pinned
        )
    if getattr(base, "brake", False):
        braking = np.flatnonzero((width > 1e-9) & (width < 0.5 * base.config.max_joint_acc))
        if len(braking):
            text += "; braking before a range limit: " + ", ".join(
                names[base.hinges[i]] for i in braking
            )
    return text


class LandingController:
    """Double support right after a foot contact: a whole-body QP that brakes the CoM.

    Hard constraints as in single support, over both soles (position-level contact rows, ZMP in
    both feet's polygon, unilateral, friction, the two soles' joint twist, joint bounds). Tasks:
    the CoM's horizontal acceleration is the linear inverted pendulum's about a virtual ZMP that
    drives the capture point to the middle of the support (``xi' = -k (xi - s)``), its height
    holds (then rises toward) the recovery reference's, the pelvis stays upright, the upper body
    returns to the reference posture. The feet-planted controller, which follows PD toward a
    pose and has no CoM task while the capture point is inside, let the body fold at the hips
    and knees here (the ZMP pinned on the front edge, the ground force dropping) instead of
    stopping it.

    With ``e = c - s`` the law is ``e'' = -omega k e - (omega + k) e'``: poles ``-omega`` and
    ``-k``. The QP meets it (the CoM acceleration within ~0.05 m/s^2 of the law's once the ZMP
    is off the polygon's edge; just after the contact, with the ZMP on the edge, the pelvis task
    costs ~10 % of it): backward 250 N x 0.2 s stops 13 cm behind the centre 0.3 s after the
    contact (about the least the ZMP on the heel edge allows) and recoils over it, peaking at
    ~0.1 m/s, 2 s after the contact 2 cm out at 0.03 m/s. Raising ``k`` toward ``omega`` once
    the ZMP allows it settled no faster over the strategy map and recoiled faster (up to
    0.19 m/s against 0.13).

    The impact (paper Fig. 2 right, eq. 1): until the after-contact model ``spring`` (the stance
    leg a rod, the landing leg a spring of stiffness ``k_b``) stops closing on the landing ankle,
    the CoM height task takes that model's height, so the landing leg gives as ``k_b`` says
    (Fig. 9 at 12, 18.5 and 30 kN/m: the CoM sinks 3.9, 2.4 and 1.5 cm, 65-78 % of the
    model's 5.0, 3.4 and 2.3, the task being light; held at its height it sank 0.5 cm whatever
    ``k_b``). Only the height: with the model's horizontal motion as well the braking came
    later and the strategy map's census recovered 47 pushes (52 with the height held, 51 now).
    """

    COM_W, COM_Z_W, COM_KZ, CP_GAIN = 30.0, 30.0, 50.0, 1.5
    PELVIS_KP, PELVIS_W = 200.0, 10.0
    POSTURE_W0 = 6.0
    #: Height task while the landing leg absorbs the impact: PD gain (1/s^2) on the spring
    #: model's height, and its weight. Light, so the braking comes first where the two compete
    #: (sinking lowers the ground force the braking needs). Over the census, contacts missing
    #: the ratio rule and lean gaps over 10 %: 1 and 5 with the height held; 5 and 10 at the
    #: CoM's weight (30); 1 and 5 at weight 2 (gain 100). The census's edge cases move with
    #: these two numbers (at weight 1: 1 and 7 at gain 100, 0 and 5 at gain 25 but with
    #: backward 0.4 s x 200 N's second step 11.7 % off its pendulum, 6.8 % at weight 2).
    SPRING_KP, SPRING_Z_W = 100.0, 2.0

    def __init__(
        self,
        character: Character,
        qpos: np.ndarray,
        qpos_ref: np.ndarray,
        balance: BalanceConfig,
        cfg: StepConfig,
        anchors: dict,
        spring: SpringContact | None = None,
        t_contact: float = 0.0,
    ):
        """``spring``: the after-contact model from the contact at ``t_contact`` (s), whose
        height the CoM follows until it has absorbed the impact (None: the height is held)."""
        self.character = character
        self.cfg = cfg
        self.spring = spring
        self.t_contact = t_contact
        m = character.model
        self.model = m
        self.base = _settling_controller(character, qpos, qpos_ref, balance, cfg,
                                         {s: a for s, a in anchors.items() if s in "lr"})  # fmt: skip
        self.base.dyn.update(qpos, np.zeros(character.nv))
        d = self.base.dyn.data
        self.dt = self.base.dt
        self.qpos_ref = np.array(qpos_ref, float)  # its neck entries level the head
        self._head = self.base._head  # the settling base's (same balance config)
        self.polygon = support_polygon(character, d, (True, True),
                                       balance.support_front_fraction)  # fmt: skip
        self._twist = LazyTwistRows.of_soles(character, d, "lr", balance, cfg.bound_twist)
        feet = character.feet
        self.centre = 0.5 * (d.site_xpos[feet["l"].site][:2] + d.site_xpos[feet["r"].site][:2])
        self.com_z = stand_com_z(m, self.qpos_ref)
        pelvis = character.body_id("pelvis")
        self.pelvis_rot = upright_with_yaw(d.xmat[pelvis])
        self.pelvis = pelvis
        self.upper, self.w_post = _task_posture_weights(character, self.base)
        self._jr = np.zeros((3, m.nv))
        self._jdr = np.zeros((3, m.nv))
        # The arms' speed cap, as in single support (``arm_max_speed``).
        self._arm_dofs = np.array(character.dofs("shoulder", "elbow"))
        self._arm_pos = np.searchsorted(self.base.hinges, self._arm_dofs)

    def _spring_height(self, t: float, z: float, vz: float) -> tuple[float, float] | None:
        """``(acceleration, weight)`` of the CoM height task while the landing leg absorbs the
        impact: the after-contact model's height (its position, velocity and acceleration at
        ``t``, PD feedback on the CoM height ``z`` (m) and its rate ``vz`` (m/s)); None once the
        model has stopped closing on the landing ankle, or without a model."""
        sp = self.spring
        if sp is None or t - self.t_contact > sp.stop_time_s + 1e-9:
            return None
        i = min(round((t - self.t_contact) / (sp.time[1] - sp.time[0])), len(sp.time) - 1)
        kp = self.SPRING_KP
        a_z = (
            sp.com_acc[i, 2]
            + kp * (sp.com[i, 2] - z)
            + 2.0 * math.sqrt(kp) * (sp.com_vel[i, 2] - vz)
        )
        return float(a_z), self.SPRING_Z_W

    def step(self, q: np.ndarray, v: np.ndarray, t: float, push: Push) -> ControlOutput:
        base, m = self.base, self.model
        dyn = base.dyn
        d = dyn.data
        f_push, p_push, Jc, bc, wmap, qfrc_push = _frame_rows(base, q, v, t, push)
        if self._head is not None:
            self._head.write(d.xmat, self.qpos_ref)
        twist = self._twist
        G, g = twist.ground_rows(base, self.polygon, wmap, qfrc_push)
        lo, hi = base.acc_bounds(q, v)
        speed_bounds(lo, hi, self._arm_pos, v[self._arm_dofs], self.cfg.arm_max_speed, self.dt)
        com = dyn.com_world
        vcom = dyn.com_velocity()
        omega = np.sqrt(9.81 / max(com[2], 1e-3))
        xi = com[:2] + vcom[:2] / omega
        p_v = xi + self.CP_GAIN / omega * (xi - self.centre)  # virtual ZMP
        a_xy = omega**2 * (com[:2] - p_v)
        z_task = self._spring_height(t, float(com[2]), float(vcom[2]))
        if z_task is None:  # after the impact: hold (then raise) the recovery reference's height
            kz = self.COM_KZ
            a_z, w_z = kz * (self.com_z - com[2]) - 2.0 * np.sqrt(kz) * vcom[2], self.COM_Z_W
        else:
            a_z, w_z = z_task
        mass = base.mass
        c0 = (wmap.b[:3] + f_push) / mass - np.array([0.0, 0.0, 9.81])
        rows = [wmap.A[:3] / mass]
        rhs = [np.array([*a_xy, a_z]) - c0]
        wts = [np.array([self.COM_W, self.COM_W, w_z])]
        mujoco.mj_jacBody(m, d, None, self._jr, self.pelvis)
        mujoco.mj_jacDot(m, d, None, self._jdr, d.xpos[self.pelvis], self.pelvis)
        kq = self.PELVIS_KP
        err = rotation_error(self.pelvis_rot, d.xmat[self.pelvis].reshape(3, 3))
        rows.append(self._jr.copy())
        rhs.append(kq * err - 2.0 * np.sqrt(kq) * (self._jr @ v) - self._jdr @ v)
        wts.append(np.full(3, self.PELVIS_W))
        a_ref = _posture_reference(q, v, self.POSTURE_W0, self.upper, base.qidx[self.upper],
                                   self.qpos_ref)  # fmt: skip
        T, tt, wt = np.vstack(rows), np.concatenate(rhs), np.concatenate(wts)
        qacc, iters = _twist_bounded_qp(base, twist, Jc, bc, G, g, lo, hi, T, tt, wt,
                                        self.w_post, a_ref, ("landing QP", t))  # fmt: skip
        return _task_output("qp", qacc, iters, wmap, self.polygon, xi, f_push,
                            p_push)  # fmt: skip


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


def stand_com_z(model: mujoco.MjModel, stand: np.ndarray) -> float:
    """CoM height (m) of the standing pose ``stand``."""
    d = mujoco.MjData(model)
    d.qpos[:] = stand
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    return float(d.subtree_com[1][2])


def recovery_reference(
    character: Character, qpos: np.ndarray, stand: np.ndarray, stand_up_weight: float = 0.1
) -> np.ndarray:
    """Upright pose over the current feet: both soles where they are, CoM over their midpoint,
    pelvis upright (current yaw), upper body as in ``stand``."""
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    feet = character.feet
    q = np.array(qpos, float)
    lower = lower_body_dofs(character)
    qidx = np.array([m.jnt_qposadr[m.dof_jntid[i]] for i in range(m.nv)])
    upper = [i for i in range(6, m.nv) if i not in set(lower.tolist())]
    q[qidx[upper]] = stand[qidx[upper]]
    mid = 0.5 * (d.site_xpos[feet["l"].site] + d.site_xpos[feet["r"].site])
    # Stand up as far as the stance allows: the CoM toward the standing height (low weight, so
    # the feet and the CoM over the support come first).
    com_z = np.array([*mid[:2], stand_com_z(m, stand)])
    tasks = [IKTask("com_xy", mid, 1.0), IKTask("com", com_z, stand_up_weight),
             IKTask("body_rot", upright_with_yaw(d.xmat[1]), 1.0, 1)]  # fmt: skip
    for f in feet.values():
        tasks.append(IKTask("site_pos", d.site_xpos[f.site].copy(), 10.0, f.site))
        tasks.append(IKTask("site_rot", d.site_xmat[f.site].reshape(3, 3).copy(), 5.0, f.site))
    ik = LegIK(m, lower, damping=1e-3, limits=True)
    q, _ = ik.solve(q, tasks, iterations=40)
    # Keep the knees bent a little: straight knees make the two-foot contact rank deficient.
    return q


def _settling_controller(
    character: Character,
    qpos: np.ndarray,
    qpos_ref: np.ndarray,
    balance: BalanceConfig,
    cfg: StepConfig,
    anchors: dict,
) -> "PositionContactController":
    """A feet-planted controller over both feet after a step (the one that settles the body,
    and the landing controller's base): PD toward ``qpos_ref``, joints braking before their
    range limits as ``cfg`` says, the soles in ``anchors`` held there, any other planted
    where it is at ``qpos``."""
    ctrl = PositionContactController(character, qpos_ref, balance, planted=(True, True))
    ctrl.brake = cfg.brake_at_limits
    ctrl.plant(qpos)
    ctrl.anchors.update(anchors)
    return ctrl


_KEYS = ("qpos", "qvel", "qacc", "phase", "grf", "zmp", "zmp_margin", "cp_margin", "com",
         "push_force", "push_point", "body_pos", "body_quat", "support")  # fmt: skip


@single_threaded_blas
def simulate_stepping(
    character: Character,
    push: Push,
    config: SimulationConfig | None = None,
    step: StepConfig | None = None,
    initial_qpos: np.ndarray | None = None,
) -> SimulationResult:
    """Simulate a push with stepping allowed; outcome ``balanced``, ``stepped`` or ``fell``."""
    config = config or SimulationConfig()
    step = step or StepConfig()
    character.body_id(push.body)
    m = character.model
    dt = float(m.opt.timestep)
    n_total = round(config.total_s / dt) + 1
    k_react = round((push.start_s + config.delay_s) / dt)
    if step.timing == "auto":
        pre = simulate(character, push, config, initial_qpos)
        if pre.outcome == "balanced":
            pre.summary["steps"] = 0
            pre.summary["step_lengths_m"] = []
            pre.summary["contacts"] = []
            return _noting_step_config(pre, step)
        k_start = int(pre.summary["needs_step_frame"])
        if step.step_at_first_exit:
            k_start = _first_capture_exit(character, pre.motion, config.balance, k_start)
    else:
        k_start = -1
    if k_start < k_react:
        if k_react >= n_total:
            # The simulation ends before the body can react: no step within it, the
            # feet-planted motion is the whole answer.
            if step.timing != "auto":
                pre = simulate(character, push, config, initial_qpos)
            pre.summary.update(steps=0, step_lengths_m=[], contacts=[])
            return _noting_step_config(pre, step)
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
    step_times = list(pre.step_times_s[:k_start])
    q, v = mot.qpos[k_start].copy(), mot.qvel[k_start].copy()
    k = k_start
    # Single support holds the neck straight on the thorax: a head-levelling neck moves the CoM
    # by a few mm, a frame's worth (~0.05) of alpha/theta at contact. From the landing on the
    # neck levels the head again (the landing and settling controllers).
    bal = replace(config.balance, delay_s=config.delay_s, head_righting=0.0)
    # After foot contact the legs absorb the landing: joint accelerations of a few hundred rad/s^2
    # (the knee flexing under the impact), more than the feet-planted bound for quiet standing.
    bal_land = replace(bal, max_joint_acc=max(bal.max_joint_acc, step.landing_max_joint_acc),
                       head_righting=config.balance.head_righting)  # fmt: skip
    contacts: list[dict[str, Any]] = []
    failure: str | None = None
    fail_frame: int | None = None
    com_stand = float(mot.com[0, 2])
    data = mujoco.MjData(m)
    first = FeetPlantedController(character, stand, bal)
    first.plant(stand)
    anchors = dict(first.anchors)  # where each planted foot was put down

    def record(out: ControlOutput, dd: mujoco.MjData, support: tuple[bool, bool]) -> None:
        for key, val in (("qpos", q.copy()), ("qvel", v.copy()), ("qacc", out.qacc),
                         ("phase", out.phase), ("grf", out.grf), ("zmp", out.zmp),
                         ("zmp_margin", out.zmp_margin), ("cp_margin", out.capture_margin),
                         ("com", dd.subtree_com[0].copy()), ("push_force", out.push_force),
                         ("push_point", out.push_point), ("body_pos", dd.xpos[1:].copy()),
                         ("body_quat", dd.xquat[1:].copy()), ("support", support)):  # fmt: skip
            rec[key].append(val)

    support = (True, True)
    try:
        while k < n_total and failure is None:
            if len(contacts) >= step.max_steps:
                failure, fail_frame = f"still not balanced after {step.max_steps} steps", k
                break
            # -- plan and swing -----------------------------------------------------------------
            data.qpos[:] = q
            data.qvel[:] = v
            mujoco.mj_fwdPosition(m, data)
            jc = np.zeros((3, m.nv))
            mujoco.mj_jacSubtreeCom(m, data, jc, 1)
            com, vcom = data.subtree_com[1].copy(), jc @ v
            last = contacts[-1]["swing"] if contacts else None
            plan = plan_step(character, data, com, vcom, k * dt, push, step, support, last)
            lift_ankle = data.xpos[character.feet[plan.swing].body].copy()
            ss = SingleSupportController(character, q, stand, plan, bal, step, anchors)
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
                        and _sole_speed(character, data, q, v, plan.swing) <= step.touch_speed_mps
                    ):
                        break  # the swing sole is on the ground and at rest: foot contact
                    if k >= k_late:
                        raise QPInfeasibleError(
                            f"swing foot still {_site_height(m, data, q, sw_site) * 1e3:.1f} mm above "
                            f"the ground {step.max_late_s:.2f} s after the planned contact"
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
            k_contact = k
            # -- contact ------------------------------------------------------------------------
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
            contacts.append({
                "frame": k, "time_s": round(k * dt, 3), "lift_frame": k_lift, "swing": plan.swing,
                "theta_c": round(theta_c, 5), "alpha_c": round(alpha_c, 5),
                "ratio": round(alpha_c / theta_c, 4) if theta_c > 1e-6 else None,
                "theta_ipm": round(theta_ipm, 5),
                "lean_gap": round(abs(theta_c - theta_ipm) / max(theta_ipm, 1e-6), 4),
                "step_length_m": round(float(np.linalg.norm(sw_ank[:2] - lift_ankle[:2])), 4),
                "swing_s": round(plan.t_contact - plan.t_lift, 3), "dip_m": round(plan.dip_m, 4),
                "dip_profile": plan.dip_profile,
                "ratio_met": plan.ratio_met, "rule_shortfall_m": round(plan.shortfall_m, 4),
                "note": plan.note, "soft_ik_frames": ss.soft_frames,
                "spring_peak_force_n": round(spring.max_force_n, 1),
                "spring_compression_m": round(spring.max_compression_m, 4),
            })  # fmt: skip
            # -- double support and recovery ----------------------------------------------------
            # The stance sole stays on its anchor, the landed one is planted where it is. First
            # brake the CoM (a QP with CoM tasks), then settle with the feet-planted controller
            # once the body is nearly still over the support.
            ref = recovery_reference(character, q, stand, step.stand_up_weight)
            held = {plan.stance: anchors[plan.stance]}
            if step.brake_after_landing:
                braking, ds = LandingController(character, q, ref, bal_land, step, held,
                                                spring, k * dt), None  # fmt: skip
                anchors = dict(braking.base.anchors)
            else:
                braking, ds = None, _settling_controller(character, q, ref, bal_land, step, held)
                anchors = dict(ds.anchors)
            settled = 0
            support = (True, True)
            exit_frame: int | None = None
            redo = False
            while k < n_total:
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
                if braking is not None:
                    speed = float(np.linalg.norm(braking.base.dyn.com_velocity()))
                    off = float(np.linalg.norm(braking.base.dyn.com_world[:2] - braking.centre))
                    settled = settled + 1 if (speed < step.settle_speed_mps and
                                              out.capture_margin > 0.02 and
                                              off < step.settle_offset_m) else 0  # fmt: skip
                    if settled >= 5:
                        braking = None
                        ref = recovery_reference(character, q, stand, step.stand_up_weight)
                        ds = _settling_controller(character, q, ref, bal_land, step, anchors)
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
            if redo and failure is None:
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
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        failure = f"stepping controller error ({type(err).__name__}: {first})"
        fail_frame = k

    outcome = "fell" if failure is not None else "stepped"
    return _noting_step_config(
        _result(character, push, config, rec, step_times, outcome, failure, fail_frame, contacts,
                stand),
        step,
    )  # fmt: skip


def _noting_step_config(result: SimulationResult, step: StepConfig) -> SimulationResult:
    """``result`` with the stepping parameters it ran with in its summary (``step_config``:
    ``timing``, ``alpha_ratio``, ``leg_stiffness`` N/m), so a motion file says how it was made
    (the result's summary is its motion's: one dict)."""
    result.summary["step_config"] = {"timing": step.timing, "alpha_ratio": step.alpha_ratio,
                                     "leg_stiffness": step.leg_stiffness}  # fmt: skip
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
        cp = com[:2] + vcom[:2] / math.sqrt(9.81 / max(float(com[2]), 1e-3))
        poly = support_polygon(character, d, (True, True), balance.support_front_fraction)
        if poly.signed_distance(cp) < 0.0:
            return k
    return k_last


def _result(character, push, config, rec, step_times, outcome, failure, fail_frame, contacts,
            stand) -> SimulationResult:  # fmt: skip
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
