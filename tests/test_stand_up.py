"""The stand-up step after a lunge, and the closing step after a wide side step
(``solver/stand_up.py``)."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest
from test_stepping import check_physical_validity

from solver import stand_up, stepping
from solver.character import build_character, default_character
from solver.errors import InvalidInputError
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.skeleton import Skeleton, default_skeleton
from solver.stand_up import plan_stand_up_step
from solver.stepping import StepConfig, simulate_stepping
from solver.subjects import subject_preset
from solver.threads import single_threaded_blas
from solver.validate import end_state

# Forward 250 N x 0.2 s: one 0.70 m step (the ratio rule met), which leaves a lunge.
PUSH = Push.from_heading(250.0, "forward", start_s=0.2, duration_s=0.2)
CONFIG = SimulationConfig(total_s=4.5)


@pytest.fixture(scope="module")
def character():
    return default_character()


@pytest.fixture(scope="module")
def runs(character):
    """The lunge push with and without the stand-up step."""
    return (simulate_stepping(character, PUSH, CONFIG, StepConfig()),
            simulate_stepping(character, PUSH, CONFIG, StepConfig(stand_up_step=False)))  # fmt: skip


def _feet_apart(character, qpos: np.ndarray) -> float:
    """Horizontal distance (m) between the two ankles at ``qpos``."""
    d = mujoco.MjData(character.model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(character.model, d)
    a = [d.xpos[character.feet[s].body][:2] for s in "lr"]
    return float(np.linalg.norm(a[0] - a[1]))


def test_stand_up_step_brings_the_feet_together(character, runs):
    """After its balance step the body stands up: one stand-up step brings the front foot (on
    the bent leg) back beside the trailing one, where the standing pose has it; the body ends
    upright (>= 0.98 of standing height against the lunge's 0.90) and still over its feet; the
    balance step before it is the one taken without it."""
    up, lunge = runs
    assert up.outcome == lunge.outcome == "stepped"
    assert up.summary["contacts"] == lunge.summary["contacts"]
    (s,) = up.summary["stand_up_steps"]
    assert lunge.summary["stand_up_steps"] == []
    standing = _feet_apart(character, up.motion.qpos[0])
    assert _feet_apart(character, lunge.motion.qpos[-1]) > standing + 0.4  # the lunge
    assert abs(_feet_apart(character, up.motion.qpos[-1]) - standing) < 0.03
    speed, height, inside = end_state(up.motion, s["frame"])
    assert speed < 0.05 and inside
    lunge_height = end_state(lunge.motion, lunge.summary["contacts"][-1]["frame"])[1]
    assert height >= 0.98 and lunge_height < 0.92
    # Its swing is single support, recorded as a step.
    k0, k1 = s["lift_frame"], s["frame"]
    assert (up.motion.phase[k0:k1] == "step").all()
    assert not up.motion.support[k0:k1].all(axis=1).any()
    assert s["swing_s"] == pytest.approx(StepConfig().stand_up_swing_s)


def test_stand_up_step_is_physically_valid(character, runs):
    check_physical_validity(character, runs[0].motion, PUSH)


def _plan_at_lift(character, up):
    """The stand-up step of run ``up`` planned again from its lift-off state: ``(plan, data,
    com, vcom, stance)``, ``data`` holding that state's kinematics."""
    (s,) = up.summary["stand_up_steps"]
    k = s["lift_frame"]
    m = character.model
    data = mujoco.MjData(m)
    data.qpos[:], data.qvel[:] = up.motion.qpos[k], up.motion.qvel[k]
    mujoco.mj_fwdPosition(m, data)
    jc = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, data, jc, 1)
    com, vcom = data.subtree_com[1].copy(), jc @ up.motion.qvel[k]
    stance = "r" if s["swing"] == "l" else "l"
    plan = plan_stand_up_step(character, data, com, vcom, k * m.opt.timestep, stance,
                              up.motion.qpos[0], StepConfig())  # fmt: skip
    return plan, data, com, vcom, stance


