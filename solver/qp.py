"""Dense QP solving behind one interface (in the style of qpsolvers).

The problem is ``minimize 0.5 x^T H x + f^T x  subject to  lower <= [x; A x] <= upper``: the first
``len(x)`` bounds are simple bounds on ``x`` (DAQP's convention), the rest bound the rows of ``A``.
``sense[i] = EQUALITY`` makes row ``i`` an equality (``lower[i] == upper[i]``); ``sense[i] = SOFT``
lets DAQP break row ``a_i x <= u_i`` by ``s``, at ``s^2 / (2 SOFT_RHO a_i^T H^-1 a_i)`` added to
the objective: measured in the objective's own metric, so a soft row that only the objective
pulls on gives way by about ``SOFT_RHO`` of what the objective alone would break it by, and one
the hard rows contradict by that contradiction (SLSQP keeps it hard).
The default backend is DAQP, a dual active-set solver chosen by measurement for these small dense
problems (see ``bench/bench_controller.py``); SciPy's SLSQP is kept only as a baseline for the
benchmark, never as the controller's solver.
"""

from dataclasses import dataclass

import daqp
import numpy as np
from scipy.optimize import minimize

from .errors import QPError

EQUALITY = 5  # DAQP's sense flag for an equality row
SOFT = 8  # DAQP's sense flag for a row it may break, at a quadratic cost, when it must
NO_ROWS = slice(0, 0)  # an empty range of rows (no soft rows)
#: DAQP's ``rho_soft`` (its default is 1e-6; the censuses moved in a few marginal pushes between
#: the two, and the slack's weight stays three decades nearer the objective's scale).
SOFT_RHO = 1e-3
UNBOUNDED = 1e30


@dataclass
class QPProblem:
    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    sense: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.f)
        if len(self.lower) == self.A.shape[0]:  # no simple bounds given
            self.lower = np.concatenate([np.full(n, -UNBOUNDED), self.lower])
            self.upper = np.concatenate([np.full(n, UNBOUNDED), self.upper])
            if self.sense is not None:
                self.sense = np.concatenate([np.zeros(n, dtype=np.int32), self.sense])
        if self.sense is None:
            self.sense = _inequalities(len(self.lower))


_ALL_INEQUALITY: dict[int, np.ndarray] = {}


def _inequalities(m: int) -> np.ndarray:
    """A shared all-inequality sense array of length ``m`` (the controllers solve a QP every
    frame with the same few sizes; DAQP reads it without writing, but needs it writable)."""
    s = _ALL_INEQUALITY.get(m)
    if s is None:
        s = _ALL_INEQUALITY[m] = np.zeros(m, dtype=np.int32)
    return s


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


def solve_qp_arrays(
    H: np.ndarray,
    f: np.ndarray,
    A: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    solver: str = "daqp",
    sense: np.ndarray | None = None,
) -> QPSolution:
    """:func:`solve_qp` for a problem given as arrays whose first ``len(f)`` bounds are simple
    bounds (DAQP's layout), C-contiguous (float64; ``sense`` int32, all inequalities when
    omitted): a controller's own buffers, the per-frame path without the problem's checks and
    copies."""
    if sense is None:
        sense = _inequalities(len(lower))
    if solver != "daqp":
        return solve_qp(QPProblem(H, f, A, lower, upper, sense), solver)
    x, _fval, exitflag, info = daqp.solve(H, f, A, upper, lower, sense, rho_soft=SOFT_RHO)
    found = exitflag in (1, 2)  # optimal, soft-optimal
    return QPSolution(x if found else None, found, int(exitflag), int(info["iterations"]), "daqp")


def _contiguous(a: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    """``a`` itself when it already is C-contiguous of ``dtype`` (most calls), else a copy."""
    if type(a) is np.ndarray and a.dtype == dtype and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=dtype)


def _solve_daqp(p: QPProblem) -> QPSolution:
    return solve_qp_arrays(_contiguous(p.H), _contiguous(p.f), _contiguous(p.A),
                           _contiguous(p.lower), _contiguous(p.upper), "daqp",
                           _contiguous(p.sense, np.int32))  # fmt: skip


def _solve_slsqp(p: QPProblem) -> QPSolution:
    n = len(p.f)
    Afull = np.vstack([np.eye(n), p.A])
    eq = p.sense == EQUALITY
    hi = ~eq & (p.upper < UNBOUNDED)
    lo = ~eq & (p.lower > -UNBOUNDED)
    cons = [
        {"type": "ineq", "fun": lambda x: p.upper[hi] - Afull[hi] @ x, "jac": lambda x: -Afull[hi]},
        {"type": "ineq", "fun": lambda x: Afull[lo] @ x - p.lower[lo], "jac": lambda x: Afull[lo]},
    ]
    if np.any(eq):
        cons.append(
            {"type": "eq", "fun": lambda x: Afull[eq] @ x - p.upper[eq], "jac": lambda x: Afull[eq]}
        )
    res = minimize(
        lambda x: 0.5 * x @ p.H @ x + p.f @ x,
        np.zeros(n),
        jac=lambda x: p.H @ x + p.f,
        constraints=cons,
        method="SLSQP",
        options={"maxiter": 200, "ftol": 1e-10},
    )
    y = Afull @ res.x
    viol = max(float(np.max(y - p.upper, initial=0.0)), float(np.max(p.lower - y, initial=0.0)))
    found = bool(res.success) and viol < 1e-6
    return QPSolution(res.x if found else None, found, int(res.status), int(res.nit), "slsqp")
