import numpy as np
import pytest

from solver.errors import QPError
from solver.qp import EQUALITY, SOFT, SOFT_RHO, QPProblem, solve_qp, solve_qp_arrays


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


def test_a_soft_row_gives_way_only_as_far_as_the_hard_rows_force():
    """A ``SOFT`` row that the hard rows contradict is broken by exactly the contradiction, the
    hard rows kept; as a hard row the problem has no solution. A soft row ``a x >= l`` the hard
    rows allow is the same QP with a free slack ``s`` on the row and
    ``s^2 / (2 SOFT_RHO a^T H^-1 a)`` in the cost (DAQP measures the slack in ``H``'s metric)."""
    p = _problem(2)
    n = len(p.f)
    A = np.vstack([p.A, np.eye(n)[:1]])  # x0 >= 1.5, but the simple bounds say x0 <= 1
    lower, upper = np.append(p.lower, 1.5), np.append(p.upper, 1e30)
    sense = np.append(p.sense, np.int32(SOFT)).astype(np.int32)
    sol = solve_qp(QPProblem(p.H, p.f, A, lower, upper, sense))
    assert sol.found
    assert sol.x[0] == pytest.approx(1.0, abs=1e-9)  # broken by 0.5, the least the bound allows
    assert p.A[0] @ sol.x == pytest.approx(0.3, abs=1e-9)
    assert np.all(p.A[1:] @ sol.x <= p.upper[n + 1 :] + 1e-9)
    sense[-1] = 0
    assert not solve_qp(QPProblem(p.H, p.f, A, lower, upper, sense)).found
    lower[-1], sense[-1] = 0.9, SOFT  # within the bounds (and binding: x0 is 0.07 without it)
    sol = solve_qp(QPProblem(p.H, p.f, A, lower, upper, sense))
    # the same with the slack as a variable: x0 + s >= 0.9
    H = np.zeros((n + 1, n + 1))
    H[:n, :n], H[n, n] = p.H, 1.0 / (SOFT_RHO * np.linalg.inv(p.H)[0, 0])
    A_s = np.zeros((A.shape[0], n + 1))
    A_s[:, :n], A_s[-1, n] = A, 1.0
    lo = np.concatenate([p.lower[:n], [-1e30], lower[n:]])
    up = np.concatenate([p.upper[:n], [1e30], upper[n:]])
    sense_s = np.concatenate([p.sense[:n], [0], sense[n:-1], [0]]).astype(np.int32)
    slack = solve_qp(QPProblem(H, np.append(p.f, 0.0), A_s, lo, up, sense_s))
    assert 0.9 - sol.x[0] > 1e-4  # given way a little
    np.testing.assert_allclose(sol.x, slack.x[:n], atol=1e-8)
