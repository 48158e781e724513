"""Bake settings as a plain dataclass (no bpy): shared by the panel, the CLI and batch files."""

import math
from dataclasses import dataclass, fields
from typing import Any

from .solver_api import InvalidInputError, subject_preset

STEP_TIMINGS = ("auto", "immediate", "off")
PRESETS = ("AUTO", "RIGIFY_METARIG", "RIGIFY_GENERATED", "MIXAMO", "AUTO_RIG_PRO", "DETECT",
           "CUSTOM")  # fmt: skip


@dataclass
class BakeSettings:
    """One bake.

    Attributes:
        armature: Name of the armature object (``""``: the active object).
        preset: Bone-map preset (see :data:`PRESETS`); ``AUTO`` detects it from the bone names.
        mass_kg: Body mass (kg); segment masses follow the de Leva table scaled to it.
        force_n: Push magnitude (N), > 0.
        direction_deg: Push heading (deg) in the character's frame: 0 = from behind toward where
            the rig faces, 90 = toward its left. Ignored when ``direction_empty`` is set.
        direction_empty: Name of an Empty whose local +Z axis (an arrow Empty's arrow) gives the
            push direction in the world, projected on the ground.
        body: Solver body pushed (``pelvis``, ``thorax``, ...).
        offset_m: Point of application relative to the body's joint centre (m): forward, left,
            up in the character's frame.
        start_frame: Scene frame at which the push starts; the bake starts here too.
        duration_s: Push duration (s).
        delay_s: Reaction delay before the balance controller responds (s).
        step_timing: ``auto`` (step when feet-planted balance is predicted to fail),
            ``immediate`` (step right after the reaction delay) or ``off`` (feet stay planted; the
            motion ends where a step would be needed).
        alpha_ratio: Stepping angle over lean angle at foot contact, ``alpha_c / theta_c``
            (paper Table 1: 1.20 on average, 1.07-1.30 per subject): larger steps farther.
        leg_stiffness: The landing leg's spring constant ``k_b`` (N/m, paper Fig. 4: 18 500 on
            average, 12 700-25 100 per subject): a softer leg sinks deeper as it lands.
        head_righting: Fraction (0 to 1) of the head-levelling neck angle the neck takes
            after the delay, feet planted and stepping
            (``solver.balance.BalanceConfig.head_righting``): 1 keeps the head nearly level
            while the trunk bends, 0 holds the neck straight.
        max_trunk_tilt_deg: While stepping the thorax leans at most this far from the
            vertical (degrees; ``solver.step_config.StepConfig.thorax_tilt_max``); 180 off.
            Lower keeps a stiffer, more upright trunk; a push the trunk can no longer brake
            may then need more steps, or fall.
        total_s: Simulated time after the push start (s).
        trails: Also create CoM and ZMP trail curves.
        arrow: Also create the keyed push-arrow Empty.
        markers: Also put timeline markers on each step's lift-off and foot contact (and on a
            fall's frame), named ``SB <armature>: ...``. A re-bake of the armature removes its
            earlier ones either way.
        stand_up: After a lunge or a wide side step, bring the feet together
            (``StepConfig.stand_up_step``); off, the bake ends in the lunge or the wide stance.
        passive_fall: When the push falls, bake on to the end of the simulated time as the
            body's passive fall to the ground (``StepConfig.passive_fall``); off, the bake ends
            in the frame the controllers gave up.
        arm_clearance: Keep the arms 1 cm clear of the trunk, head, legs and each other
            (``BalanceConfig.arm_clearance``); off, the controllers may swing an arm through
            the body.
        run_on: When the motion ends before the push's outcome is clear (during a step, or
            with the capture point outside the feet: the summary's ``warning``), simulate
            longer, ``RUN_ON_STEP_S`` at a time up to ``RUN_ON_MAX_S`` (the solver's
            ``run_on``), and bake that; off, the bake is ``total_s`` long whatever the motion
            does then.
    """

    armature: str = ""
    preset: str = "AUTO"
    mass_kg: float = 70.0
    force_n: float = 300.0
    direction_deg: float = 0.0
    direction_empty: str = ""
    body: str = "pelvis"
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_frame: int = 1
    duration_s: float = 0.4
    delay_s: float = 0.2
    step_timing: str = "auto"
    alpha_ratio: float = 1.20
    leg_stiffness: float = 18.5e3
    head_righting: float = 1.0
    max_trunk_tilt_deg: float = 60.0
    total_s: float = 3.0
    trails: bool = True
    arrow: bool = True
    markers: bool = True
    stand_up: bool = True
    passive_fall: bool = True
    arm_clearance: bool = True
    run_on: bool = True

    def validate(self) -> "BakeSettings":
        """Raise ``InvalidInputError`` naming the first bad value; returns ``self``."""

        def finite(name: str, lo: float, hi: float, lo_open: bool = False) -> None:
            v = getattr(self, name)
            ok = isinstance(v, int | float) and math.isfinite(v)
            ok = ok and (v > lo if lo_open else v >= lo) and v <= hi
            if not ok:
                bound = f"{'>' if lo_open else '>='} {lo:g} and <= {hi:g}"
                raise InvalidInputError(f"{name} must be a finite number {bound}, got {v!r}")

        finite("force_n", 0.0, 1e5, lo_open=True)
        finite("mass_kg", 1.0, 1000.0)
        finite("duration_s", 0.0, 10.0, lo_open=True)
        finite("delay_s", 0.0, 5.0)
        finite("total_s", 0.0, 60.0, lo_open=True)
        finite("direction_deg", -1e4, 1e4)
        finite("alpha_ratio", 0.5, 3.0)
        finite("leg_stiffness", 1e3, 1e6)
        finite("head_righting", 0.0, 1.0)
        finite("max_trunk_tilt_deg", 0.0, 180.0, lo_open=True)
        if len(self.offset_m) != 3 or not all(math.isfinite(float(x)) for x in self.offset_m):
            raise InvalidInputError(f"offset_m must be 3 finite numbers (m), got {self.offset_m!r}")
        if self.step_timing not in STEP_TIMINGS:
            raise InvalidInputError(
                f"step_timing must be one of {', '.join(STEP_TIMINGS)}, got {self.step_timing!r}"
            )
        if self.preset not in PRESETS:
            raise InvalidInputError(
                f"preset must be one of {', '.join(PRESETS)}, got {self.preset!r}"
            )
        return self

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "BakeSettings":
        """From a batch-file entry; unknown keys are an error naming them. ``subject`` (the
        paper's ``average`` or ``1``-``4``) sets ``alpha_ratio`` and ``leg_stiffness`` where the
        entry does not give them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known - {"subject"})
        if unknown:
            raise InvalidInputError(
                f"unknown bake setting(s) {', '.join(unknown)}; known: "
                f"{', '.join(sorted(known | {'subject'}))}"
            )
        kw = dict(d)
        if "subject" in kw:
            p = subject_preset(kw.pop("subject"))
            kw.setdefault("alpha_ratio", p.alpha_ratio)
            kw.setdefault("leg_stiffness", p.leg_stiffness)
        if "offset_m" in kw:
            kw["offset_m"] = tuple(float(x) for x in kw["offset_m"])
        return cls(**kw)
