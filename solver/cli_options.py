"""Command-line options that ``python -m solver simulate`` and the add-on's ``stepbalance bake``
share: one definition, so the two say the same and parse alike. Imports nothing heavy (the
add-on reads it when Blender registers its command)."""

import argparse
import math
from collections.abc import Callable
from typing import NoReturn

from .errors import InvalidInputError


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors raise :class:`.errors.InvalidInputError` (the
    message only) instead of printing the usage and exiting: both CLIs report bad input as one
    line with exit status 2 from their ``main``, and a ``blender -c`` handler must not raise
    ``SystemExit``. Sub-parsers made by ``add_subparsers`` are of the same class."""

    def error(self, message: str) -> NoReturn:
        raise InvalidInputError(message)


def finite(name: str) -> Callable[[str], float]:
    """An argparse ``type`` for option ``--name``: a finite float, else an error naming it."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--{name} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"--{name} must be finite, got {text!r}")
        return value

    parse.__name__ = name
    return parse


def add_reaction_arguments(
    p: argparse.ArgumentParser,
    result: str,
    head_righting: float = 1.0,
    max_trunk_tilt_deg: float = 60.0,
) -> None:
    """Add the reaction's options to ``p``: the paper subject and its two overrides, head
    levelling, the trunk's tilt bound while stepping, and the three behaviours that can be
    turned off. ``result``: what the help calls the output ("motion", "bake")."""
    p.add_argument("--subject", default="average",
                   help="the paper's subject whose alpha-ratio and leg-stiffness to use: average "
                   "(1.20, 18 500 N/m), 1, 2, 3 or 4; the two flags below override it")  # fmt: skip
    p.add_argument("--alpha-ratio", type=finite("alpha-ratio"), default=None,
                   help="stepping angle / lean angle at foot contact (> 0; default: the "
                   "subject's)")  # fmt: skip
    p.add_argument("--leg-stiffness", type=finite("leg-stiffness"), default=None,
                   help="landing-leg spring constant k_b (N/m, > 0; default: the subject's)")  # fmt: skip
    p.add_argument("--head-righting", type=finite("head-righting"), default=head_righting,
                   help="fraction of the head-levelling neck angle after the reaction delay "
                   "(0 to 1; 0 holds the neck straight on the thorax)")  # fmt: skip
    p.add_argument("--max-trunk-tilt", type=finite("max-trunk-tilt"), default=max_trunk_tilt_deg,
                   help="largest lean of the thorax from the vertical while stepping (degrees, "
                   "> 0; 180: no limit)")  # fmt: skip
    p.add_argument("--no-stand-up", action="store_true",
                   help="after a long step end in the lunge, after a side step in the wide "
                   "stance (no stand-up or closing step)")  # fmt: skip
    p.add_argument("--no-passive-fall", action="store_true",
                   help=f"end a fall's {result} where the controllers gave up (no passive fall "
                   "to the ground)")  # fmt: skip
    p.add_argument("--no-arm-clearance", action="store_true",
                   help="let the arms pass through the trunk, head, legs and each other (the "
                   "controllers keep them 1 cm clear by default)")  # fmt: skip
