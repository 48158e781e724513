"""The thorax's tilt bound (:class:`solver.tilt_bound.TiltBound`) against finite differences,
and in a push whose trunk folds without it."""

import math

import mujoco
import numpy as np
import pytest

from solver.posture import standing_pose
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.step_config import StepConfig
from solver.stepping import simulate_stepping
from solver.tilt_bound import TiltBound
from solver.validate import tilt_from_vertical_deg


def _tilt_cosine_and_rate(model, q, v, body):
    """``(s, s')``: the cosine of ``body``'s tilt and its rate, from MuJoCo's kinematics."""
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = q, v
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    jr = np.zeros((3, model.nv))
    mujoco.mj_jacBody(model, d, None, jr, body)
    z = d.xmat[body].reshape(3, 3)[:, 2]
    return float(z[2]), float(np.cross(jr @ v, z)[2])


def test_tilt_row_is_the_tilt_acceleration(character):
    """The row's ``s'' = -G a + (g - (v_up + s')/dt)`` against finite differences of the
    rate of the tilt's cosine along ``(v, a)`` from a random state, for three accelerations."""
    m = character.model
    body = character.body_id("thorax")
    rng = np.random.default_rng(3)
    q = standing_pose(character)
    q[7:] += rng.uniform(-0.3, 0.3, m.nq - 7)
    v = rng.normal(0.0, 1.0, m.nv)
    bound = TiltBound(m, body, math.radians(60.0), 30.0)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, v
    mujoco.mj_forward(m, d)
    row = np.zeros(m.nv)
    g = bound.write(d, v, row)
    s, s_dot = _tilt_cosine_and_rate(m, q, v, body)
    assert s == pytest.approx(math.cos(bound.tilt(d)), abs=1e-12)
    ad = bound.amax * bound.dt
    v_up = -ad + math.sqrt(ad * ad + 2.0 * bound.amax * max(s - bound.s_min, 0.0))
    v_up = max(v_up, -s_dot - ad)
    drift = g - (v_up + s_dot) / bound.dt  # s'' at a = 0
    h = 1e-6
    for _ in range(3):
        a = rng.normal(0.0, 5.0, m.nv)
        qh = q.copy()
        mujoco.mj_integratePos(m, qh, v, h)
        _, s_dot_h = _tilt_cosine_and_rate(m, qh, v + h * a, body)
        fd = (s_dot_h - s_dot) / h
        assert -row @ a + drift == pytest.approx(fd, abs=1e-4 * max(1.0, abs(fd)))


def test_thorax_tilt_bound_holds_while_stepping(character):
    """Forward 420 N x 0.2 s at the pelvis, three steps: braking the fall with the trunk, the
    QPs pitch the thorax 97 deg from the vertical without the bound (the spine near its full
    flexion); with it (``StepConfig.thorax_tilt_max``, 60 deg) it stops there, braked before
    the bound, and the run keeps its steps, stays valid and ends upright and still. (Forward
    400 N x 0.2 s showed it, 70 deg without the bound, before the arms were kept out of the
    body; then 400 N x 0.15 s, 77 deg, until the arms' rows were taken from 4 cm: 63 deg; then
    370 N x 0.17 s at the thorax, 93 deg, until the arms' rows were made position-level:
    64 deg.)"""
    from test_stepping import assert_upright_and_still, check_physical_validity

    push = Push.from_heading(420.0, "forward", start_s=0.2, duration_s=0.2)
    tilt = {}
    for cap in (StepConfig().thorax_tilt_max, float("inf")):
        res = simulate_stepping(character, push, SimulationConfig(total_s=3.0),
                                StepConfig(thorax_tilt_max=cap))  # fmt: skip
        assert res.outcome == "stepped" and res.summary["steps"] == 3, res.summary.get("reason")
        tilt[cap] = float(tilt_from_vertical_deg(res.motion, "thorax").max())
        if math.isfinite(cap):
            assert tilt[cap] <= math.degrees(cap) + 0.05
            assert_upright_and_still(character, res)
            check_physical_validity(character, res.motion, push)
    assert tilt[float("inf")] > 75.0, tilt


def test_a_fall_the_bound_causes_names_it(character):
    """Fig. 7's push with the thorax held within 10 deg: the second swing has no valid motion,
    and the reason says the frame had one without the bound (the thorax then 4 deg from it)."""
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.4)
    res = simulate_stepping(character, push, SimulationConfig(total_s=3.0),
                            StepConfig(thorax_tilt_max=math.radians(10.0)))  # fmt: skip
    assert res.outcome == "fell"
    assert (
        "this frame is solvable without the thorax's tilt bound (10 deg)" in res.summary["reason"]
    )