def test_stand_up_plan_brings_the_capture_point_over_the_stance_sole(character, runs):
    """The plan starts at the CoM's state at lift-off and its linear pendulum has the capture
    point a quarter of the way from the stance sole's centre to the landing at the contact."""
    (s,) = runs[0].summary["stand_up_steps"]
    plan, data, com, vcom, stance = _plan_at_lift(character, runs[0])
    c0, v0, _ = plan.targets(plan.t_lift)
    np.testing.assert_allclose(c0, com, atol=1e-12)
    np.testing.assert_allclose(v0[:2], vcom[:2], atol=1e-12)
    c, v, _ = plan.targets(plan.t_contact)
    xi = c[:2] + v[:2] / np.sqrt(9.81 / com[2])
    sole = data.site_xpos[character.feet[stance].site][:2]
    np.testing.assert_allclose(xi, sole + 0.25 * (plan.landing_site[:2] - sole), atol=1e-9)
    assert plan.swing == s["swing"] and not plan.ratio_met


def test_a_stand_up_step_that_goes_wrong_is_dropped(character, runs, monkeypatch):
    """A weight shift that stalls (here: given no time at all) abandons the stand-up step: the
    run is made again without it, and says so."""
    monkeypatch.setattr(stand_up, "SHIFT_TIMEOUT_S", 0.0)
    res = simulate_stepping(character, PUSH, CONFIG, StepConfig())
    lunge = runs[1]
    assert res.summary["stand_up_steps"] == []
    assert "abandoned" in res.summary["stand_up_note"] and "stalled" in res.summary["stand_up_note"]
    np.testing.assert_array_equal(res.motion.qpos, lunge.motion.qpos)


def test_no_stand_up_step_without_the_time_for_it(character):
    """A run that ends before the stand-up step could settle takes none (it needs
    ``stand_up.TIME_NEEDED_S`` after the weight shift starts)."""
    res = simulate_stepping(character, PUSH, replace(CONFIG, total_s=2.0), StepConfig())
    assert res.outcome == "stepped" and res.summary["stand_up_steps"] == []


@pytest.mark.parametrize(
    "heading, force, duration, body, start, timing",
    [
        # Backward-left. (137.5 deg 160 N x 0.4 s was here: since the landing trim its side
        # step lands 5 mm farther, and from that lunge the stand-up step is abandoned.)
        (135.9, 324.7, 0.13, "thorax", 0.26, "auto"),
        (330.8, 326.3, 0.17, "abdomen", 0.11, "immediate"),  # forward-right
    ],
)  # fmt: skip
def test_diagonal_stand_up_steps_stay_physically_valid(character, heading, force, duration,
                                                       body, start, timing):  # fmt: skip
    """Two of ``experiments/random_pushes.py``'s pushes whose diagonal step leaves the feet
    wide apart: the closing step is taken (without it, a stand-up step from the lunge) and
    every frame stays physically valid either way."""
    push = Push.from_heading(force, heading, body=body, start_s=start, duration_s=duration)
    for close, closing in ((StepConfig().close_wider_than_m, True), (np.inf, False)):
        step = StepConfig(timing=timing, close_wider_than_m=close)
        res = simulate_stepping(character, push, CONFIG, step)
        assert res.outcome == "stepped"
        assert [u["closing"] for u in res.summary["stand_up_steps"]] == [closing]
        check_physical_validity(character, res.motion, push)


def test_a_stand_up_step_that_leaves_the_body_moving_is_dropped(character):
    """Forward 200 N x 0.4 s stands up in a 4.5 s run, but at the end of a 3 s one the body is
    still moving (0.077 m/s after the stand-up step): there the step is dropped, so the run
    ends in its still lunge rather than moving."""
    push = Push.from_heading(200.0, "forward", start_s=0.2, duration_s=0.4)
    long_run = simulate_stepping(character, push, CONFIG, StepConfig())
    assert len(long_run.summary["stand_up_steps"]) == 1
    short = simulate_stepping(character, push, replace(CONFIG, total_s=3.0), StepConfig())
    assert short.summary["stand_up_steps"] == []
    assert "still moved" in short.summary["stand_up_note"]
    lunge = simulate_stepping(character, push, replace(CONFIG, total_s=3.0),
                              StepConfig(stand_up_step=False))  # fmt: skip
    np.testing.assert_array_equal(short.motion.qpos, lunge.motion.qpos)


# Left 200 N x 0.2 s: one side step that leaves the feet 0.65 m apart.
SIDE_PUSH = Push.from_heading(200.0, "left", start_s=0.2, duration_s=0.2)


