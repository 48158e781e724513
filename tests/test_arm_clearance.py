"""The arms kept out of the trunk, head, legs and each other
(:class:`solver.arm_clearance.ArmClearance`): its distances against MuJoCo's, its rows against
finite differences, the compiled and numpy paths against each other, and pushes whose arms went
through the body without it."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from solver import arm_clearance
from solver.arm_clearance import (
    ROWS_DROPPED,
    ROWS_HARD,
    ROWS_SOFT,
    ArmClearance,
    capsule_gaps,
    solve_in_stages,
    solve_keeping_arms_clear,
)
from solver.errors import QPInfeasibleError
from solver.posture import standing_pose
from solver.push import Push
from solver.simulate import SimulationConfig, simulate
from solver.step_config import StepConfig
from solver.stepping import simulate_stepping
from solver.validate import check_motion


def _random_state(character, rng, spread=0.8):
    """A pose with every hinge moved at random and a random velocity, kinematics and
    velocities computed."""
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = standing_pose(character)
    d.qpos[7:] += rng.normal(0.0, spread, m.nq - 7)
    d.qvel[:] = rng.normal(0.0, 1.0, m.nv)
    mujoco.mj_forward(m, d)
    return d


def _distances(character, arms, q):
    d = mujoco.MjData(character.model)
    d.qpos[:] = q
    mujoco.mj_kinematics(character.model, d)
    return arms.gaps(d)[:, 0].copy()


def test_pairs_leave_out_joined_bodies_only(character):
    """Every arm geom against the trunk, head and legs, but an upper arm and the thorax it
    hangs from, and against the other arm's."""
    arms = ArmClearance(character)
    m = character.model
    names = {
        (
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[a]),
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[b]),
        )
        for a, b in arms.pairs
    }
    assert len(names) == 6 * 8 - 2 + 3 * 3
    assert ("upper_arm_l", "thorax") not in names and ("upper_arm_r", "thorax") not in names
    assert ("forearm_l", "thorax") in names and ("hand_r", "thigh_l") in names
    assert ("hand_l", "forearm_r") in names and ("forearm_r", "hand_l") not in names


def test_distances_and_rates_match_mujoco_and_finite_differences(character):
    """Over random poses: each pair's distance is ``mj_geomDistance``'s, the nearest points
    lie that far apart along the normal, and the rate is the central difference of the
    distance along the velocity."""
    m = character.model
    arms = ArmClearance(character)
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(20):
        d = _random_state(character, rng)
        gaps = arms.gaps(d).copy()
        for (a, b), gap in zip(arms.pairs, gaps, strict=True):
            dist = mujoco.mj_geomDistance(m, d, int(a), int(b), 5.0, None)
            assert gap[0] == pytest.approx(dist, abs=1e-9)
            np.testing.assert_allclose(gap[1:4] - gap[4:7], gap[0] * gap[7:10], atol=1e-9)
        qp, qm = d.qpos.copy(), d.qpos.copy()
        mujoco.mj_integratePos(m, qp, d.qvel, h)
        mujoco.mj_integratePos(m, qm, d.qvel, -h)
        fd = (_distances(character, arms, qp) - _distances(character, arms, qm)) / (2 * h)
        np.testing.assert_allclose(gaps[:, 10], fd, atol=1e-5)


def _point_velocities(model, q, v, points):
    """World velocities of material points ``[(body, point in the body's frame)]`` at state
    ``(q, v)``."""
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = q, v
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    jac = np.zeros((3, model.nv))
    out = []
    for body, local in points:
        p = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
        mujoco.mj_jac(model, d, jac, None, p, body)
        out.append(jac @ v)
    return out


