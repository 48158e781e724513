import numpy as np
import pytest

from solver.errors import QPError
from solver.qp import EQUALITY, QPProblem, solve_qp, solve_qp_arrays


def _problem(seed):
    rng = np.random.default_rng(seed)
    n = 12
    L = rng.normal(size=(n, n))
    H = L @ L.T + n * np.eye(n)
    f = rng.normal(size=n)
    A = rng.normal(size=(6, n))
    lower = np.concatenate([np.full(n, -1.0), [0.3], np.full(5, -1e30)])
    upper = np.concatenate([np.full(n, 1.0), [0.3], rng.uniform(0.0, 1.0, 5)])
    sense = np.zeros(n + 6, dtype=np.int32)
    sense[n] = EQUALITY
    return QPProblem(H, f, A, lower, upper, sense)


@pytest.mark.parametrize("seed", range(5))
def test_daqp_agrees_with_slsqp_and_satisfies_constraints(seed):
    p = _problem(seed)
    a, b = solve_qp(p, "daqp"), solve_qp(p, "slsqp")
    assert a.found and b.found
    np.testing.assert_allclose(a.x, b.x, atol=1e-4)
    assert p.A[0] @ a.x == pytest.approx(0.3, abs=1e-9)
    assert np.all(p.A[1:] @ a.x <= p.upper[13:] + 1e-9)


def test_infeasible_is_reported():
    p = _problem(0)
    p.lower[0] = 2.0  # x0 >= 2 but x0 <= 1
    assert not solve_qp(p, "daqp").found


def test_unknown_solver():
    with pytest.raises(QPError, match="unknown QP solver"):
        solve_qp(_problem(0), "cvxpy")


@pytest.mark.parametrize("solver", ["daqp", "slsqp"])
def test_array_path_solves_the_same_problem(solver):
    """``solve_qp_arrays`` (the controllers' per-frame path, inequalities only) gives what
    ``solve_qp`` gives for the same problem, and reports infeasibility the same way."""
    p = _problem(1)
    lower, upper = p.lower.copy(), p.upper.copy()
    lower[12], upper[12] = -1e30, 0.3  # the equality row as an inequality
    a = solve_qp(QPProblem(p.H, p.f, p.A, lower, upper), solver)
    b = solve_qp_arrays(p.H, p.f, p.A, lower, upper, solver)
    assert a.found and b.found
    np.testing.assert_allclose(b.x, a.x, atol=1e-9)
    lower[0] = 2.0  # x0 >= 2 but x0 <= 1
    assert not solve_qp_arrays(p.H, p.f, p.A, lower, upper, solver).found