@pytest.fixture(scope="module")
def side_runs(character):
    """The side-step push with the closing step and without it (``close_wider_than_m`` inf)."""
    config = replace(CONFIG, total_s=3.0)
    return (simulate_stepping(character, SIDE_PUSH, config, StepConfig()),
            simulate_stepping(character, SIDE_PUSH, config,
                              StepConfig(close_wider_than_m=float("inf"))))  # fmt: skip


def test_a_wide_side_step_is_closed(character, side_runs):
    """After the side step the trailing foot is brought beside the landed one, starting from
    the contact (the weight does not wait for stillness, when the trailing ankle would already
    be at its roll range): the feet end at the standing width, the body upright and still over
    them. Without it they stay 0.65 m apart. The balance step is the same either way."""
    closed, wide = side_runs
    assert closed.outcome == wide.outcome == "stepped"
    (c,) = closed.summary["contacts"]
    assert wide.summary["contacts"] == [c]
    (s,) = closed.summary["stand_up_steps"]
    assert s["closing"] and wide.summary["stand_up_steps"] == []
    assert s["swing"] != c["swing"]  # the trailing foot closes onto the landed one
    assert (s["lift_frame"] - c["frame"]) * character.model.opt.timestep < 0.3
    standing = _feet_apart(character, closed.motion.qpos[0])
    assert _feet_apart(character, wide.motion.qpos[-1]) > standing + 0.4
    assert abs(_feet_apart(character, closed.motion.qpos[-1]) - standing) < 0.03
    speed, height, inside = end_state(closed.motion, s["frame"])
    assert speed < 0.05 and inside and height >= 0.98


def test_closing_step_is_physically_valid(character, side_runs):
    check_physical_validity(character, side_runs[0].motion, SIDE_PUSH)


@pytest.mark.parametrize("width", [0.0, -0.1, float("nan")])
def test_close_wider_than_must_be_positive(width):
    with pytest.raises(InvalidInputError, match="close_wider_than_m"):
        StepConfig(close_wider_than_m=width)


def test_a_closing_step_that_goes_wrong_is_dropped_alone(character, monkeypatch):
    """Forward-left 300 N x 0.2 s, with every closing step's weight shift made to stall: its
    one step leaves the stance wide and the closing step tried after it goes wrong. Only the
    closing step is dropped: the run made again still stands up from the lunge, and ends
    upright. (Fig. 7 showed it, after its second step, until a stance longer than wide was
    left to the stand-up step.)"""
    timed_out = stand_up.StandUpWatch.timed_out
    monkeypatch.setattr(stand_up.StandUpWatch, "timed_out",
                        lambda self, k: self.closing or timed_out(self, k))  # fmt: skip
    push = Push.from_heading(300.0, 45.0, start_s=0.2, duration_s=0.2)
    res = simulate_stepping(character, push, CONFIG, StepConfig())
    note = res.summary["stand_up_note"]
    assert note.startswith("closing step from") and "stalled" in note, note
    assert "stand-up step from" not in note
    (s,) = res.summary["stand_up_steps"]
    assert not s["closing"]
    speed, height, inside = end_state(res.motion, s["frame"])
    assert speed < 0.05 and inside and height >= 0.98


def test_a_stance_longer_than_wide_is_stood_up_from_not_closed(character):
    """Fig. 7: its steps leave the feet wider apart sideways than ``close_wider_than_m``, but
    farther apart along the feet: a lunge. No closing step is tried (bringing the rear foot
    beside the front one; on the metarig it was 1.1 m and went wrong); the stand-up step
    brings the front foot back after the third step, and the body ends still and upright."""
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.4)
    res = simulate_stepping(character, push, CONFIG, StepConfig())
    assert "stand_up_note" not in res.summary, res.summary["stand_up_note"]
    (s,) = res.summary["stand_up_steps"]
    assert not s["closing"] and s["lift_frame"] > res.summary["contacts"][-1]["frame"]
    speed, height, inside = end_state(res.motion, s["frame"])
    assert speed < 0.05 and inside and height >= 0.98


