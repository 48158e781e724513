"""The one place the add-on imports the solver from.

Inside the installed extension (``bl_ext.<repo>.stepbalance``) the solver is the sibling package
``..solver``; in the source tree (tests, demo, bench with the repo root on ``sys.path``) the
add-on is a top-level package and the solver is plain ``solver``.
"""

from types import ModuleType

try:
    from .. import solver
    from ..solver.character import Character, build_character
    from ..solver.cli_options import OneLineParser, add_reaction_arguments, finite
    from ..solver.errors import InvalidInputError, StepBalanceError
    from ..solver.motion_file import Motion
    from ..solver.pose import qpos_from_pose
    from ..solver.push import Push
    from ..solver.run_on import RUN_ON_MAX_S, RUN_ON_STEP_S, run_until_decided
    from ..solver.skeleton import REQUIRED_LANDMARKS, Skeleton
    from ..solver.step_config import thorax_tilt_from_deg
    from ..solver.subjects import PAPER_SUBJECTS, subject_preset
except ImportError:  # source tree: "attempted relative import beyond top-level package"
    import solver  # type: ignore[no-redef]
    from solver.character import Character, build_character  # type: ignore[no-redef]
    from solver.cli_options import (  # type: ignore[no-redef]
        OneLineParser,
        add_reaction_arguments,
        finite,
    )
    from solver.errors import InvalidInputError, StepBalanceError  # type: ignore[no-redef]
    from solver.motion_file import Motion  # type: ignore[no-redef]
    from solver.pose import qpos_from_pose  # type: ignore[no-redef]
    from solver.push import Push  # type: ignore[no-redef]
    from solver.run_on import (  # type: ignore[no-redef]
        RUN_ON_MAX_S,
        RUN_ON_STEP_S,
        run_until_decided,
    )
    from solver.skeleton import REQUIRED_LANDMARKS, Skeleton  # type: ignore[no-redef]
    from solver.step_config import thorax_tilt_from_deg  # type: ignore[no-redef]
    from solver.subjects import PAPER_SUBJECTS, subject_preset  # type: ignore[no-redef]


def simulate_module() -> ModuleType:
    """``solver.simulate`` (imported late: it pulls in the QP solver)."""
    return __import__(solver.__name__ + ".simulate", fromlist=["simulate"])


def stepping_module() -> ModuleType:
    """``solver.stepping`` (imported late, like :func:`simulate_module`)."""
    return __import__(solver.__name__ + ".stepping", fromlist=["simulate_stepping"])


__all__ = [
    "PAPER_SUBJECTS",
    "REQUIRED_LANDMARKS",
    "RUN_ON_MAX_S",
    "RUN_ON_STEP_S",
    "Character",
    "InvalidInputError",
    "Motion",
    "OneLineParser",
    "Push",
    "Skeleton",
    "StepBalanceError",
    "add_reaction_arguments",
    "build_character",
    "finite",
    "qpos_from_pose",
    "run_until_decided",
    "simulate_module",
    "solver",
    "stepping_module",
    "subject_preset",
    "thorax_tilt_from_deg",
]
