"""The stepping parameters (:class:`StepConfig`, SI units), as the pipeline of
:mod:`.stepping` uses them.
"""

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from .errors import InvalidInputError

if TYPE_CHECKING:
    from .skeleton import Skeleton

#: How far beyond the leg's reach (m) a planned landing may lie (the planner's check): the
#: rule's landing is found to about a millimetre, then narrowed and kept off the stance leg.
REACH_SLACK_M = 0.02


def thorax_tilt_from_deg(deg: float) -> float:
    """``StepConfig.thorax_tilt_max`` (rad) for a bound of ``deg`` degrees (the CLIs' and the
    panel's unit), 180 or more meaning none (``inf``)."""
    return math.radians(deg) if deg < 180.0 else math.inf


@dataclass
class StepConfig:
    """Stepping parameters (SI units).

    Attributes:
        timing: ``"auto"`` (step when feet-planted balance is predicted lost) or ``"immediate"``
            (step right after the reaction delay).
        predict_s: With ``auto``, how long after the push ends (s) the feet-planted run that
            predicts the loss goes on, past the simulated time if need be: a body that sways
            back inside its feet and out again steps when its capture point first leaves them
            (forward 200 N x 0.2 s: at 0.40 s, the loss decided at 2.0 s), so a prediction cut
            at the simulated time made a 1.2 s run keep its feet where a 3 s one stepped at 0.4 s.
        alpha_ratio: r = alpha_c / theta_c at foot contact (paper Table 1).
        leg_stiffness: k_b of the landing leg's spring (N/m, paper Fig. 4): the CoM height
            after a contact follows the after-contact model with it
            (:class:`.landing.LandingController`).
        swing_s: Swing time from lift-off to contact (s).
        min_swing_s: Shortest swing when landing earlier for reach (s).
        reach_fraction: Longest hip-to-ankle distance as a fraction of the straight leg. At
            most 1; at least what lets a standing hip reach the ground with the deepest dip
            (:meth:`check_reach`, 0.897 for the default character), checked when a run starts.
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
            (:func:`.step_plan._sinking_profile` with ``n = 3``; forward 350 N x 0.1 s: 4.4 cm in
            0.3 s, alpha/theta 1.21, where the smoothstep's 3.7 cm left it 5 mm short, 1.16). 0 off.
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
        max_steps: Steps allowed before the outcome is ``fell``. A hard backward push is
            caught in a stagger of short steps (the heel's lever is short): at 4, backward
            0.2 s x 400-500 N and 0.4 s x 250 N fell still stepping; at 8 they stand after
            5-8 steps (backward 0.4 s x 300 N needs a 9th and still moves at the end of 4.5 s).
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
        brake_at_limits: Bound joint accelerations so every joint can still stop before its range
            limit (:func:`.position_contact.braking_bounds`), in single support and after a landing.
            Without it the single-support QP drives cheap joints (the trunk's side bend with the
            human-like feet-planted weights) into their range at speed, and the frame where they
            arrive has no solution (Fig. 7 fell at 0.68 s).
        roll_margin_rad: The planned contact comes while the stance ankle's predicted roll, plus the
            distance to stop it at ``roll_stop_acc`` (rad/s^2), is this far (rad) inside its range
            (:func:`.step_plan._last_contact_within_roll`); the swing ankle's roll that a flat
            landing needs (the swing leg's sideways tilt) is kept as far inside its range
            (:class:`.step_plan._SwingRoll`). Without the swing check a wide side step (left 400 N x
            0.1 s: 0.58 m, swing leg tilted 0.43 rad against the ankle's 0.4) pinned the swing ankle
            at its limit, and levelling the sole at touchdown rolled the body over the stance ankle
            until its QP had no solution.
        brake_after_landing: After each contact, brake the CoM with
            :class:`.landing.LandingController` (CoM and pelvis tasks in a whole-body QP) before
            the feet-planted controller settles the body; off, the feet-planted controller takes
            over at contact.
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
            sideways) is by the leg on the fall's side, the foot that has just landed; if the other
            foot, the stance then, has its ankle roll (:func:`.step_plan._last_contact_within_roll`)
            out of range before even ``min_swing_s``, the trailing foot steps instead, toward the
            landed foot and never across it, with the landed foot as the stance (a closing step, as
            people shuffle sideways). The CoM has by then moved across to the landed foot: with the
            far foot as the stance its leg is tilted to the roll limit at lift-off (left 500 N x 0.1
            s: +0.400 rad of 0.4) and no single-support motion exists.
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
        thorax_tilt_max: While stepping (single support and the landing QP, the stand-up and
            closing steps' included) the thorax's z axis stays within this angle (rad) of the
            vertical, braked before it at ``thorax_tilt_brake`` (:class:`.tilt_bound.TiltBound`,
            one QP row); ``inf`` off. With the ZMP on the front toe the QPs brake a forward
            fall by pitching the trunk, which the spine's range allowed to 70 deg from the
            vertical (forward 400 N x 0.2 s's running step: lumbar 39 + thoracic 28 deg) and a
            diagonal stagger to 78. At 60 deg (the default, 1.05 rad) every contact of the
            strategy map's pushes keeps its tag; at 50 that running step missed the ratio rule
            (1.174). Set low it can leave no valid single-support motion: such a fall's reason
            says so when the frame has a solution without the bound.
        thorax_tilt_brake: The deceleration (rad/s^2) the thorax's tilt is braked with before
            ``thorax_tilt_max``.
        landing_trim_mps: In a rule step's last frames above the ground (at most three) the
            sole moves horizontally, at no more than this speed (m/s; half of
            ``touch_speed_mps`` in the frame it goes down), toward the point where alpha/theta
            equals ``alpha_ratio`` in the frame the rule will put it down; it replaces the
            catch-up there. The rule can only choose a frame and the ratio moves by up to
            ~0.06 a frame, so a frame's choice alone left contacts up to 0.03 off the rule
            (sideways 150 N x 0.4 s: 1.229). With the trim the strategy map's pushes that
            step at most four times meet the rule at every contact planned to it; over the
            cardinal, diagonal and two subjects' censuses 12 contacts miss it against 19
            without. Must stay below ``touch_speed_mps``, which a landed sole must not exceed
            (at 0.18 a sole moving in its descent frame was not yet landed); 0 off.
        passive_fall: When a push falls, the motion goes on to the end of the simulated time
            as the body's passive fall (:mod:`.passive_fall`: MuJoCo's contact dynamics, the
            joints held softly at the pose it fell from; phase ``fall``) instead of ending in
            the frame the controllers gave up; ``fell_frame`` stays that frame.
        arm_max_speed: In single support and in the landing QP the shoulders and elbows move
            no faster than this (rad/s; ``inf`` off), a physiological cap: swung at
            ``arm_max_joint_acc`` against the swing leg's yaw momentum they reached 24 rad/s in
            Fig. 7's first step. Capped at 15, Fig. 7 takes a fourth step, with lean gaps of at
            most 3.5 % (6.3 % before), and the running step of forward 400 N x 0.2 s leaves the
            pendulum by 14.5 % (25 %). At 10 two pushes of the census missed the ratio rule.
            Uncapped in the landing QP, the arms braked sideways 350 N x 0.2 s at 23 rad/s;
            capped, it takes a second step.
        stand_up_step: Once the balance steps are done and the body is still, a lunge (a stance
            whose recovery reference has its CoM below ``stand_up_below`` of the standing
            height: a long forward or backward step leaves the trailing leg straight and the
            CoM low between the feet) is closed by a stand-up step that brings the feet
            together (:mod:`.stand_up`); listed apart from the balance steps (summary
            ``stand_up_steps``). Off, the body stays in the lunge (forward 250 N x 0.2 s: the
            feet 0.70 m apart, the CoM at 0.904 of standing height; with it 0.994).
        stand_up_below: See ``stand_up_step`` (fraction of the standing CoM height). The
            census's deep lunges are at 0.904-0.94, and at 0.95 only they stand up; at 0.99
            every backward step's stance but one stands up too (0.12-0.49 m steps, ending at
            0.984-0.995 against 0.950-0.989), as a person brings the feet together after a
            recovery step.
        stand_up_swing_s: The stand-up step's swing, lift-off to contact (s): unhurried.
        close_wider_than_m: With ``stand_up_step``, a stance wider than this sideways (m,
            between the ankles along the left foot's left axis; standing: 0.17), and no
            longer than it is wide (a longer one is a lunge, for the stand-up step), is closed
            from the contact on, once the capture point is inside the feet, without waiting
            for the body to be still (the landing leg absorbing the impact meanwhile): the
            capture point is driven onto the sole nearest it and the other foot brought beside
            it (a side step's closing step; ``inf``: never; one that goes wrong is dropped
            alone and may be tried again after a later contact, the stand-up step after a
            lunge kept). Once still, such a stance cannot close: the trailing ankle's roll is
            at its range, the flat sole cannot roll onto its edge. Sideways 0.2 s x 200 N:
            feet 0.65 m apart for good without it, 0.17 m with it.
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
    max_steps: int = 8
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
    predict_s: float = 3.0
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
    landing_trim_mps: float = 0.15
    arm_max_speed: float = 15.0
    thorax_tilt_max: float = 1.05
    thorax_tilt_brake: float = 30.0
    stand_up_step: bool = True
    passive_fall: bool = True
    stand_up_below: float = 0.99
    stand_up_swing_s: float = 0.5
    close_wider_than_m: float = 0.35

    def __post_init__(self) -> None:
        if self.timing not in ("auto", "immediate"):
            raise InvalidInputError(f"step timing must be auto or immediate, got {self.timing!r}")
        for name in ("alpha_ratio", "leg_stiffness", "swing_s", "min_swing_s", "reach_fraction",
                     "stand_up_swing_s", "predict_s"):  # fmt: skip
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise InvalidInputError(f"{name} must be a finite number > 0, got {v}")
        if self.reach_fraction > 1.0:  # the hip-to-ankle distance of a straight leg
            raise InvalidInputError(
                f"reach_fraction must be at most 1 (the straight leg), got {self.reach_fraction}"
            )
        if self.min_swing_s > self.swing_s:
            raise InvalidInputError("min_swing_s must not exceed swing_s")
        if not self.close_wider_than_m > 0.0:  # inf (never) allowed, NaN not
            raise InvalidInputError(
                f"close_wider_than_m must be > 0 m, got {self.close_wider_than_m}"
            )
        if not (0.0 < self.thorax_tilt_max < np.pi or self.thorax_tilt_max == np.inf):
            raise InvalidInputError(
                f"thorax_tilt_max must be in (0, pi) rad or inf (off), got {self.thorax_tilt_max}"
            )
        if not (np.isfinite(self.thorax_tilt_brake) and self.thorax_tilt_brake > 0.0):
            raise InvalidInputError(
                f"thorax_tilt_brake must be a finite number > 0 rad/s^2, got "
                f"{self.thorax_tilt_brake}"
            )
        if not 0.0 <= self.landing_trim_mps < self.touch_speed_mps:
            raise InvalidInputError(
                f"landing_trim_mps must be >= 0 and below touch_speed_mps "
                f"({self.touch_speed_mps} m/s), got {self.landing_trim_mps}"
            )
        if not self.arm_max_speed > 0.0:  # inf (no cap) allowed, NaN not
            raise InvalidInputError(f"arm_max_speed must be > 0 rad/s, got {self.arm_max_speed}")

    def check_reach(self, skeleton: "Skeleton") -> None:
        """Raise :class:`InvalidInputError` when ``reach_fraction`` leaves the legs of
        ``skeleton`` too short to land a step: from a standing hip, even the deepest dip
        (``max_dip_m``) must bring the ankle's landing height within reach (and
        ``REACH_SLACK_M``). Below that a step planned from standing has no landing the leg
        can reach, even straight below the hip."""
        lm = skeleton.landmarks
        for side in ("l", "r"):
            leg = skeleton.leg_length(side)
            drop = float(lm[f"hip_{side}"][2] - lm[f"ankle_{side}"][2])  # hip above ankle, standing
            least = (drop - self.max_dip_m - REACH_SLACK_M) / leg
            foot = "left" if side == "l" else "right"
            if self.reach_fraction < least:
                raise InvalidInputError(
                    f"reach_fraction {self.reach_fraction} gives a reach of "
                    f"{self.reach_fraction * leg:.3f} m, but the standing hip is {drop:.3f} m "
                    f"above the ankle and the deepest dip (max_dip_m) lowers it by "
                    f"{self.max_dip_m} m: the {foot} foot could not reach the ground (to within "
                    f"{REACH_SLACK_M} m); use at "
                    f"least {math.ceil(least * 1000) / 1000} for this character"
                )
