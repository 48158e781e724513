"""Running a simulation on until its outcome is clear: :func:`run_until_decided`.

A run can end before the push's outcome shows: during a step, or with the capture point
outside the feet (the summary's ``warning``, :func:`.simulate.end_warning`). Whether the body
then steps is only decided once the capture point has been out for ``capture_horizon_s``, so
a run that ends sooner shows a body leaning out with no reaction yet. Run on, it is simulated
again longer until that is decided. The Blender add-on's bakes and the solver's CLI
(``--run-on``) share this.
"""

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # not imported at run time: the add-on's settings import this module early
    from .simulate import SimulationResult

#: Simulated time added per try (s), and the longest run (s). A stagger of eight backward steps
#: takes ~2.7 s to its last contact and ~2 s more to settle.
RUN_ON_STEP_S = 1.5
RUN_ON_MAX_S = 10.0


def run_until_decided(
    solve: "Callable[[float], SimulationResult]",
    total_s: float,
    step_s: float = RUN_ON_STEP_S,
    max_s: float = RUN_ON_MAX_S,
) -> "SimulationResult":
    """``solve(total_s)``, and while its summary has a ``warning`` (the run ended undecided),
    ``solve`` again ``step_s`` longer, up to ``max_s`` (s). A run made longer says so in its
    summary: ``run_on_s``, the simulated time it took; one still undecided at ``max_s`` keeps
    its warning."""
    total = total_s
    res = solve(total)
    while res.summary.get("warning") and total < max_s - 1e-9:
        total = min(total + step_s, max_s)
        res = solve(total)
        res.summary["run_on_s"] = total
    return res