def test_a_row_predicts_the_distance_after_the_frame(character):
    """Each row is the pair's distance after one frame of semi-implicit Euler, as a function of
    the frame's accelerations ``a``: ``-dt^2 G a`` is its change from the coasting pose
    ``q (+) dt v`` to ``q (+) dt (v + dt a)`` (to the second order of ``dt^2 a``), and ``g``
    asks that distance to stay at least ``d - dt v_up`` (``v_up`` the braking's closing speed),
    never asking more than ``hardest_brake``: ``g = max((d(q (+) dt v) - d + dt v_up) / dt^2,
    -hardest_brake)``. Over random states and accelerations. In one frame's coasting (random
    speeds of 1 rad/s a joint) the normal turns and the nearest points slide: the distance
    leaves its rate's line by more than ten times the tolerance."""
    m = character.model
    arms = ArmClearance(character, reach_m=10.0)  # every pair gets a row
    rng = np.random.default_rng(11)
    dt = arms.dt
    worst = 0.0
    for _ in range(5):
        d = _random_state(character, rng, spread=0.5)
        q, v = d.qpos.copy(), d.qvel.copy()
        gaps = arms.gaps(d).copy()
        G, g = (x.copy() for x in arms.rows(d, v))
        assert len(g) == len(arms.pairs)
        room = gaps[:, 0] - arms.min_gap
        ad = arms.brake * dt
        v_up = np.where(room >= 0.0, -ad + np.sqrt(ad * ad + 2.0 * arms.brake
                                                   * np.maximum(room, 0.0)),
                        room / arms.open_tau)  # fmt: skip
        q_pred = q.copy()
        mujoco.mj_integratePos(m, q_pred, v, dt)
        coast = _distances(character, arms, q_pred)
        np.testing.assert_allclose(
            g,
            np.maximum((coast - gaps[:, 0] + dt * v_up) / dt**2, -arms.hardest),
            rtol=1e-9,
            atol=1e-6,
        )
        for _ in range(3):
            a = rng.normal(0.0, 5.0, m.nv)
            q_next = q.copy()
            mujoco.mj_integratePos(m, q_next, v + dt * a, dt)
            exact = _distances(character, arms, q_next)
            np.testing.assert_allclose(coast - dt**2 * (G @ a), exact, atol=1e-5)
        worst = max(worst, float(np.abs(coast - gaps[:, 0] - dt * gaps[:, 10]).max()))
    assert worst > 1e-4  # a frame's coasting is not linear in the rate: the test can tell


def test_compiled_and_numpy_paths_agree(character, monkeypatch):
    arms = ArmClearance(character, reach_m=0.2)
    rng = np.random.default_rng(5)
    for _ in range(10):
        d = _random_state(character, rng)
        gaps = arms.gaps(d).copy()
        G, g = (x.copy() for x in arms.rows(d, d.qvel))
        out = np.zeros_like(gaps)
        capsule_gaps(d.geom_xpos, d.geom_xmat, arms.pairs, arms._radius, arms._half, arms._body,
                     d.cvel, d.subtree_com[arms._root], out)  # fmt: skip
        np.testing.assert_allclose(out, gaps, atol=1e-12)
        monkeypatch.setattr(arm_clearance.step_kernels, "AVAILABLE", False)
        Gn, gn = arms.rows(d, d.qvel)
        np.testing.assert_allclose(Gn, G, atol=1e-12)
        np.testing.assert_allclose(gn, g, rtol=1e-10, atol=1e-9)
        monkeypatch.setattr(arm_clearance.step_kernels, "AVAILABLE", True)


def test_a_frame_with_no_solution_keeps_what_it_can(character):
    """The arms' rows first; with no solution, soft (``solve(soft=rows)``); only where that
    fails too, without them: balance first."""
    g = np.array([1.0, -5.0, -6.0, 2.0])
    rows = slice(1, 3)

    def solve(hard_ok, soft_ok):
        def run(soft=None):
            if g[rows].max() < 1e30 and not (soft_ok if soft == rows else hard_ok):
                raise QPInfeasibleError("no solution")
            return ("soft" if soft == rows else "hard", g[rows].copy())

        return run

    kept = solve_keeping_arms_clear(None, g, 3, rows, solve(True, True))
    assert kept[0] == "hard" and kept[1].tolist() == [-5, -6]
    kept = solve_keeping_arms_clear(None, g, 3, rows, solve(False, True))
    assert kept[0] == "soft" and kept[1].tolist() == [-5, -6]
    kept = solve_keeping_arms_clear(None, g, 3, rows, solve(False, False))
    assert kept[0] == "hard" and kept[1].min() == 1e30  # dropped
    g[rows] = (-5.0, -6.0)
    with pytest.raises(QPInfeasibleError):
        solve_keeping_arms_clear(None, g, 3, slice(0, 0), solve(False, False))


