"""The passive fall that follows a failed recovery (``StepConfig.passive_fall``)."""

import mujoco
import numpy as np
import pytest

from solver.character import default_character
from solver.errors import FallUnstableError, InvalidInputError
from solver.passive_fall import FallConfig, _fall_model, simulate_fall
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.stepping import StepConfig, simulate_stepping
from solver.validate import check_motion, leg_clearance, leg_geom_pairs

PUSH = Push.from_heading(600.0, "forward", start_s=0.2, duration_s=0.2)


@pytest.fixture(scope="module")
def character():
    return default_character()


@pytest.fixture(scope="module")
def fell(character):
    return simulate_stepping(character, PUSH, SimulationConfig(total_s=4.0), StepConfig())


def test_a_fall_goes_on_to_the_ground_and_lies_still(character, fell):
    """Forward 600 N x 0.2 s falls in its first swing (0.63 s). From there the motion goes on
    to the end of the 4 s as the passive fall: phase ``fall``, neither foot planted, and the
    body ends lying on the ground (CoM below a fifth of its standing height), still, its weight
    carried by the ground's contacts."""
    m, s = fell.motion, fell.summary
    assert fell.outcome == "fell" and s["reason"]
    k = s["fell_frame"]
    assert 0 < k < len(m.time) == round(4.0 / m.dt) + 1
    assert set(m.phase[k:]) == {"fall"} and "fall" not in set(m.phase[:k])
    assert not m.support[k:].any()
    assert m.com[-1, 2] < 0.2 * m.com[0, 2]
    assert np.linalg.norm(m.com[-1] - m.com[-2]) / m.dt < 0.01
    assert m.grf[-1, 2] == pytest.approx(character.total_mass * 9.81, rel=0.01)
    assert np.isnan(m.zmp[k:]).all()


def test_the_fall_keeps_the_motion_files_integration_and_its_controlled_frames_valid(fell):
    """The fall's frames follow the motion file's convention from its positions (``qvel`` and
    ``qacc`` against ``qpos``, across the seam too); the frames before it pass every check."""
    rep = check_motion(fell.motion)
    assert rep.max_qvel_error < 1e-9 and rep.max_qacc_error < 1e-9
    assert rep.min_normal_force > 0.0 and rep.max_cop_outside <= 1e-4
    assert rep.max_foot_drift <= 1e-3 and rep.min_leg_clearance >= 5e-3


def test_the_body_lands_on_the_ground_not_through_it_and_the_legs_stay_apart(character, fell):
    """MuJoCo's contacts are soft: on the impact the body sinks at most 20 mm into the ground
    (15 mm here, the swing sole slamming down; 42 mm at MuJoCo's default contact stiffness)
    and the legs at most 2 mm into each other (they collide with each other, not only with the
    ground)."""
    m = fell.motion
    k = fell.summary["fell_frame"]
    fm = _fall_model(character, m.qpos[k], FallConfig(), m.dt)
    d = mujoco.MjData(fm)
    pairs = leg_geom_pairs(character)
    deepest, legs = 0.0, np.inf
    for j in range(k, len(m.time)):
        d.qpos[:] = m.qpos[j]
        mujoco.mj_forward(fm, d)
        deepest = min([deepest] + [d.contact[i].dist for i in range(d.ncon)])
        legs = min(legs, leg_clearance(fm, d, pairs))
    assert -0.02 < deepest < 0.0  # it does land
    assert legs > -0.002


def test_the_push_goes_on_acting_in_the_fall(character):
    """45 deg 500 N x 0.4 s falls at 0.53 s, before its push ends at 0.60 s: the fall's frames
    carry the push on (MuJoCo applies it at the pushed point) until it ends."""
    push = Push.from_heading(500.0, 45.0, start_s=0.2, duration_s=0.4)
    res = simulate_stepping(character, push, SimulationConfig(total_s=2.0), StepConfig())
    assert res.outcome == "fell"
    m, k = res.motion, res.summary["fell_frame"]
    assert k * m.dt < push.end_s
    for j in range(k, len(m.time)):
        np.testing.assert_allclose(m.push_force[j], push.force_at(m.time[j]))
    assert np.any(np.linalg.norm(m.push_force[k:], axis=1) > 0.0)


def test_without_the_passive_fall_the_motion_ends_where_the_controllers_gave_up(character, fell):
    res = simulate_stepping(character, PUSH, SimulationConfig(total_s=3.0),
                            StepConfig(passive_fall=False))  # fmt: skip
    assert res.summary["fell_frame"] == len(res.motion.time) == fell.summary["fell_frame"]
    np.testing.assert_array_equal(res.motion.qpos, fell.motion.qpos[: len(res.motion.time)])


def test_an_unstable_fall_leaves_the_motion_where_the_balance_gave_up(character, fell,
                                                                     monkeypatch):  # fmt: skip
    """If MuJoCo's integration of the fall blows up, the motion ends at the fall's frame (as
    with the passive fall off) and the summary says why (``fall_note``)."""
    from solver import stepping

    def unstable(*_args, **_kw):
        raise FallUnstableError("the passive fall went unstable at t=1.00 s")

    monkeypatch.setattr(stepping, "simulate_fall", unstable)
    res = simulate_stepping(character, PUSH, SimulationConfig(total_s=3.0), StepConfig())
    assert res.outcome == "fell"
    assert len(res.motion.time) == res.summary["fell_frame"] == fell.summary["fell_frame"]
    assert "unstable" in res.summary["fall_note"]


def test_a_standing_body_given_no_velocity_settles_where_it_stands(character):
    """The fall's springs hold the pose they start from: a body set down standing and still,
    unpushed, is still nearly upright 1 s later (it topples slowly, as a stiff body does),
    where a limp one (``stiffness`` 0) has sunk at its knees and hips."""
    q = character.model.qpos0.copy()
    none = Push.from_heading(1.0, "forward", start_s=100.0, duration_s=0.1)  # never acts
    held = simulate_fall(character, q, np.zeros(character.nv), 0.0, 100, none)
    limp = simulate_fall(character, q, np.zeros(character.nv), 0.0, 100, none,
                         FallConfig(stiffness=0.0))  # fmt: skip
    assert held.com[-1, 2] > 0.95 * held.com[0, 2]  # 1 s: 0.918 of 0.949 m
    assert limp.com[-1, 2] < 0.92 * limp.com[0, 2]  # 0.854 m


@pytest.mark.parametrize("field, value", [("stiffness", -1.0), ("damping", float("nan")),
                                          ("friction", -0.1), ("substeps", 0)])  # fmt: skip
def test_fall_config_refuses_bad_values(field, value):
    with pytest.raises(InvalidInputError, match=field):
        FallConfig(**{field: value})
