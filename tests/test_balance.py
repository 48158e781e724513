"""Feet-planted balance: scenarios of issue 2, each checked for contact physics."""

from dataclasses import replace

import numpy as np
import pytest

from solver.push import Push
from solver.simulate import SimulationConfig, simulate
from solver.validate import check_motion, tilt_from_vertical_deg

SCENARIOS = [
    (0.0, 0.1, "forward"),
    (25.0, 0.1, "forward"),
    (300.0, 0.1, "forward"),
    (290.0, 0.1, "backward"),
    (290.0, 0.1, "left"),
    (290.0, 0.1, "right"),
    (300.0, 0.4, "forward"),
    (800.0, 0.1, "forward"),
]


def test_no_push_stands_still(run):
    r = run(0.0)
    m = r.motion
    assert r.outcome == "balanced"
    assert np.abs(m.qpos[:, 7:] - m.qpos[0, 7:]).max() < 1e-6
    np.testing.assert_allclose(m.zmp[:, :2], m.com[:, :2], atol=1e-6)


def test_small_push_is_absorbed_by_pd(run):
    r = run(25.0)
    assert r.outcome == "balanced"
    assert set(r.motion.phase) == {"pd"}


def test_fig8_300n_01s_balanced_with_qp(run):
    r = run(300.0)
    m = r.motion
    assert r.outcome == "balanced"
    assert r.summary["qp_frames"] > 0
    assert np.linalg.norm(m.com[-1, :2] - m.com[0, :2]) < 0.02
    assert np.abs(m.qvel[-1]).max() < 0.05


def test_a_run_too_short_to_decide_says_so(character, run):
    """Balanced over 3 s: no warning. Ended 0.15 s after a push that will need a step, with
    the capture point still outside the feet: the outcome is ``balanced`` (nothing failed in
    the time simulated) and the summary warns that the end does not show how it ends."""
    assert "warning" not in run(300.0).summary
    push = Push.from_heading(600.0, "forward", start_s=0.0, duration_s=0.15)
    short = simulate(character, push, SimulationConfig(total_s=0.35))
    assert short.outcome == "balanced"
    assert "capture point outside" in short.summary["warning"]
    # Decided over a longer time (stepping's prediction), the same run reads needs_step.
    decided = simulate(character, push, SimulationConfig(total_s=0.35), decide_until_s=3.0)
    assert decided.outcome == "needs_step" and "warning" not in decided.summary
    n = len(decided.motion.qpos)
    np.testing.assert_array_equal(decided.motion.qpos, short.motion.qpos[:n])


@pytest.mark.parametrize("direction", ["backward", "left", "right"])
def test_other_directions_balanced(run, direction):
    # Limits (experiments/feet_planted_sweep.py): about 322 N forward, 297 N backward, 331 N
    # sideways; 290 N is within all of them.
    r = run(290.0, 0.1, direction)
    assert r.outcome == "balanced"
    assert np.linalg.norm(r.motion.com[-1, :2] - r.motion.com[0, :2]) < 0.02


@pytest.mark.parametrize("direction", ["left", "right"])
def test_sideways_push_does_not_drift_along_the_feet(character, run, direction):
    """A sideways push moves the body sideways only: during the reaction delay the ZMP stays
    at the support point nearest the PD motion's own (``delay_cop_weight``). Without that task
    the delay's QP put the ZMP on the front corner of the feet and the CoM drifted ~4 cm
    backward while it moved 5 cm sideways."""
    r = run(250.0, 0.1, direction)
    assert r.outcome == "balanced"
    dx = r.motion.com[:, 0] - r.motion.com[0, 0]
    assert np.abs(dx).max() < 0.005
    cfg = SimulationConfig(total_s=1.0)
    cfg.balance = replace(cfg.balance, delay_cop_weight=0.0)
    push = Push.from_heading(250.0, direction, start_s=0.2, duration_s=0.1)
    off = simulate(character, push, cfg)
    assert np.abs(off.motion.com[:, 0] - off.motion.com[0, 0]).max() > 0.02


def test_long_push_needs_a_step_predicted_by_capture_point(run):
    r = run(300.0, 0.4)
    assert r.outcome == "needs_step"
    t_exit = r.summary["needs_step_time_s"]
    # Predicted while the push is still on, long before the body is pitched over.
    assert 0.25 < t_exit < 0.6
    assert r.motion.time[-1] == pytest.approx(t_exit)


def test_graded_response(run):
    assert set(run(25.0).motion.phase) == {"pd"}
    assert "qp" in run(300.0).motion.phase
    assert run(800.0).outcome == "needs_step"


@pytest.mark.parametrize("force,duration,direction", SCENARIOS)
def test_motion_is_physically_valid(run, force, duration, direction):
    rep = check_motion(run(force, duration, direction).motion)
    assert rep.min_normal_force >= 0.0
    assert rep.max_cop_outside <= 0.005
    assert rep.max_friction_ratio <= 0.8
    assert rep.max_qvel_error < 1e-6
    assert rep.max_qacc_error < 1e-6
    assert rep.max_foot_drift <= 0.001
    assert rep.max_twist_excess <= 1e-3


def test_whole_body_strategy_beats_ankle_strategy(run):
    """Between the two strategies' forward limits (about 306 and 322 N for 0.1 s, see
    experiments/reaction_tuning.py) the ankle strategy alone needs a step while arms and trunk
    recover the push: a hip strategy, as people show, with the hips bending more than the spine."""
    ankle = run(314.0, 0.1, "forward", 2.5, "ankle")
    full = run(314.0, 0.1, "forward", 2.5, "whole_body")
    assert ankle.outcome == "needs_step"
    assert full.outcome == "balanced"
    peaks, ankle_peaks = full.summary["peak_angles_deg"], ankle.summary["peak_angles_deg"]
    assert peaks["shoulder_rotation"] > 20.0 > ankle_peaks["shoulder_rotation"]
    assert peaks["hip_flexion"] > 12.0 > ankle_peaks["hip_flexion"]
    assert peaks["hip_flexion"] > peaks["spine_flexion"]
    assert peaks["spine_flexion"] < 20.0
    assert check_motion(full.motion).ok()


