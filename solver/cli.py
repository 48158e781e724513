"""Command line: ``python -m solver simulate ...`` (see ``--help``).

The last stdout line is one JSON object (the run summary). Bad input prints one line naming the
parameter to stderr and exits with status 2, without a traceback.
"""

import argparse
import json
import sys

from .character import default_character
from .cli_options import OneLineParser, add_reaction_arguments, finite
from .errors import StepBalanceError
from .push import Push
from .run_on import RUN_ON_MAX_S, RUN_ON_STEP_S, run_until_decided
from .simulate import SimulationConfig, SimulationResult, simulate
from .subjects import subject_preset


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m solver", description="StepBalance solver")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="simulate a pushed character and write a motion file")
    s.add_argument("--force", type=finite("force"), default=300.0, help="push magnitude (N)")
    s.add_argument("--duration", type=finite("duration"), default=0.1, help="push duration (s)")
    s.add_argument("--start", type=finite("start"), default=0.2, help="push start (s)")
    s.add_argument(
        "--direction",
        default="forward",
        help="forward|backward|left|right or degrees about +Z (0 = forward, 90 = left)",
    )
    s.add_argument("--point", default="pelvis", help="body pushed (at its joint centre)")
    s.add_argument("--delay", type=finite("delay"), default=0.2, help="reaction delay (s)")
    s.add_argument("--total", type=finite("total"), default=3.0, help="simulated time (s)")
    s.add_argument(
        "--run-on",
        action="store_true",
        help="while the run ends before the outcome is clear (during a step, or the capture "
        f"point outside the feet: the summary's warning), simulate again {RUN_ON_STEP_S:g} s "
        f"longer, up to {RUN_ON_MAX_S:g} s (the summary's run_on_s says how long), as the "
        "add-on's bakes do",
    )
    s.add_argument(
        "--strategy", choices=("whole_body", "ankle"), default="whole_body", help="balance strategy"
    )
    s.add_argument(
        "--step-timing",
        choices=("off", "auto", "immediate"),
        default="auto",
        help="stepping: auto (the default, as in the add-on) = step when feet-planted balance is "
        "predicted to fail; immediate = after the delay; off = feet planted only (ends at "
        "needs_step)",
    )
    add_reaction_arguments(s, "motion")
    s.add_argument("--out", required=True, help="motion file to write (.npz)")
    s.add_argument("--plot", help="PNG to draw (CoM/ZMP plot and stick-figure strip)")
    return p


def _run_simulate(args: argparse.Namespace) -> dict:
    if args.force < 0:
        raise StepBalanceError(f"--force must be >= 0 N, got {args.force}")
    if args.duration < 0:
        raise StepBalanceError(f"--duration must be >= 0 s, got {args.duration}")
    if args.start < 0:
        raise StepBalanceError(f"--start must be >= 0 s, got {args.start}")
    if args.delay < 0:
        raise StepBalanceError(f"--delay must be >= 0 s, got {args.delay}")
    if args.total <= 0:
        raise StepBalanceError(f"--total must be > 0 s, got {args.total}")
    character = default_character()
    try:
        character.body_id(args.point)
    except StepBalanceError as err:
        raise StepBalanceError(f"--point: {err}") from None
    try:
        push = Push.from_heading(
            args.force,
            args.direction,
            body=args.point,
            start_s=args.start,
            duration_s=args.duration,
        )
    except StepBalanceError as err:
        raise StepBalanceError(f"--direction: {err}") from None
    try:
        subject = subject_preset(args.subject)
    except StepBalanceError as err:
        raise StepBalanceError(f"--subject: {err}") from None
    args.alpha_ratio, args.leg_stiffness = subject.values(args.alpha_ratio, args.leg_stiffness)
    if args.alpha_ratio <= 0:
        raise StepBalanceError(f"--alpha-ratio must be > 0, got {args.alpha_ratio}")
    if args.leg_stiffness <= 0:
        raise StepBalanceError(f"--leg-stiffness must be > 0 N/m, got {args.leg_stiffness}")
    if not 0.0 <= args.head_righting <= 1.0:
        raise StepBalanceError(f"--head-righting must be in [0, 1], got {args.head_righting}")
    if not 0.0 < args.max_trunk_tilt <= 180.0:
        raise StepBalanceError(
            f"--max-trunk-tilt must be in (0, 180] degrees, got {args.max_trunk_tilt}"
        )
    step = None
    if args.step_timing != "off":
        from .step_config import thorax_tilt_from_deg
        from .stepping import StepConfig, simulate_stepping

        step = StepConfig(timing=args.step_timing, alpha_ratio=args.alpha_ratio,
                          leg_stiffness=args.leg_stiffness, stand_up_step=not args.no_stand_up,
                          thorax_tilt_max=thorax_tilt_from_deg(args.max_trunk_tilt),
                          passive_fall=not args.no_passive_fall)  # fmt: skip

    def solve(total_s: float) -> SimulationResult:
        config = SimulationConfig(total_s=total_s, delay_s=args.delay)
        config.balance.strategy = args.strategy
        config.balance.head_righting = args.head_righting
        config.balance.arm_clearance = not args.no_arm_clearance
        if step is None:
            return simulate(character, push, config)
        return simulate_stepping(character, push, config, step)

    result = run_until_decided(solve, args.total) if args.run_on else solve(args.total)
    result.motion.save(args.out)
    if args.plot:
        from .plot import plot_motion

        plot_motion(result.motion, args.plot, push_direction=push.force_world)
    return result.summary


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        summary = _run_simulate(args)
    except StepBalanceError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0
