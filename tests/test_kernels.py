"""The compiled PD frame and QP assembly (:mod:`solver.kernels`) against the numpy path."""

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from solver import kernels
from solver.balance import BalanceConfig
from solver.dynamics import Dynamics
from solver.posture import standing_pose
from solver.push import Push
from solver.simulate import SimulationConfig, simulate


def test_numba_is_installed():
    """numba is a pinned dependency: without it the controller silently runs the slow path."""
    assert kernels.AVAILABLE


def test_environment_switch_forces_the_numpy_path():
    """``STEPBALANCE_NUMBA=0`` (for benchmarks of the path Blender runs) disables every kernel."""
    code = "import solver.kernels as k, solver.step_kernels as s; print(k.AVAILABLE, s.AVAILABLE)"
    env = {**os.environ, "STEPBALANCE_NUMBA": "0"}
    root = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True,
                         text=True, check=True)  # fmt: skip
    assert out.stdout.split() == ["False", "False"]


def test_tree_factorisation_solves_the_mass_matrix(character):
    rng = np.random.default_rng(0)
    q = standing_pose(character)
    q[7:] += rng.uniform(-0.3, 0.3, character.model.nq - 7)
    dyn = Dynamics(character)
    dyn.update(q, np.zeros(character.nv))
    nv = character.nv
    LD = np.zeros((nv, nv))
    parent = np.asarray(character.model.dof_parentid, dtype=np.int64)
    kernels._tree_ldl(dyn.M, parent, LD)
    Y = rng.normal(size=(4, nv))
    X = Y.copy()
    kernels._tree_solve_rows(LD, parent, X)
    np.testing.assert_allclose(X, np.linalg.solve(dyn.M, Y.T).T, rtol=1e-9, atol=1e-10)


def test_pose_error_matches_mujoco_quaternion_difference():
    rng = np.random.default_rng(2)
    for _ in range(20):
        q0 = rng.normal(size=4)
        q0 /= np.linalg.norm(q0)
        q1 = q0.copy()
        mujoco.mju_quatIntegrate(q1, rng.normal(scale=0.3, size=3), 1.0)
        R0, R1 = np.zeros(9), np.zeros(9)
        mujoco.mju_quat2Mat(R0, q0)
        mujoco.mju_quat2Mat(R1, q1)
        expected_body = np.zeros(3)
        mujoco.mju_subQuat(expected_body, q1, q0)
        expected = R1.reshape(3, 3) @ expected_body
        pos0, pos1 = rng.normal(size=3), rng.normal(size=3)
        e = np.zeros(6)
        kernels._pose_error(pos1, R1, pos0, R0, e)
        np.testing.assert_allclose(e[:3], pos1 - pos0, atol=1e-15)
        np.testing.assert_allclose(e[3:], expected, atol=1e-12)


@pytest.mark.parametrize(
    "push, strategy",
    [
        (Push.from_heading(300.0, "forward", duration_s=0.1), "whole_body"),  # Fig. 8: QP frames
        (Push.from_heading(290.0, "left", duration_s=0.1), "whole_body"),
        (Push.from_heading(250.0, "backward", duration_s=0.1), "ankle"),
        (Push.from_heading(250.0, 45.0, duration_s=0.2), "whole_body"),  # the twist rows bind
    ],
)
def test_compiled_and_numpy_paths_make_the_same_motion(character, push, strategy):
    runs = {}
    for compiled in (True, False):
        balance = BalanceConfig(strategy=strategy, compiled=compiled)
        runs[compiled] = simulate(character, push, SimulationConfig(total_s=1.5, balance=balance))
    fast, slow = runs[True].motion, runs[False].motion
    assert (fast.phase == slow.phase).all()
    assert {"qp", "delay"} & set(fast.phase.tolist()), "the QP path is exercised"
    np.testing.assert_allclose(fast.qpos, slow.qpos, atol=1e-9)
    np.testing.assert_allclose(fast.qacc, slow.qacc, atol=1e-6)
    np.testing.assert_allclose(fast.zmp, slow.zmp, atol=1e-9)
    np.testing.assert_allclose(runs[True].zmp_margin_m, runs[False].zmp_margin_m, atol=1e-9)


def test_compiled_path_serves_stepping_controllers(character):
    """Stepping's double-support controller has its own contact rows (and may have its own
    bounds): the kernel takes them as given and the motion is the numpy path's."""
    from solver.stepping import StepConfig, simulate_stepping

    push = Push.from_heading(300.0, "forward", duration_s=0.1)
    runs = {}
    for compiled in (True, False):
        cfg = SimulationConfig(total_s=1.5, balance=BalanceConfig(compiled=compiled))
        runs[compiled] = simulate_stepping(character, push, cfg, StepConfig(timing="immediate"))
    fast, slow = runs[True].motion, runs[False].motion
    assert runs[True].summary["steps"] >= 1
    assert (fast.phase == slow.phase).all()
    np.testing.assert_allclose(fast.qpos, slow.qpos, atol=1e-8)