def test_anchor_changes_are_seen_once_per_user(character):
    """Every way of re-planting a sole (an item, an update, a pop, a new map) marks the anchors
    changed, once for each user of the cached rows; asking again without a change does not."""
    from solver.balance import AnchorMap, BalanceConfig, FeetPlantedController
    from solver.posture import standing_pose

    ctrl = FeetPlantedController(character, standing_pose(character), BalanceConfig())
    pose = (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    assert isinstance(ctrl.anchors, AnchorMap)
    for change in (
        lambda a: a.__setitem__("l", pose),
        lambda a: a.update(r=pose),
        lambda a: a.pop("l"),
        lambda a: setattr(ctrl, "anchors", {"l": pose}),
    ):
        for user in ("rows", "kernel"):  # both have seen the anchors as they are
            ctrl.anchors_changed(user)
        change(ctrl.anchors)
        assert ctrl.anchors_changed("rows") and ctrl.anchors_changed("kernel")
        assert not ctrl.anchors_changed("rows") and not ctrl.anchors_changed("kernel")
    assert isinstance(ctrl.anchors, AnchorMap)  # the plain dict was wrapped


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("bound", [True, False])
def test_diagonal_push_keeps_the_soles_twist_within_friction(character, compiled, bound):
    """Forward-left 250 N x 0.2 s and backward-left 150 N x 0.4 s are absorbed with the feet
    planted; their arms and trunk swing about the vertical, which the soles' friction must
    hold. With ``bound_twist`` the motion stays in the soles' contact wrench cone (to the LP's
    tolerance); without it, it leaves it by 15-25 N m (the check that the test can fail)."""
    for heading, force, duration in ((45.0, 250.0, 0.2), (135.0, 150.0, 0.4)):
        cfg = SimulationConfig(total_s=3.0)
        cfg.balance = replace(cfg.balance, bound_twist=bound, compiled=compiled)
        push = Push.from_heading(force, heading, start_s=0.2, duration_s=duration)
        res = simulate(character, push, cfg)
        assert res.outcome == "balanced"
        rep = check_motion(res.motion)
        if bound:
            assert rep.ok(), rep
        else:
            assert rep.max_twist_excess > 10.0, rep


@pytest.mark.parametrize("direction", ["forward", "backward", "left"])
def test_the_head_is_kept_level_while_the_trunk_bends(character, run, direction):
    """After the reaction delay the neck levels the head (``head_righting``). Held straight
    on the thorax instead, the soft neck lets the head whip past the trunk (forward 300 N x
    0.1 s: 34 deg from the vertical against the thorax's 23; levelled, 11). Sideways the
    whip comes within the delay, before the reflex acts: 19 deg straight, 10 levelled, with
    the thorax at 9. Forward and backward the head stays within half the thorax's tilt: the
    neck's damping tracks the levelling angle's rate (``head_righting.NeckRate``; without it,
    15 and 14 deg, 0.60 and 0.54 of the thorax's)."""
    force = 300.0 if direction == "forward" else 290.0
    level = run(force, 0.1, direction).motion
    cfg = SimulationConfig(total_s=3.0)
    cfg.balance = replace(cfg.balance, head_righting=0.0)
    push = Push.from_heading(force, direction, start_s=0.2, duration_s=0.1)
    straight = simulate(character, push, cfg).motion
    head = tilt_from_vertical_deg(level, "head").max()
    head_straight = tilt_from_vertical_deg(straight, "head").max()
    assert head < 0.7 * head_straight
    assert head_straight > tilt_from_vertical_deg(straight, "thorax").max() + 5.0
    if direction != "left":
        assert head < 0.5 * tilt_from_vertical_deg(level, "thorax").max()
    assert check_motion(level).ok()


def test_neck_rate_removes_the_posture_pds_lag_behind_a_moving_reference(character):
    """A critically damped posture PD (``a = w0^2 (q_ref - q) - 2 w0 v``, the task QPs' form)
    follows a reference moving at 1 rad/s 2/w0 behind; with :class:`NeckRate`'s feed-forward
    it follows it to within one frame's motion. Integrated as the controllers step
    (semi-implicit Euler)."""
    from solver.head_righting import HeadRighting, NeckRate

    head = HeadRighting(character, 1.0)
    dt, w0, r = 0.01, 6.0, 1.0
    lag = {}
    for ff in (False, True):
        rate = NeckRate(head, dt)
        q = v = 0.0
        for k in range(300):
            q_ref = r * k * dt
            rate.update(q_ref, 0.0)
            a = np.zeros(character.nv)
            a[head.dof_x] = w0**2 * (q_ref - q) - 2.0 * w0 * v
            if ff:
                rate.feed_forward(a, w0)
            v += dt * a[head.dof_x]
            q += dt * v
        lag[ff] = q_ref - q
    assert lag[False] == pytest.approx(2.0 * r / w0, rel=0.1)
    assert abs(lag[True]) <= 1.01 * r * dt  # within the frame the differenced rate costs


def test_head_righting_out_of_range_is_refused_by_name():
    from solver.balance import BalanceConfig
    from solver.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="head_righting"):
        BalanceConfig(head_righting=1.5)