def test_the_stages_go_hard_soft_dropped_from_where_they_start():
    """:func:`solve_in_stages` (the feet-planted loop's and :func:`solve_keeping_arms_clear`'s
    order): the first stage from ``first`` whose QP has a solution, and the dropped stage's
    error when none has one."""

    def solvable_from(k):
        tried = []

        def solve(stage):
            tried.append(stage)
            if stage < k:
                raise QPInfeasibleError(f"stage {stage}")
            return (f"solved at {stage}",)

        return solve, tried

    for k in (ROWS_HARD, ROWS_SOFT, ROWS_DROPPED):
        solve, tried = solvable_from(k)
        assert solve_in_stages(solve) == ((f"solved at {k}",), k)
        assert tried == list(range(k + 1))
    solve, tried = solvable_from(ROWS_DROPPED)
    assert solve_in_stages(solve, ROWS_SOFT)[1] == ROWS_DROPPED and tried == [1, 2]
    solve, tried = solvable_from(ROWS_DROPPED + 1)
    with pytest.raises(QPInfeasibleError, match="stage 2"):
        solve_in_stages(solve)
    assert tried == [0, 1, 2]


def test_the_task_qp_breaks_soft_rows_only_as_far_as_it_must(character, monkeypatch):
    """The task QP's soft rows (the arms' rows when they leave no solution): on real single-
    and double-support frames of Fig. 9, a row asking a shoulder for 1 rad/s^2 more than its
    bound is broken by just that, every hard row kept, on the reduced path and through the SVD
    null space; as a hard row it leaves no solution."""
    from solver import task_qp

    frames = {}
    solve = task_qp.solve_task_qp

    def spy(base, qp, G, g, *args):
        n = qp.Jc.shape[0]
        if n not in frames:
            frozen = task_qp.TaskQP(*(np.array(getattr(qp, f)) for f in qp.__slots__))
            frames[n] = (base, frozen, G.copy(), g.copy(), args[0])
        return solve(base, qp, G, g, *args)

    monkeypatch.setattr(task_qp, "solve_task_qp", spy)
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.1)
    simulate_stepping(
        character, push, SimulationConfig(total_s=1.0), StepConfig(timing="immediate")
    )
    assert sorted(frames) == [6, 12]
    for base, qp, G, g, what in frames.values():
        j = int(np.searchsorted(base.hinges, character.dofs("shoulder_l")[0]))
        h = base.hinges[j]
        row = np.zeros(character.nv)
        row[h] = -1.0  # a_h >= hi + 1
        G2, g2 = np.vstack([G, row]), np.append(g, -(qp.hi[j] + 1.0))
        soft = slice(len(g), len(g) + 1)
        for reduced in (True, False):
            monkeypatch.setattr(base, "hinges_after_root", reduced)
            with pytest.raises(QPInfeasibleError):
                solve(base, qp, G2, g2, what)
            qacc, _ = solve(base, qp, G2, g2, what, None, soft)
            assert qacc[h] == pytest.approx(qp.hi[j], abs=1e-6)
            assert np.all(G @ qacc <= g + 1e-6 * (1 + np.abs(g)))
            np.testing.assert_allclose(qp.Jc @ qacc, qp.bc, atol=1e-8)


