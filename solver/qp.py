"""Dense QP solving behind one interface (in the style of qpsolvers).

The problem is ``minimize 0.5 x^T H x + f^T x  subject to  lower <= A x <= upper``.
The default backend is DAQP, a dual active-set solver chosen by measurement for these small dense
problems (see ``bench/bench_controller.py``); SciPy's SLSQP is kept only as a baseline for the
benchmark, never as the controller's solver.
"""

from dataclasses import dataclass

import daqp
import numpy as np
from scipy.optimize import minimize

from .errors import QPError


@dataclass
class QPProblem:
    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


@dataclass
class QPSolution:
    """Result of a QP solve.

    Attributes:
        x: Primal solution (``None`` when not found).
        found: True when the solver reports an optimal (or acceptably suboptimal) point.
        status: Backend-specific status code (DAQP exit flag; SLSQP ``status``).
        iterations: Backend iterations.
        solver: Backend name.
    """

    x: np.ndarray | None
    found: bool
    status: int
    iterations: int
    solver: str


SOLVERS = ("daqp", "slsqp")


def solve_qp(problem: QPProblem, solver: str = "daqp") -> QPSolution:
    """Solve ``problem`` with the named backend."""
    if solver == "daqp":
        return _solve_daqp(problem)
    if solver == "slsqp":
        return _solve_slsqp(problem)
    raise QPError(f"unknown QP solver {solver!r}; available: {', '.join(SOLVERS)}")


def _solve_daqp(p: QPProblem) -> QPSolution:
    x, _fval, exitflag, info = daqp.solve(
        np.ascontiguousarray(p.H),
        np.ascontiguousarray(p.f),
        np.ascontiguousarray(p.A),
        np.ascontiguousarray(p.upper),
        np.ascontiguousarray(p.lower),
    )
    found = exitflag in (1, 2)  # optimal, soft-optimal
    return QPSolution(x if found else None, found, int(exitflag), int(info["iterations"]), "daqp")


def _solve_slsqp(p: QPProblem) -> QPSolution:
    def obj(x):
        return 0.5 * x @ p.H @ x + p.f @ x

    def grad(x):
        return p.H @ x + p.f

    lo_ok = np.isfinite(p.lower)
    hi_ok = np.isfinite(p.upper)
    cons = [
        {"type": "ineq", "fun": lambda x: (p.A[hi_ok] @ x - p.upper[hi_ok]) * -1.0,
         "jac": lambda x: -p.A[hi_ok]},
        {"type": "ineq", "fun": lambda x: p.A[lo_ok] @ x - p.lower[lo_ok],
         "jac": lambda x: p.A[lo_ok]},
    ]  # fmt: skip
    res = minimize(obj, np.zeros(len(p.f)), jac=grad, constraints=cons, method="SLSQP",
                   options={"maxiter": 200, "ftol": 1e-10})  # fmt: skip
    viol = max(
        float(np.max(p.A @ res.x - p.upper, initial=0.0)),
        float(np.max(p.lower - p.A @ res.x, initial=0.0)),
    )
    found = bool(res.success) and viol < 1e-6
    return QPSolution(res.x if found else None, found, int(res.status), int(res.nit), "slsqp")