def test_a_closing_step_dropped_early_is_tried_again_after_a_later_contact(character):
    """Backward-left 200 N x 0.4 s takes three steps. The closing step tried after the first
    contact goes wrong (the capture point leaves the feet: another step was needed); the run
    made again takes the other two balance steps as before and closes the stance after the
    third, ending still over its feet."""
    push = Push.from_heading(200.0, 135.0, start_s=0.2, duration_s=0.4)
    res = simulate_stepping(character, push, CONFIG, StepConfig())
    assert res.summary["steps"] == 3
    note = res.summary["stand_up_note"]
    assert note.startswith("closing step from 0.76 s abandoned") and ";" not in note, note
    (s,) = res.summary["stand_up_steps"]
    assert s["closing"] and s["lift_frame"] > res.summary["contacts"][-1]["frame"]
    without = simulate_stepping(character, push, CONFIG,
                                StepConfig(close_wider_than_m=np.inf))  # fmt: skip
    assert without.summary["contacts"] == res.summary["contacts"]
    speed, height, inside = end_state(res.motion, s["frame"])
    assert speed < 0.05 and inside and height >= 0.98
    # The run made again resumes at the first contact (the double-support phase the closing
    # step began in), not from the push, and does what one made from the push does with
    # closing steps allowed only from the second phase on (one BLAS thread, as
    # simulate_stepping runs: BLAS threads change the rounding).
    start = stepping._feet_planted_start(character, push, CONFIG, StepConfig(), None)
    again = single_threaded_blas(stepping._stepping_from)(
        character, push, CONFIG, StepConfig(), replace(start, close_from=2)
    )
    np.testing.assert_array_equal(again.motion.qpos, res.motion.qpos)
    np.testing.assert_array_equal(again.motion.qacc, res.motion.qacc)


def test_a_lunge_the_weight_cannot_leave_is_stood_up_from_in_a_shorter_stance(character):
    """The paper's subject 2, Fig. 7's push: the front foot of its 0.81 m lunge lifts with the
    capture point beyond the stance sole's front (the leg straight), so no ZMP on that sole
    brings it back. The foot lands short of beside the stance foot, ahead of where the
    capture point runs to, and the body stands up in that shorter stance: upright, still and
    over its feet (put down side by side the body fell forward after the step, which was
    dropped: the motion ended in the lunge at 0.897 of standing height)."""
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.4)
    res = simulate_stepping(character, push, CONFIG, subject_preset("2").step_config(StepConfig()))
    (s,) = res.summary["stand_up_steps"]
    assert not s["closing"] and "stand_up_note" not in res.summary
    k = s["frame"]
    apart = _feet_apart(character, res.motion.qpos[k])
    assert 0.15 < apart < 0.5 * _feet_apart(character, res.motion.qpos[s["lift_frame"]])
    speed, height, inside = end_state(res.motion, k)
    assert speed < 0.05 and height >= 0.9 and inside
    check_physical_validity(character, res.motion, push)


def test_a_stand_up_plan_whose_zmp_fits_the_stance_sole_lands_beside_it(character, runs):
    """The lunge of forward 250 N x 0.2 s lifts with the weight over the stance sole: its plan's
    ZMP is on that sole, and the foot lands beside the stance foot as planned."""
    plan, data, _, _, stance = _plan_at_lift(character, runs[0])
    standing = _feet_apart(character, runs[0].motion.qpos[0])
    beside = np.linalg.norm(plan.landing_ankle[:2] - data.xpos[character.feet[stance].body][:2])
    assert beside == pytest.approx(standing, abs=1e-9)


def test_a_capture_point_predicted_at_the_soles_edge_lands_the_foot_beside(character):
    """A 1.44 m, 45 kg body (``body_sizes.py``'s smallest) after forward 300 N x 0.1 s: its
    plan's ZMP is just off the stance sole, but with the feet side by side the capture point it
    runs to is at their edge, not 3 cm beyond: the foot lands beside the stance foot and the
    body stands up (landed 4 cm short of it, the capture point left the feet after the step
    and the step was dropped)."""
    base = default_skeleton().scaled(0.85)
    small = build_character(Skeleton(base.landmarks, 45.0, base.foot_width_m, base.sex,
                                     base.name))  # fmt: skip
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.1)
    res = simulate_stepping(small, push, CONFIG, StepConfig())
    (s,) = res.summary["stand_up_steps"]
    assert not s["closing"] and "stand_up_note" not in res.summary
    standing = _feet_apart(small, res.motion.qpos[0])
    assert _feet_apart(small, res.motion.qpos[s["frame"]]) == pytest.approx(standing, abs=0.01)
    speed, height, inside = end_state(res.motion, s["frame"])
    assert speed < 0.05 and height >= 0.98 and inside