def test_the_feet_planted_qp_breaks_soft_rows_only_as_far_as_it_must(character, monkeypatch):
    """The feet-planted QP's soft rows, as the task QP's: a row asking a shoulder for 1 rad/s^2
    more than its bound, on a standing frame moving at a random velocity, is broken by just
    that, the ground rows and both soles' contact rows kept, by DAQP and by the SVD fallback;
    as a hard row it leaves no solution."""
    from solver import balance
    from solver.balance import BalanceConfig, FeetPlantedController
    from solver.qp import QPSolution

    q = standing_pose(character)
    ctrl = FeetPlantedController(character, q, BalanceConfig())
    ctrl.plant(q)
    v = np.random.default_rng(3).normal(0.0, 0.3, character.nv)
    ctrl.dyn.update(q, v)
    Jc, bc = (x.copy() for x in ctrl.contact_rows())
    wmap = ctrl.dyn.ground_wrench_map(np.zeros(character.nv))
    G, g = ctrl.physics_rows(wmap, ctrl.polygon, 0.005)
    lower, upper = ctrl.acc_bounds(q, v)
    j = int(np.searchsorted(ctrl.hinges, character.dofs("shoulder_l")[0]))
    h = ctrl.hinges[j]
    row = np.zeros(character.nv)
    row[h] = -1.0  # a_h >= upper + 1
    G2, g2 = np.vstack([G, row]), np.append(g, -(upper[j] + 1.0))
    a_pd = np.zeros(character.nv)
    with pytest.raises(QPInfeasibleError):
        ctrl._solve("qp", a_pd, Jc, bc, G2, g2, lower, upper)
    solve_qp = balance.solve_qp
    for daqp_first in (True, False):
        calls = []

        def first_fails(problem, solver="daqp", calls=calls, daqp_first=daqp_first):
            calls.append(solver)
            if len(calls) == 1 and not daqp_first:  # as DAQP does on rank-deficient rows
                return QPSolution(None, False, -1, 0, solver)
            return solve_qp(problem, solver)

        monkeypatch.setattr(balance, "solve_qp", first_fails)
        qacc, _ = ctrl._solve(
            "qp", a_pd, Jc, bc, G2, g2, lower, upper, None, slice(len(g), len(g) + 1)
        )
        assert len(calls) == (1 if daqp_first else 2)
        assert qacc[h] == pytest.approx(upper[j], abs=1e-6)
        assert np.all(G @ qacc <= g + 1e-6)
        np.testing.assert_allclose(Jc @ qacc, bc, atol=1e-6)


@pytest.mark.parametrize(
    "heading, force, duration, stepping",
    [("left", 300.0, 0.1, False), ("forward", 300.0, 0.4, True), ("left", 400.0, 0.1, True)],
)
def test_the_arms_stay_out_of_the_body(character, heading, force, duration, stepping):
    """A sideways push absorbed feet planted (the trunk bends onto the hanging arm), Fig. 7
    (the arms swing hard over the first step) and a side step: the arms stay out of the body
    (the rows keep 1 cm where their braking allows), where without the rows they went 7-14 cm
    into it. Physically valid either way."""
    push = Push.from_heading(force, heading, start_s=0.2, duration_s=duration)
    gap = {}
    for on in (True, False):
        cfg = SimulationConfig(total_s=3.0)
        cfg.balance = replace(cfg.balance, arm_clearance=on)
        res = (simulate_stepping(character, push, cfg, StepConfig()) if stepping
               else simulate(character, push, cfg))  # fmt: skip
        assert res.outcome == ("stepped" if stepping else "balanced")
        rep = check_motion(res.motion)
        assert rep.ok(), rep
        gap[on] = rep.min_arm_clearance
    assert gap[True] > 0.0, gap
    assert gap[False] < -0.05, gap


@pytest.mark.parametrize("heading, force", [("left", 250.0), ("forward", 400.0)])
def test_an_arm_sliding_along_a_swinging_leg_stays_out(character, heading, force):
    """0.2 s pushes whose arms slide along the body fast: left 250 N's hand down the swinging
    thigh, forward 400 N's arms as the trunk pitches over a running step. With the rows at
    the current pose (the normal's turning and the nearest points' sliding left out) they went
    20.4 and 19 mm in, every row satisfied; at the pose after the frame they keep the full
    1 cm gap (to half a millimetre), and the motion is valid."""
    push = Push.from_heading(force, heading, start_s=0.2, duration_s=0.2)
    res = simulate_stepping(character, push, SimulationConfig(total_s=3.0), StepConfig())
    assert res.outcome == "stepped", res.summary.get("reason")
    rep = check_motion(res.motion)
    assert rep.ok(), rep
    assert rep.min_arm_clearance >= ArmClearance(character).min_gap - 5e-4, rep.min_arm_clearance


def test_a_fall_keeps_the_arms_out_of_the_body(character):
    """The passive fall's contacts take the arms' pairs too: falling sideways, an arm meets
    the trunk instead of passing into it (the fall's frames within 3 mm)."""
    push = Push.from_heading(400.0, "left", start_s=0.2, duration_s=0.4)
    res = simulate_stepping(character, push, SimulationConfig(total_s=2.5), StepConfig())
    assert res.outcome == "fell"
    fall = np.flatnonzero(res.motion.phase == "fall")
    assert len(fall) > 50
    arms = ArmClearance(character)
    gaps = [_distances(character, arms, res.motion.qpos[k]).min() for k in fall]
    assert min(gaps) > -0.003, min(gaps)