def test_building_blocks_match_their_numpy_forms(character):
    """The small kernels behind ``ground_wrench_map``, ``physics_rows``, ``acc_bounds`` and
    ``GroundWrenchMap.evaluate`` against the numpy expressions used without numba."""
    from solver.balance import FeetPlantedController
    from solver.dynamics import wrench_force_zmp

    rng = np.random.default_rng(5)
    q = standing_pose(character)
    ctrl = FeetPlantedController(character, q, BalanceConfig())
    ctrl.plant(q)
    q = q.copy()
    q[7:] += rng.uniform(-0.2, 0.2, character.model.nq - 7)
    v = rng.normal(0.0, 0.5, character.nv)
    dyn = ctrl.dyn
    dyn.update(q, v)
    qfrc = rng.normal(size=character.nv)
    wmap = dyn.ground_wrench_map(qfrc)
    L = dyn.wrench_rows()
    np.testing.assert_allclose(wmap.A, L @ dyn.M[:6], atol=1e-12)
    np.testing.assert_allclose(wmap.b, L @ (dyn.bias[:6] - qfrc[:6]), atol=1e-12)
    P, c = ctrl._row_projection(ctrl.polygon, 0.005)
    G, g = ctrl.physics_rows(wmap, ctrl.polygon, 0.005)
    np.testing.assert_allclose(G, P @ wmap.A, atol=1e-12)
    np.testing.assert_allclose(g, c - P @ wmap.b, atol=1e-12)
    a = rng.normal(size=character.nv)
    grf, zmp = wmap.evaluate(a)
    grf_np, zmp_np = wrench_force_zmp(wmap.A @ a + wmap.b)
    np.testing.assert_allclose(grf, grf_np, atol=1e-12)
    np.testing.assert_allclose(zmp, zmp_np, atol=1e-12)
    lower, upper = ctrl.acc_bounds(q, v)
    dt, amax = ctrl.dt, ctrl.config.max_joint_acc
    free = q[ctrl._hinge_qadr] + dt * v[6:]
    up = np.minimum(amax, (ctrl.q_hi - free) / dt**2)
    np.testing.assert_allclose(upper, up)
    np.testing.assert_allclose(lower, np.minimum(np.maximum(-amax, (ctrl.q_lo - free) / dt**2), up))


def test_twist_row_kernels_match_their_numpy_forms(character):
    """The lazy twist rows' kernels (``twist_frame``, ``twist_rows_into``, ``twist_check``)
    against their numpy forms, on a real state and the octagonal cone of a sole."""
    from solver import step_kernels
    from solver.lazy_twist import LazyTwistRows
    from solver.support import sole_corners_world
    from solver.wrench_cone import twist_rows

    if not step_kernels.AVAILABLE:
        pytest.skip("numba not installed")
    rng = np.random.default_rng(8)
    q = standing_pose(character)
    q[7:] += rng.uniform(-0.2, 0.2, character.model.nq - 7)
    v = rng.normal(0.0, 0.5, character.nv)
    dyn = Dynamics(character)
    dyn.update(q, v)
    qfrc = rng.normal(size=character.nv)
    wmap = dyn.ground_wrench_map(qfrc)
    P = twist_rows(sole_corners_world(character, dyn.data, "l")[:, :2], 0.8)
    lazy = LazyTwistRows(P, character.nv)
    lazy.frame(dyn, wmap, qfrc)
    row, const = dyn.ground_twist_row(qfrc)
    np.testing.assert_allclose(lazy._A6, np.vstack([wmap.A, row]), atol=1e-12)
    np.testing.assert_allclose(lazy._b6, np.append(wmap.b, const), atol=1e-12)
    lazy.active[::3] = True
    G0, g0 = lazy.head(2)
    G0[:], g0[:] = 1.0, 2.0
    G, g = lazy.with_rows(2)
    Pa = P[lazy.active]
    np.testing.assert_allclose(G[2:], Pa @ lazy._A6, atol=1e-9)
    np.testing.assert_allclose(g[2:], -(Pa @ lazy._b6), atol=1e-9)
    assert (G[:2] == 1.0).all() and (g[:2] == 2.0).all()
    qacc = rng.normal(0.0, 20.0, character.nv)
    value = P @ (lazy._A6 @ qacc + lazy._b6)
    assert (value > 0).any() and (value < 0).any()  # a case with both kinds of rows
    before = lazy.active.copy()
    accepted = lazy.accept(qacc)
    assert accepted == (not ((value > lazy.TOL_N) & ~before).any())
    np.testing.assert_array_equal(
        lazy.active, before | (value > lazy.TOL_N) if not accepted else value > -lazy.KEEP_N
    )
