"""Balance by stepping: the paper's experiments (Figs. 7-9) and physical validity of every frame."""

import mujoco
import numpy as np
import pytest

from solver.character import default_character
from solver.errors import InvalidInputError
from solver.ipm import landing_ankle, simulate_ipm, simulate_spring_contact, tilt
from solver.landing import recovery_reference
from solver.position_contact import braking_bounds, speed_bounds
from solver.push import Push
from solver.simulate import SimulationConfig, simulate
from solver.step_config import REACH_SLACK_M
from solver.stepping import StepConfig, simulate_stepping
from solver.swing import choose_swing_leg
from solver.validate import (
    check_motion,
    end_state,
    joint_range_excess,
    leg_clearance,
    leg_geom_pairs,
    tilt_from_vertical_deg,
)

FRICTION = 0.8


@pytest.fixture(scope="module")
def character():
    return default_character()


def _run(character, duration_s, timing, magnitude=300.0, direction="forward", total_s=3.0,
         **step):  # fmt: skip
    push = Push.from_heading(magnitude, direction, start_s=0.2, duration_s=duration_s)
    return simulate_stepping(
        character, push, SimulationConfig(total_s=total_s), StepConfig(timing=timing, **step)
    ), push


@pytest.fixture(scope="module")
def fig9(character):
    return _run(character, 0.1, "immediate")


@pytest.fixture(scope="module")
def fig7(character):
    # 4 s: the last of Fig. 7's steps lands at about 1.5 s, and stillness is judged 2 s later.
    return _run(character, 0.4, "auto", total_s=4.0)


def check_physical_validity(character, motion, push):
    """Every frame: GRF by mj_rne unilateral, in friction, ZMP in the planted feet's polygon;
    planted soles drift <= 1 mm; qvel/qacc consistent with qpos; the legs at least 5 mm apart
    (:func:`check_motion`)."""
    rep = check_motion(motion)
    assert rep.min_leg_clearance >= 5e-3, rep  # the swing leg never passes through the other
    assert rep.min_normal_force > 0.0, rep
    assert rep.max_friction_ratio <= FRICTION + 1e-9, rep
    assert rep.max_cop_outside <= 1e-4, rep
    assert rep.max_foot_drift <= 1e-3, rep
    assert rep.max_qvel_error < 1e-6, rep
    assert rep.max_qacc_error < 1e-6, rep
    assert rep.max_twist_excess <= 1e-3, rep  # the soles' friction also holds their twist


def test_ipm_falls_forward_and_keeps_length():
    pivot = np.array([0.0, 0.0, 0.07])
    traj = simulate_ipm(pivot, np.array([0.02, 0.0, 0.95]), np.array([0.3, 0, 0]), 60.0, 0.0,
                        0.3, lambda t: np.zeros(3))  # fmt: skip
    lengths = np.linalg.norm(traj.com - pivot, axis=1)
    assert np.ptp(lengths) < 1e-9
    assert np.all(np.diff(traj.theta()) > 0)  # leaning ever further
    target, th, al = landing_ankle(traj.com[-1], pivot, 1.2, 0.07)
    assert al == pytest.approx(1.2 * th)
    assert tilt(traj.com[-1] - target) == pytest.approx(al)


def test_braking_bounds_stop_before_the_limit():
    # 3.5 rad/s toward a limit 0.1 rad away, 80 rad/s^2: must brake now, never widen the box.
    lo, hi = braking_bounds(np.array([-80.0]), np.array([80.0]), np.array([0.3]),
                            np.array([3.5]), np.array([-0.4]), np.array([0.4]),
                            np.array([80.0]), 0.01)  # fmt: skip
    assert -80.0 <= lo[0] <= hi[0] < 0.0
    v1 = 3.5 + 0.01 * hi[0]
    assert v1**2 <= 2 * 80.0 * (0.4 - 0.3 - 0.01 * v1) + 1e-9


@pytest.mark.parametrize("compiled", [True, False])
def test_speed_bounds_cap_the_speed_inside_the_bounds(monkeypatch, compiled):
    """After the step ``|v + dt a| <= vmax`` wherever the bounds allow it; a joint already
    faster than ``vmax`` slows as fast as its bounds allow; the bounds only ever narrow."""
    from solver import step_kernels

    if not compiled:
        monkeypatch.setattr(step_kernels, "AVAILABLE", False)
    lo0 = np.array([-200.0, -200.0, -200.0, -200.0, -50.0])
    hi0 = np.array([200.0, 200.0, 200.0, 200.0, 50.0])
    v = np.array([14.0, -14.0, 16.0, -17.0, 20.0])  # the last: 50 rad/s^2 cannot stop it
    lo, hi = lo0.copy(), hi0.copy()
    pos = np.array([0, 1, 2, 3, 4])
    speed_bounds(lo, hi, pos, v, 15.0, 0.01)
    assert np.all(lo0 <= lo) and np.all(lo <= hi) and np.all(hi <= hi0)
    for a in (lo[:4], hi[:4]):
        assert np.all(np.abs(v[:4] + 0.01 * a) <= 15.0 + 1e-9)
    assert hi[0] == pytest.approx(100.0) and lo[1] == pytest.approx(-100.0)  # room to 15 left
    assert lo[4] == hi[4] == -50.0  # as fast as its bound lets it slow


def test_arms_keep_their_speed_cap_in_single_support(character, fig7):
    """Fig. 7's arms (which swung at up to 24 rad/s before the cap) stay within
    ``arm_max_speed`` through every single-support frame."""
    res, _ = fig7
    m = res.motion
    arms = character.dofs("shoulder", "elbow")
    after_ss = m.phase[:-1] == "step"  # velocities reached by a single-support step
    speeds = np.abs(m.qvel[1:][after_ss][:, arms])
    cap = StepConfig().arm_max_speed
    assert speeds.max() <= cap + 1e-9
    assert speeds.max() >= 0.9 * cap  # the cap binds in Fig. 7 (a test that can fail)


#: Left pushes of 0.2 s around the force where one side step stops capturing, with the
#: closing step of ``close_wider_than_m`` off (it brings the far foot in from the first contact
#: on): what happens after the landing is the balance steps' logic. Which force takes one,
#: two or three steps turns on small changes (with the head levelled in the balance swing,
#: 350 N captured in one side step and 360 N took two; with the neck also tracking the
#: levelling rate, 350 N takes two and 360 N three), so the tests below hold over the band.
SIDE_BAND_N = (340.0, 350.0, 360.0, 370.0, 380.0)


@pytest.fixture(scope="module")
def side_band(character):
    # 5 s: a wide stance's stand-up step may come as late as 3 s (left 380 N: 2.94 s).
    return {f: _run(character, 0.2, "auto", magnitude=f, direction="left", total_s=5.0,
                    close_wider_than_m=float("inf")) for f in SIDE_BAND_N}  # fmt: skip


def test_arms_keep_their_speed_cap_after_landing(character, side_band):
    """Sideways 0.2 s pushes past one side step's capture: the landing QP braked the body with
    the arms at 23 rad/s (350 N). Capped there too, every frame after the first contact of
    every run of the band stays within ``arm_max_speed``, the cap binds in at least one, and
    every motion is valid. (With the closing step, the default, the feet are brought together
    from the contact on and the arms stay below 11 rad/s: the landing QP's braking is what this
    test is about.)"""
    arms = character.dofs("shoulder", "elbow")
    cap = StepConfig().arm_max_speed
    fastest = 0.0
    for f, (res, push) in side_band.items():
        if not res.summary["contacts"]:
            continue
        k1 = res.summary["contacts"][0]["frame"]
        speed = float(np.abs(res.motion.qvel[k1:, arms]).max())
        assert speed <= cap + 1e-9, f
        fastest = max(fastest, speed)
        check_physical_validity(character, res.motion, push)
    assert fastest >= 0.9 * cap


def test_stepping_levels_the_head(character):
    """Forward 400 N x 0.2 s, a first step and a running step: the neck levels the head
    (``BalanceConfig.head_righting``) in single support as well as from each landing on. In the
    running step's swing, where the trunk pitches forward (to the thorax's 60 deg bound,
    ``StepConfig.thorax_tilt_max``), the head's largest tilt from the vertical is well below
    the straight neck's (18 against 61 deg; 26 against 69 without the bound), the body still
    ends still and every frame is valid. From the last balance contact on (the landing, the
    closing step) the neck also tracks the levelling reference's rate
    (``head_righting.NeckRate``), so as the trunk straightens the head does not lag into a
    backward tilt: it never leans more than 2 deg beyond the thorax (11 deg without the rate,
    the head thrown back while the thorax came up through 15 deg)."""
    from dataclasses import replace

    push = Push.from_heading(400.0, "forward", start_s=0.2, duration_s=0.2)
    swing_tilt = {}
    for gain in (1.0, 0.0):
        cfg = SimulationConfig(total_s=3.0)
        cfg.balance = replace(cfg.balance, head_righting=gain)
        res = simulate_stepping(character, push, cfg, StepConfig())
        assert res.outcome == "stepped" and res.summary["steps"] == 2, res.summary.get("reason")
        m = res.motion
        c2 = res.summary["contacts"][1]
        swing_tilt[gain] = float(
            tilt_from_vertical_deg(m, "head")[c2["lift_frame"] : c2["frame"]].max()
        )
        if gain == 1.0:
            assert_upright_and_still(character, res)
            check_physical_validity(character, m, push)
            head = tilt_from_vertical_deg(m, "head")[c2["frame"] :]
            thorax = tilt_from_vertical_deg(m, "thorax")[c2["frame"] :]
            assert (head - thorax).max() < 2.0
    assert swing_tilt[1.0] < swing_tilt[0.0] - 15.0, swing_tilt


def test_swing_leg_follows_the_push():
    l, r = np.array([0.0, 0.085, 0.07]), np.array([0.0, -0.085, 0.07])
    axis = np.array([0.0, 1.0])
    assert choose_swing_leg(np.array([0.0, 1.0]), l, r, np.zeros(2), axis) == "l"
    assert choose_swing_leg(np.array([0.0, -1.0]), l, r, np.zeros(2), axis) == "r"
    # Forward with the right foot behind: the trailing (right) foot steps.
    assert choose_swing_leg(np.array([1.0, 0.0]), l, r - [0.1, 0, 0], np.zeros(2), axis) == "r"


def test_fig8_no_step(character):
    res, _ = _run(character, 0.1, "auto", total_s=2.0)
    assert res.outcome == "balanced"
    assert res.summary["steps"] == 0 and res.summary["stand_up_steps"] == []
    assert not np.any(res.motion.phase == "step")


def test_fig9_immediate_step(character, fig9):
    res, push = fig9
    assert res.outcome == "stepped", res.summary.get("reason")
    assert res.summary["steps"] >= 1
    # The step starts right after the reaction delay.
    first = int(np.flatnonzero(res.motion.phase == "step")[0])
    assert first * res.motion.dt == pytest.approx(push.start_s + 0.2, abs=0.011)
    assert res.summary["contacts"]
    for c in res.summary["contacts"]:  # every contact, not only where the plan met the rule
        assert c["alpha_c"] / c["theta_c"] == pytest.approx(1.20, abs=0.02)
        assert c["lean_gap"] <= 0.10


def _landing_sink(character, res, k_b):
    """``(sink, model sink, largest gap)`` (m) after the first contact: how far the CoM goes
    down while the after-contact model (stance rod, landing spring ``k_b``) absorbs the impact,
    the model's own sink from the motion's contact state, and the largest height difference
    between the two over that time."""
    m, c = res.motion, res.summary["contacts"][0]
    k, names = c["frame"], list(m.body_names)
    stance = "r" if c["swing"] == "l" else "l"
    model = simulate_spring_contact(m.body_pos[k][names.index(f"foot_{stance}")],
                                    m.body_pos[k][names.index(f"foot_{c['swing']}")], m.com[k],
                                    (m.com[k] - m.com[k - 1]) / m.dt, character.total_mass, k_b)  # fmt: skip
    n = int(model.stop_time_s / m.dt)
    z = m.com[k : k + n + 1, 2]
    z_model = np.interp(np.arange(n + 1) * m.dt, model.time, model.com[:, 2])
    return z[0] - z.min(), model.com[0, 2] - model.com[:, 2].min(), np.abs(z - z_model).max()


def test_leg_stiffness_shapes_the_landing(character, fig9):
    """Fig. 9's landing with the paper's k_b range (12-30 kN/m, Fig. 4): the softer the
    landing leg, the deeper the CoM sinks while it absorbs the impact, toward the after-contact
    model's height (most of the way: the task is light, so the braking comes first), and the
    motion stays physically valid. With the height held it sank 0.5 cm whatever k_b."""
    push = fig9[1]
    sinks = {}
    for k_b in (12e3, 30e3):
        res = simulate_stepping(character, push, SimulationConfig(total_s=2.0),
                                StepConfig(timing="immediate", leg_stiffness=k_b))  # fmt: skip
        assert res.outcome == "stepped", res.summary.get("reason")
        check_physical_validity(character, res.motion, push)
        sinks[k_b] = _landing_sink(character, res, k_b)
    sinks[18.5e3] = _landing_sink(character, fig9[0], StepConfig().leg_stiffness)
    s12, s18, s30 = (sinks[k][0] for k in (12e3, 18.5e3, 30e3))
    assert s12 > s18 + 0.005 and s18 > s30 + 0.005  # 3.9, 2.4, 1.5 cm
    for s, model, gap in sinks.values():
        assert s >= 0.5 * model  # the models sink 5.0, 3.4, 2.3 cm
        assert gap <= 0.025  # 1.5, 1.2, 0.9 cm


def assert_upright_and_still(character, res):
    """CoM speed < 0.05 m/s 2 s after the last contact (a stand-up step's included, as the
    census counts it), CoM height >= 90 % of standing, CoM projection inside the final support
    polygon."""
    s = res.summary
    last = max(c["frame"] for c in s["contacts"] + s.get("stand_up_steps", []))
    speed, height, inside = end_state(res.motion, last)
    assert speed < 0.05
    assert height >= 0.9
    assert inside


def test_fig9_ends_upright_and_still(character, fig9):
    assert_upright_and_still(character, fig9[0])


def test_fig9_physically_valid(character, fig9):
    res, push = fig9
    assert np.any(~res.motion.support.all(axis=1))  # single support happened
    check_physical_validity(character, res.motion, push)


def test_torsion_arm_is_about_the_zmp(fig9):
    """The single-support twist is the ground's moment about the vertical through the ZMP: the
    same wherever the world origin is (the motion shifted by 1 m and 2 m gives the same arm and
    the same excess over the soles' friction), and nonzero while the swing foot is up."""
    import dataclasses

    motion = fig9[0].motion
    shift = np.array([1.0, 2.0, 0.0])
    qpos = motion.qpos.copy()
    qpos[:, :3] += shift
    moved = dataclasses.replace(motion, qpos=qpos, push_point=motion.push_point + shift)
    a, b = check_motion(motion), check_motion(moved)
    assert a.max_torsion_arm > 0.0
    assert b.max_torsion_arm == pytest.approx(a.max_torsion_arm, rel=1e-6, abs=1e-9)
    assert b.max_twist_excess == pytest.approx(a.max_twist_excess, rel=1e-5, abs=1e-6)


def test_twist_bound_keeps_the_soles_from_twisting_beyond_friction(character, fig9):
    """Without ``bound_twist`` Fig. 9's step twists the stance sole by far more than its
    friction holds (the swing leg's yaw momentum taken by the floor); with it (the default) the
    soles hold the whole ground wrench, and the step still meets the rule."""
    free = simulate_stepping(character, fig9[1], SimulationConfig(total_s=1.2),
                             StepConfig(timing="immediate", bound_twist=False))  # fmt: skip
    assert check_motion(free.motion).max_twist_excess > 10.0
    bounded = check_motion(fig9[0].motion)
    assert bounded.max_twist_excess <= 1e-3
    # Friction at the corners gives at most mu times the sole's diagonal, about any point of it.
    corners = character.feet["l"].corners_body
    assert bounded.max_torsion_arm < 0.8 * np.linalg.norm(corners[2] - corners[0])
    assert fig9[0].summary["contacts"][0]["ratio"] == pytest.approx(1.20, abs=0.02)


def test_fig7_steps_farther_than_fig9(character, fig7, fig9):
    res7, push7 = fig7
    assert res7.summary["steps"] >= 1
    assert fig9[0].summary["step_lengths_m"]
    assert fig9[0].summary["step_lengths_m"][0] < res7.summary["step_lengths_m"][0]
    check_physical_validity(character, res7.motion, push7)


def test_fig7_stepped(character, fig7):
    """Fig. 7 (120 N s): stepped, ends upright and still; every contact meets the IPM lean
    criterion, and the ratio rule unless the planner showed the rule's landing out of the leg's
    reach at every contact time it may choose (then ``rule_shortfall_m`` > 0 says by how much:
    the issue's requirement is NOT met at such a contact, see the report)."""
    res, push = fig7
    assert res.outcome == "stepped", res.summary.get("reason")
    assert_upright_and_still(character, res)
    check_physical_validity(character, res.motion, push)
    m = character.model
    for c in res.summary["contacts"]:
        assert c["lean_gap"] <= 0.10
        # Falling into the step only from a stance knee bent at lift-off, the ramp from a
        # nearly straight one.
        stance = "r" if c["swing"] == "l" else "l"
        knee = res.motion.qpos[c["lift_frame"], m.jnt_qposadr[m.joint(f"knee_{stance}").id]]
        if c["dip_profile"] == "falling":
            assert knee >= StepConfig().fall_min_knee_rad
        elif c["dip_profile"] == "ramp":
            assert knee < StepConfig().fall_min_knee_rad
        if c["rule_shortfall_m"] > 0.0:
            assert not c["ratio_met"] and "reach" in c["note"]
        else:
            assert c["ratio"] == pytest.approx(1.20, abs=0.02)
        # A swing shorter than swing_s says why (StepPlan.swing_cut), a full one says nothing.
        assert (c["swing_s"] < StepConfig().swing_s - 1e-9) == bool(c["swing_cut"])


def _first_side_step(res, leg: str) -> float:
    """How far (m) the first step moved the ``leg`` foot out to its own side, after asserting
    that the run stepped and that its first step was with ``leg``."""
    assert res.outcome == "stepped", res.summary.get("reason")
    first = res.summary["contacts"][0]
    assert first["swing"] == leg
    side = 1.0 if leg == "l" else -1.0
    m = res.motion
    foot = m.body_names.index(f"foot_{leg}")
    return side * (m.body_pos[first["frame"]][foot][1] - m.body_pos[0][foot][1])


@pytest.mark.parametrize("direction, leg", [("left", "l"), ("right", "r")])
def test_sideways_push_steps_with_that_leg(character, direction, leg):
    res, push = _run(character, 0.1, "immediate", direction=direction)
    # The foot moves out to the pushed side, away from the stance foot (no crossing).
    assert _first_side_step(res, leg) > 0.1
    m = res.motion
    for c in res.summary["contacts"]:
        assert c["ratio"] == pytest.approx(1.20, abs=0.02)
    check_physical_validity(character, m, push)
    assert m.com[-1, 2] >= 0.9 * m.com[0, 2]


@pytest.mark.parametrize(
    "direction, magnitude, duration_s, leg",
    [("left", 400.0, 0.1, "l"), ("right", 250.0, 0.2, "r")],
)
def test_large_sideways_push_side_steps_and_stands(character, direction, magnitude, duration_s,
                                                    leg):  # fmt: skip
    """Auto timing, pushes that used to fall without a step (the stance ankle's roll braking at
    its range limit: the plan's side step needed the swing ankle to roll past its own range to
    land flat, and the lean-directed landing left the capture point behind the feet): one side
    step with the near leg, no crossing, then upright and still over the new support. Its
    contact meets the ratio rule: the foot hovers until alpha/theta comes nearest r
    (``contact_by_ratio``; put down in the planned frame it was 1.28 and 1.30)."""
    res, push = _run(character, duration_s, "auto", magnitude=magnitude, direction=direction)
    assert _first_side_step(res, leg) > 0.2
    first = res.summary["contacts"][0]
    assert first["ratio_met"] and first["ratio"] == pytest.approx(1.20, abs=0.02)
    assert first["lean_gap"] <= 0.10
    side = 1.0 if leg == "l" else -1.0
    m = res.motion
    foot = m.body_names.index(f"foot_{leg}")
    other = m.body_names.index(f"foot_{'r' if leg == 'l' else 'l'}")
    assert np.all(side * (m.body_pos[:, foot, 1] - m.body_pos[:, other, 1]) > 0.1)
    assert_upright_and_still(character, res)
    check_physical_validity(character, m, push)


def test_closing_step_after_a_side_step_that_did_not_capture(character):
    """Left 250 N x 0.4 s (auto): the side step with the left leg lands and the capture point
    later leaves the two feet to the left. Lifting the left foot again would leave the right
    ankle, at its roll limit already, as the stance: without ``closing_steps`` the body falls
    in that swing. With it the right foot closes toward the landed left foot instead, and the
    body stands after five balance steps, never crossing its feet, upright, still and valid.
    By default the closing step of ``close_wider_than_m`` (:mod:`solver.stand_up`) brings the
    right foot in from the first contact on, before the capture point leaves: off here, for
    the balance step's logic. (Left 600 N x 0.1 s showed it in two steps until the ankle's
    roll range was made anatomical, 0.5 rad of inversion for 0.4: its side step now
    captures.)"""
    res, push = _run(character, 0.4, "auto", magnitude=250.0, direction="left", total_s=5.0,
                     close_wider_than_m=float("inf"))  # fmt: skip
    assert [c["swing"] for c in res.summary["contacts"]][:2] == ["l", "r"]
    assert res.outcome == "stepped", res.summary.get("reason")
    m = res.motion
    foot_l, foot_r = (m.body_names.index(f"foot_{s}") for s in "lr")
    assert np.all(m.body_pos[:, foot_l, 1] - m.body_pos[:, foot_r, 1] > 0.1)
    assert_upright_and_still(character, res)
    check_physical_validity(character, m, push)
    without, _ = _run(character, 0.4, "auto", magnitude=250.0, direction="left", total_s=5.0,
                      close_wider_than_m=float("inf"), closing_steps=False)  # fmt: skip
    assert [c["swing"] for c in without.summary["contacts"]] == ["l"]
    assert without.outcome == "fell"
    k = without.summary["fell_frame"]
    assert without.motion.support[k - 1].tolist() == [False, True]  # the left foot up again


def test_compiled_single_support_qp_terms_equal_numpy(character):
    """The numba assembly of the single-support QP (when numba is installed) computes what the
    numpy path computes, on a real frame's rows; and both parametrise the contact exactly."""
    from solver import step_kernels
    from solver.task_qp import _ss_qp_terms

    rng = np.random.default_rng(3)
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[7:] += 0.05 * rng.standard_normal(m.nq - 7)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, character.feet["r"].site)
    Jc, bc = np.vstack([jp, jr]), rng.standard_normal(6)
    T, tt = rng.standard_normal((12, m.nv)), rng.standard_normal(12)
    wt, w_post = rng.uniform(0.1, 30.0, 12), rng.uniform(1e-4, 3.0, m.nv)
    a_ref, G, g = (
        rng.standard_normal(m.nv),
        rng.standard_normal((17, m.nv)),
        rng.standard_normal(17),
    )
    K, r0, Hn, fn, GN, gn = _ss_qp_terms(Jc, bc, T, tt, wt, w_post, a_ref, G, g)
    x = rng.standard_normal(m.nv - 6)
    a = np.concatenate([r0 - K @ x, x])
    assert np.allclose(Jc @ a, bc, atol=1e-9)  # every hinge choice keeps the sole planted
    if not step_kernels.AVAILABLE:
        pytest.skip("numba not installed: only the numpy path runs")
    out = [np.empty_like(K), np.empty_like(r0), np.empty_like(Hn), np.empty_like(fn),
           np.empty_like(GN), np.empty_like(gn)]  # fmt: skip
    assert step_kernels.ss_qp_terms(Jc, bc, T, tt, wt, w_post, a_ref, G, g, *out)
    for got, want in zip(out, (K, r0, Hn, fn, GN, gn), strict=True):
        assert np.allclose(got, want, rtol=1e-12, atol=1e-9)


def test_two_sole_task_qp_matches_the_null_space_solution(character, monkeypatch):
    """In double support (the landing controller) the second sole's rows as equality rows on
    the hinge accelerations give the same accelerations as eliminating both soles' rows
    through an SVD null space, on real landing frames of Fig. 9."""
    from solver import task_qp as task_qp_module

    calls = []
    task_qp = task_qp_module.solve_task_qp

    def spy(base, qp, G, g, *args):
        if qp.Jc.shape[0] == 12 and len(calls) < 5:
            frozen = task_qp_module.TaskQP(*(np.array(getattr(qp, f)) for f in qp.__slots__))
            calls.append((base, frozen, G.copy(), g.copy(), args))
        return task_qp(base, qp, G, g, *args)

    monkeypatch.setattr(task_qp_module, "solve_task_qp", spy)
    _run(character, 0.1, "immediate", total_s=1.0)
    assert len(calls) == 5
    for base, qp, G, g, args in calls:
        fast, _ = task_qp(base, qp, G, g, *args)
        monkeypatch.setattr(base, "hinges_after_root", False)
        svd, _ = task_qp(base, qp, G, g, *args)
        monkeypatch.setattr(base, "hinges_after_root", True)
        assert np.abs(qp.Jc @ fast - qp.bc).max() < 1e-10  # both soles' rows hold
        assert np.abs(fast - svd).max() < 1e-7  # rad/s^2 (the null-space path adds 1e-9 I)


def test_touchdown_rows_match_point_jacobians(character):
    """``z' >= rho z`` rows from one body Jacobian equal MuJoCo's point Jacobian per corner."""
    from solver import step_kernels

    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qpos[7:] += 0.05 * np.random.default_rng(4).standard_normal(m.nq - 7)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    foot = character.feet["l"]
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacBody(m, d, jp, jr, foot.body)
    corners = np.ascontiguousarray(foot.corners_body)
    rows, lims = np.zeros((len(corners), m.nv)), np.zeros(len(corners))
    step_kernels.touchdown_rows(jp, jr, d.xpos[foot.body], d.xmat[foot.body], d.xpos[foot.body],
                                d.xmat[foot.body], corners, 0.4, 0.01, rows, lims)  # fmt: skip
    R = d.xmat[foot.body].reshape(3, 3)
    for c, row, lim in zip(corners, rows, lims, strict=True):
        p = d.xpos[foot.body] + R @ c
        jc = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jc, None, p, foot.body)
        assert np.allclose(row, -1e-4 * jc[2], atol=1e-12)
        assert lim == pytest.approx(p[2] - 0.4 * max(p[2], 0.0))


def test_numpy_fallback_matches_compiled(character, fig9, monkeypatch):
    """Without numba (Blender's Python) the stepping controller's numpy path makes the same
    motion (Fig. 9) as the compiled one."""
    from solver import step_kernels

    if not step_kernels.AVAILABLE:
        pytest.skip("numba not installed: only the numpy path runs")
    res, push = fig9
    monkeypatch.setattr(step_kernels, "AVAILABLE", False)
    alt = simulate_stepping(character, push, SimulationConfig(total_s=3.0),
                            StepConfig(timing="immediate"))  # fmt: skip
    assert alt.outcome == res.outcome and alt.summary["steps"] == res.summary["steps"]
    assert np.abs(alt.motion.qpos - res.motion.qpos).max() < 1e-9


def test_forward_long_pushes_monotone(character):
    """Forward 0.4 s pushes of 200-300 N (80-120 N s, Fig. 7 the last): all stepped, with a
    step count that does not fall as the impulse grows (250 N used to fall between two that
    stepped: the body folded in double support after its first landing)."""
    counts = []
    for f in (200.0, 250.0, 300.0):
        res, _ = _run(character, 0.4, "auto", magnitude=f)
        assert res.outcome == "stepped", (f, res.summary.get("reason"))
        counts.append(res.summary["steps"])
    assert counts == sorted(counts), counts


def test_compiled_rotation_error_matches(character):
    """The compiled rotation error equals :func:`solver.ik.rotation_error`, near a half turn
    too (where the skew part vanishes)."""
    from scipy.spatial.transform import Rotation

    from solver import step_kernels
    from solver.ik import rotation_error

    if not step_kernels.AVAILABLE:
        pytest.skip("numba not installed: only the numpy path runs")
    rng = np.random.default_rng(5)
    out = np.zeros(3)
    for angle in (1e-9, 1e-4, 0.3, 2.0, 3.1, np.pi - 1e-7):
        for _ in range(20):
            R = Rotation.random(random_state=rng).as_matrix()
            axis = rng.standard_normal(3)
            Rt = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix() @ R
            step_kernels.rotation_error(Rt, np.ascontiguousarray(R).ravel(), out)
            want = rotation_error(Rt, R)
            assert np.allclose(out, want, atol=1e-6), (angle, out, want)


def test_a_hard_backward_push_is_caught_in_a_stagger_of_steps(character):
    """Backward 400 N x 0.2 s: short backward steps (the heel's lever is short) until the body
    stands, more than four of them, still, upright and over its feet at the end, every frame
    valid. Allowed only four steps, the same push ends as a fall while still stepping."""
    res, push = _run(character, 0.2, "auto", magnitude=400.0, direction="backward", total_s=4.5)
    assert res.outcome == "stepped", res.summary.get("reason")
    assert res.summary["steps"] > 4
    last = max(c["frame"] for c in res.summary["contacts"] + res.summary["stand_up_steps"])
    speed, height, inside = end_state(res.motion, last)
    assert speed < 0.05 and height >= 0.9 and inside
    check_physical_validity(character, res.motion, push)
    capped, _ = _run(character, 0.2, "auto", magnitude=400.0, direction="backward",
                     total_s=4.5, max_steps=4)  # fmt: skip
    assert capped.outcome == "fell"
    assert capped.summary["reason"] == "still not balanced after 4 steps"


def test_controller_error_is_a_reported_fall(character, monkeypatch):
    """An unexpected error inside the stepping controller ends the motion as ``fell`` with the
    error in the reason and the frame, never as an exception; the frames before it are valid,
    and the passive fall takes over from that frame."""
    from solver.single_support import SingleSupportController

    calls = {"n": 0}
    real = SingleSupportController.step

    def failing(self, q, v, t, push):
        calls["n"] += 1
        if calls["n"] == 10:
            raise np.linalg.LinAlgError("injected")
        return real(self, q, v, t, push)

    monkeypatch.setattr(SingleSupportController, "step", failing)
    res, push = _run(character, 0.1, "immediate")
    assert res.outcome == "fell"
    assert "LinAlgError" in res.summary["reason"] and "injected" in res.summary["reason"]
    k = res.summary["fell_frame"]  # the controllers' last frame; the passive fall follows
    assert set(res.motion.phase[k:]) == {"fall"} and "fall" not in set(res.motion.phase[:k])
    check_physical_validity(character, res.motion, push)


def test_a_run_that_ends_during_a_step_says_so(character, fig9):
    """Fig. 9 cut at 0.5 s ends in single support: the summary warns that the motion's end
    does not show how the push ends; the whole 3 s run does not."""
    assert "warning" not in fig9[0].summary
    res, _ = _run(character, 0.1, "immediate", total_s=0.5)
    assert res.motion.phase[-1] == "step"
    assert "during a step" in res.summary["warning"]


@pytest.mark.parametrize("timing", ["immediate", "auto"])
def test_simulation_ending_before_the_reaction_takes_no_step(character, timing):
    """A simulation shorter than the reaction delay ends feet-planted, with no step and the
    whole time simulated (``immediate`` used to fail there with an UnboundLocalError)."""
    push = Push.from_heading(600.0, "forward", start_s=0.0, duration_s=0.05)
    cfg = SimulationConfig(total_s=0.15)
    res = simulate_stepping(character, push, cfg, StepConfig(timing=timing))
    assert res.summary["steps"] == 0 and res.summary["contacts"] == []
    assert len(res.motion.time) == round(cfg.total_s / res.motion.dt) + 1
    assert "step" not in set(res.motion.phase)


def test_rule_contacts_come_when_the_ratio_is_met(fig7, fig9):
    """A step planned to meet the ratio rule hovers its sole just above the ground from the
    planned contact frame (``swing_s`` is the planned swing) and puts it down in the frame whose
    alpha/theta comes nearest r (``contact_by_ratio``), at most ``max_late_s`` later: the
    contacts of Figs. 7 and 9 come 0 to 2 frames after the planned one, each within 0.02 of r
    (one frame changes alpha/theta by ~0.05 to 0.07, so a foot put down at the planned frame
    regardless would miss by that much)."""
    late = round(StepConfig().max_late_s / fig7[0].motion.dt)
    for res, _ in (fig7, fig9):
        met = [c for c in res.summary["contacts"] if c["ratio_met"]]
        assert met
        for c in met:
            planned = c["lift_frame"] + round(c["swing_s"] / res.motion.dt)
            assert planned <= c["frame"] <= planned + late
            assert c["ratio"] == pytest.approx(1.20, abs=0.02)


@pytest.mark.parametrize("trim", [StepConfig().landing_trim_mps, 0.0])
def test_landing_trim_meets_the_rule_where_no_frame_does(character, trim):
    """Left 0.4 s x 160 N: near its contact alpha/theta falls several hundredths a frame, so
    the hovering sole can come down off r +- 0.02 (1.122 in the frame the rule picks). The
    landing trim (``StepConfig.landing_trim_mps``) moves the sole a few mm over its last
    frames toward the point where the rule's frame meets r (1.193); with it off the contact
    misses. (150 N showed it, at 1.229, before the arms were kept out of the body.)"""
    res, push = _run(character, 0.4, "auto", magnitude=160.0, direction="left",
                     landing_trim_mps=trim)  # fmt: skip
    (c,) = res.summary["contacts"]
    assert c["ratio_met"]
    if trim > 0.0:
        assert c["ratio"] == pytest.approx(1.20, abs=0.02)
        assert_upright_and_still(character, res)
        check_physical_validity(character, res.motion, push)
    else:
        assert abs(c["ratio"] - 1.20) > 0.02


@pytest.mark.parametrize("value", [0.0, 1.01, float("nan")])
def test_reach_fraction_is_a_fraction_of_the_straight_leg(value):
    with pytest.raises(InvalidInputError, match="reach_fraction"):
        StepConfig(reach_fraction=value)


def test_a_reach_too_short_for_the_ground_is_refused_before_the_run(character):
    """A reach_fraction whose leg cannot reach the ground from a standing hip even at the
    deepest dip fails up front, naming the value and the least one that can, instead of a
    planning error mid-run reported as a fall."""
    lm = character.skeleton.landmarks
    least = (lm["hip_l"][2] - lm["ankle_l"][2] - StepConfig().max_dip_m - REACH_SLACK_M) / (
        character.skeleton.leg_length("l")
    )
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.4)
    with pytest.raises(InvalidInputError, match=r"reach_fraction 0\.85 .* at least 0\.89"):
        simulate_stepping(character, push, SimulationConfig(total_s=0.5),
                          StepConfig(reach_fraction=0.85))  # fmt: skip
    StepConfig(reach_fraction=least + 1e-6).check_reach(character.skeleton)
    with pytest.raises(InvalidInputError, match="reach_fraction"):
        StepConfig(reach_fraction=least - 1e-6).check_reach(character.skeleton)


@pytest.mark.parametrize("speed", [-0.01, StepConfig().touch_speed_mps, float("nan")])
def test_landing_trim_must_stay_below_the_touch_speed(speed):
    with pytest.raises(InvalidInputError, match="landing_trim_mps"):
        StepConfig(landing_trim_mps=speed)


def _standing(character) -> tuple[mujoco.MjData, np.ndarray]:
    """``(data, com)``: the character standing in its model pose, positions computed, and its
    CoM (m, world), the state the planner tests plan from."""
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_fwdPosition(m, d)
    return d, d.subtree_com[1].copy()


def test_plan_keeps_the_lift_off_velocity(character):
    """The rigid pendulum drops the radial part of the CoM velocity; the plan's CoM target
    starts with the body's own velocity and converges to the pendulum's."""
    from solver.step_plan import plan_step

    d, com = _standing(character)
    vel = np.array([0.8, 0.0, -0.3])  # forward and down: partly along the stance leg
    push = Push.from_heading(0.0, "forward", start_s=0.0, duration_s=0.1)
    cfg = StepConfig()
    plan = plan_step(character, d, com, vel, 0.5, push, cfg)
    c0, v0, _ = plan.targets(plan.t_lift)
    assert np.allclose(c0, com, atol=1e-9) and np.allclose(v0, vel, atol=1e-9)
    assert np.linalg.norm(plan.ipm.com_vel[0] - vel) > 0.05  # the rigid rod drops some of it
    t_late = plan.t_lift + 6 * cfg.offset_tau_s
    v_late = plan.targets(t_late)[1]
    v_plan = plan.ipm.sample(t_late)[1]
    v_plan[2] -= plan._dip(t_late)[1]  # a dip that sinks into the contact goes on sinking
    assert np.linalg.norm(v_late - v_plan) < 0.01 * np.linalg.norm(vel)


@pytest.mark.parametrize(
    "vel, cfg, cut, relaxed",
    [
        # Forward: at 0.29-0.30 s the rule's landing needs a deeper smoothstep dip than allowed.
        ([0.7, 0.0, -0.1], {"reach_fraction": 1.0}, "reach", {"max_dip_acc": 6.0}),
        # Sideways: the landing there needs more swing-ankle roll than its range less the margin.
        ([0.0, 0.7, -0.05], {}, "swing ankle roll", {"roll_margin_rad": 0.0}),
        # Beyond reach at every contact time: clamped, at the shortest swing.
        ([1.1, 0.0, -0.1], {}, "rule beyond reach", None),
    ],
)
def test_a_swing_shorter_than_swing_s_says_why(character, vel, cfg, cut, relaxed):
    """A step lands before ``swing_s`` only where a later contact is ruled out (the issue's
    "where the rule's landing point is out of reach, land earlier"), and ``swing_cut`` names
    what ruled it out: relaxing just that limit lets the step swing its full ``swing_s``."""
    from solver.step_plan import plan_step

    d, com = _standing(character)
    push = Push.from_heading(0.0, "forward", start_s=0.0, duration_s=0.1)
    base = StepConfig(**cfg)
    plan = plan_step(character, d, com, np.array(vel), 0.5, push, base)
    assert plan.t_contact - plan.t_lift < base.swing_s - 1e-9
    assert plan.swing_cut.split(", ")[0] == cut
    if relaxed is None:
        assert not plan.ratio_met
        assert plan.t_contact - plan.t_lift == pytest.approx(base.min_swing_s)
    else:
        assert plan.ratio_met
        free = plan_step(character, d, com, np.array(vel), 0.5, push, StepConfig(**cfg, **relaxed))
        assert free.t_contact - free.t_lift == pytest.approx(base.swing_s)
        assert free.swing_cut == "" and free.ratio_met


@pytest.mark.parametrize("name", ["smooth", "falling", "ramp"])
def test_dip_profiles_are_consistent(name):
    """Each dip profile's rate and acceleration are the time derivatives of its lowering
    (central differences). The smoothstep reaches ``d`` at rest; the sinking ones reach it
    still sinking (falling: at constant acceleration ``2 d / T^2``; ramp: acceleration rising
    from 0 to ``6 d / T^2``) and then go on at their contact speed."""
    from solver.step_plan import _SINKING_POWER, _dip_profile, _sinking_profile

    d, T, h = 0.05, 0.25, 1e-6
    if name == "smooth":
        profile = _dip_profile
    else:

        def profile(x, d, T):
            return _sinking_profile(x, d, T, _SINKING_POWER[name])

    sinking = name != "smooth"
    for x in np.linspace(0.05, 1.3 if sinking else 0.95, 12):
        _, v, a = profile(float(x), d, T)
        zp, vp, _ = profile(float(x) + h / T, d, T)
        zm, vm, _ = profile(float(x) - h / T, d, T)
        assert (zp - zm) / (2 * h) == pytest.approx(v, rel=1e-6, abs=1e-9)
        if abs(x - 1.0) > 1e-3:
            assert (vp - vm) / (2 * h) == pytest.approx(a, rel=1e-5, abs=1e-6)
    z1, v1, a1 = profile(1.0 - 1e-12, d, T)
    assert z1 == pytest.approx(d)
    if name == "falling":
        assert v1 == pytest.approx(2 * d / T)
        assert profile(0.5, d, T)[2] == pytest.approx(2 * d / T**2)
    elif name == "ramp":
        assert v1 == pytest.approx(3 * d / T) and a1 == pytest.approx(6 * d / T**2)
        assert profile(1e-9, d, T)[2] == pytest.approx(0.0, abs=1e-6)
    else:
        assert v1 == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("profile", ["smooth", "falling", "ramp"])
def test_plan_table_matches_the_interpolated_plan(character, profile):
    """The per-plan table of CoM targets (read at frame times) equals the plan evaluated away
    from the sample times (pendulum interpolation, dip and lift-off offset added per call),
    for each dip profile."""
    from solver.step_plan import plan_step

    d, com = _standing(character)
    push = Push.from_heading(300.0, "forward", start_s=0.4, duration_s=0.1)
    plan = plan_step(character, d, com, np.array([0.9, 0.0, -0.2]), 0.4, push, StepConfig())
    plan.dip_m = 0.03  # exercise the dip, which this standing start may not need
    plan.dip_profile = profile
    dt, eps = 0.01, 1e-7
    # Strictly inside the swing: the dip's acceleration steps at lift-off and at the contact.
    for k in range(round(0.4 / dt) + 1, round(plan.t_contact / dt)):
        t = k * dt
        table = plan.targets(t)
        assert not table.flags.writeable  # shared rows
        off = plan.targets(t + eps)  # off the sample times: interpolated
        assert np.allclose(table[:2], off[:2], atol=1e-5)
        assert np.allclose(table[2], off[2], atol=2e-3)


def test_first_step_from_standing_sinks_into_the_rule(character):
    """Forward 350 N for 0.1 s: from straight standing legs the rule's landing is beyond reach
    with a smoothstep dip (5 mm at best); the dip ramps into the step instead (its acceleration
    rising from zero, which a nearly straight stance knee can follow), and the contact meets
    alpha/theta = 1.20 +- 0.02 with the lean within 10 % of the IPM; the body ends upright,
    still and the motion is physically valid."""
    res, push = _run(character, 0.1, "auto", magnitude=350.0, total_s=3.5)
    assert res.outcome == "stepped", res.summary.get("reason")
    c = res.summary["contacts"][0]
    assert c["dip_profile"] == "ramp" and c["ratio_met"], c
    assert c["ratio"] == pytest.approx(1.20, abs=0.02)
    assert c["lean_gap"] <= 0.10
    assert_upright_and_still(character, res)
    check_physical_validity(character, res.motion, push)


def test_auto_steps_when_the_capture_point_first_leaves(character):
    """450 N for 0.1 s forward: the feet-planted controller pulls the capture point back inside
    for a while by folding at the hips (~90 deg) before it leaves for good; stepping starts at
    its first exit instead (after the reaction delay), with the body still upright."""
    res, push = _run(character, 0.1, "auto", magnitude=450.0)
    assert res.outcome == "stepped", res.summary.get("reason")
    first = int(np.flatnonzero(res.motion.phase == "step")[0])
    assert first * res.motion.dt <= push.start_s + 0.2 + 0.05
    assert res.summary["peak_angles_deg"]["hip_flexion"] < 60.0
    check_physical_validity(character, res.motion, push)


def test_backward_long_push_steps_and_stands(character):
    """Backward 200 N for 0.4 s (80 N s): the second step is a running step that lifts off
    with the CoM still in front of the first landing foot, so its lean points forward while the
    body falls backward; along the lean it put that foot 0.24 m ahead of the other one and the
    body fell after two steps. Aimed at the capture point (``backward_toward_capture``) every
    step lands behind and the body ends upright and still."""
    res, push = _run(character, 0.4, "auto", magnitude=200.0, direction="backward", total_s=4.0)
    assert res.outcome == "stepped", res.summary.get("reason")
    assert res.summary["steps"] >= 2
    assert_upright_and_still(character, res)
    check_physical_validity(character, res.motion, push)
    m = res.motion
    x0 = {s: m.body_pos[0][m.body_names.index(f"foot_{s}")][0] for s in "lr"}
    for c in res.summary["contacts"]:
        assert c["lean_gap"] <= 0.10
        foot = m.body_names.index(f"foot_{c['swing']}")
        assert m.body_pos[c["frame"]][foot][0] < x0[c["swing"]] - 0.2  # behind where it stood


def test_landing_settles_over_the_middle_without_a_late_lurch(character):
    """Backward 250 N for 0.2 s: the landing's braking stops the CoM 13 cm behind the soles'
    midpoint, slow there. Handed over to the feet-planted controller at that point, its PD
    moved the CoM the rest of the way late, at up to 0.18 m/s 1.8 s after the contact (0.10 m/s
    2 s after it). The landing controller now brings the CoM over the midpoint first
    (``settle_offset_m``): one recoil, then still. (Without the stand-up step, which would
    bring the feet together 1.3 s after the contact: the landing's settling is tested here.)"""
    res, push = _run(character, 0.2, "auto", magnitude=250.0, direction="backward", total_s=3.5,
                     stand_up_step=False)  # fmt: skip
    assert res.outcome == "stepped", res.summary.get("reason")
    m = res.motion
    k = res.summary["contacts"][-1]["frame"]
    speed = np.linalg.norm(np.diff(m.com, axis=0), axis=1) / m.dt  # speed[i]: frame i to i + 1
    assert speed[k + round(1.2 / m.dt) :].max() < 0.1
    assert speed[k + round(2.0 / m.dt) :].max() < 0.05
    assert_upright_and_still(character, res)
    check_physical_validity(character, m, push)


@pytest.mark.parametrize("close_wider_than_m, steps, closing", [(np.inf, 2, 0), (0.35, 1, 1)])
def test_a_mirrored_push_gives_the_mirrored_motion(character, close_wider_than_m, steps,
                                                   closing):  # fmt: skip
    """The character is left-right symmetric, so a diagonal push and its mirror image (heading
    -h for h) must give mirror-image motions: the same outcome and steps, each step with the
    other leg, the CoM with y negated. Backward-left 350 N x 0.2 s takes two steps, so the
    plans, both single supports and the landings all enter the comparison; with the closing
    step (the default) one, and the feet are brought together after it."""
    runs = [_run(character, 0.2, "auto", 350.0, heading, close_wider_than_m=close_wider_than_m)[0]
            for heading in (135.0, -135.0)]  # fmt: skip
    a, b = runs
    assert a.outcome == b.outcome == "stepped"
    assert a.summary["steps"] == b.summary["steps"] == steps
    other = {"l": "r", "r": "l"}
    for key in ("contacts", "stand_up_steps"):
        assert [other[c["swing"]] for c in a.summary[key]] == [c["swing"] for c in b.summary[key]]
    assert len(a.summary["stand_up_steps"]) == closing
    for ca, cb in zip(a.summary["contacts"], b.summary["contacts"], strict=True):
        assert ca["frame"] == cb["frame"]
        assert ca["ratio"] == pytest.approx(cb["ratio"], abs=1e-6)
    mirrored = b.motion.com * np.array([1.0, -1.0, 1.0])
    assert a.motion.com.shape == mirrored.shape
    assert np.abs(a.motion.com - mirrored).max() < 1e-9
    assert np.array_equal(a.motion.support, b.motion.support[:, ::-1])


@pytest.mark.parametrize(
    "vel, beyond_toe",
    [([0.6, 0.85, 0.0], True), ([0.2, 0.9, 0.0], False)],
)
def test_the_other_foot_catches_a_fall_past_the_landed_foots_toe(character, vel, beyond_toe):
    """The planner's ``run_past_landed_foot`` rule, from standing with the left foot the one
    that has just landed: a fall mostly to the left (the heading's lateral part above 0.7)
    gives the next step to that foot. With the capture point farther past its toe than beyond
    its outer side (CoM velocity 0.6 m/s forward, 0.85 left: 0.24 m past the ankle, 0.18 m
    out) the right foot steps instead, on its own side of the left; beyond the outer side
    (0.2 forward, 0.9 left: 0.12 past, 0.20 out) the left foot steps again. Without the rule
    the left foot steps either way."""
    from solver.step_plan import plan_step

    d, com = _standing(character)
    push = Push.from_heading(0.0, "forward", start_s=0.0, duration_s=0.1)
    for rule in (True, False):
        plan = plan_step(character, d, com, np.array(vel), 0.5, push,
                         StepConfig(run_past_landed_foot=rule), (True, True), "l")  # fmt: skip
        assert plan.swing == ("r" if rule and beyond_toe else "l")
        if plan.swing == "r":  # never across the left foot
            left = d.xpos[character.feet["l"].body]
            assert plan.landing_ankle[1] <= left[1] - StepConfig().min_width_m + 1e-9


@pytest.mark.parametrize("run_past", [True, False])
def test_a_diagonal_fall_past_the_landed_foot_goes_to_the_other(character, run_past):
    """Forward-left (20 deg) 450 N x 0.2 s. After the first two steps the body still falls
    mostly sideways by its velocity, which gives the next step to the left foot that has just
    landed, but the capture point is past that foot's toe, not its outer side: the right foot
    steps instead, a running step (``run_past_landed_foot``), and the body stands after three
    steps. Without the rule the landed left foot lifts again, with the far right foot as the
    stance. Either way the motion is physically valid. (Backward-left 400 N x 0.2 s showed it
    first; then forward-left 45 deg 450 N and 400 N x 0.2 s, until the arms' rows were taken
    from 4 cm; then backward-left 450 N x 0.2 s, until the ankle's roll range was made
    anatomical; then 45 deg 450 N x 0.1 s, until the arms' rows were made position-level: one
    step. The planner-level test above shows the rule itself.)"""
    push = Push.from_heading(450.0, 20.0, start_s=0.2, duration_s=0.2)
    res = simulate_stepping(character, push, SimulationConfig(total_s=4.0),
                            StepConfig(run_past_landed_foot=run_past))  # fmt: skip
    legs = [c["swing"] for c in res.summary["contacts"]]
    if run_past:
        assert legs == ["r", "l", "r"] and res.outcome == "stepped"
    else:
        assert legs[:3] == ["r", "l", "l"]
    check_physical_validity(character, res.motion, push)


@pytest.mark.parametrize(
    "heading, force, duration, body, start, timing",
    [
        (20.0, 192.0, 0.3, "head", 0.0, "auto"),
        (142.0, 102.0, 0.3, "thorax", 0.0, "auto"),
        (133.0, 202.0, 0.2, "head", 0.35, "auto"),
        (305.0, 125.0, 0.4, "abdomen", 0.1, "immediate"),
        (110.0, 246.0, 0.2, "abdomen", 0.1, "auto"),
        (174.0, 264.0, 0.3, "pelvis", 0.2, "immediate"),
        # Falls with the stance sole carrying 43 N: the friction rows at an octagon vertex, met
        # to DAQP's tolerance, put |F_t| / F_z 6e-9 above mu without FRICTION_ROW_MARGIN.
        (275.13288073519163, 292.5354915874177, 0.4, "thorax", 0.2, "auto"),
        # Its second step's late landing correction took the left foot to 1.5 cm beside the
        # right one, the soles 4.9 cm into each other, when it did not keep the side rule.
        (297.88638095168403, 207.90339592194402, 0.3, "thorax", 0.2, "auto"),
    ],
)
def test_pushes_in_any_direction_at_any_body_stay_physically_valid(
    character, heading, force, duration, body, start, timing
):
    """Pushes off the four cardinal directions, at other bodies and times (drawn at random once,
    then fixed): an outcome of the vocabulary (a fall with its reason) and every frame
    physically valid, the soles' twist included. Without the feet-planted twist bound the
    thorax and head pushes at 142 and 133 deg twist their soles beyond friction (3.3 and
    0.2 N m)."""
    push = Push.from_heading(force, heading, body=body, start_s=start, duration_s=duration)
    res = simulate_stepping(character, push, SimulationConfig(total_s=3.0),
                            StepConfig(timing=timing))  # fmt: skip
    assert res.outcome in ("balanced", "stepped", "fell")
    if res.outcome == "fell":
        assert res.summary["reason"]
    check_physical_validity(character, res.motion, push)


def test_recovery_reference_keeps_the_soles_on_their_anchors(character, fig7):
    """After Fig. 7's first, long step the trailing leg is straight at its hip's range limit:
    the upright reference must still leave both soles where they are (the IK's active set
    lets the other joints make up for the held ones), within the joint ranges."""
    res, _ = fig7
    q = res.motion.qpos[res.summary["contacts"][0]["frame"]]
    ref = recovery_reference(character, q, res.motion.qpos[0], StepConfig().stand_up_weight)
    m = character.model
    d = mujoco.MjData(m)
    sole = {}
    for name, pose in (("now", q), ("ref", ref)):
        d.qpos[:] = pose
        mujoco.mj_kinematics(m, d)
        sole[name] = {s: d.site_xpos[character.feet[s].site].copy() for s in "lr"}
    for s in "lr":
        assert np.linalg.norm(sole["ref"][s] - sole["now"][s]) < 1e-3, s
    assert joint_range_excess(m, ref) <= 1e-9


def test_leg_clearance_sees_crossed_legs(character):
    """The legs' clearance (``mj_geomDistance`` over left-right geom pairs) is the thighs' gap
    at the hips standing (hip centres 0.16 m apart, capsules of radius 0.04), and negative with
    both hips adducted so far that the legs cross."""
    m = character.model
    d = mujoco.MjData(m)
    pairs = leg_geom_pairs(character)
    assert len(pairs) == 9
    mujoco.mj_kinematics(m, d)
    assert leg_clearance(m, d, pairs) == pytest.approx(0.08, abs=1e-3)
    for name, q in (("hip_l_x", -0.45), ("hip_r_x", 0.45)):
        d.qpos[m.jnt_qposadr[m.joint(name).id]] = q
    mujoco.mj_kinematics(m, d)
    assert leg_clearance(m, d, pairs) < -0.05


def test_a_shorter_run_is_the_start_of_a_longer_one(character):
    """Whether and when the body steps does not depend on the simulated time. Forward 200 N x
    0.2 s sways back inside its feet and out again: its capture point first leaves them at
    0.38 s, feet-planted balance is lost at 2.0 s, and the body steps from 0.40 s (once it
    reacts, after the 0.2 s delay). A 1.2 s run steps there too, frame for frame the start of
    a 3 s one (the prediction runs on past the simulated time, ``StepConfig.predict_s``); a
    balanced run is the feet-planted run itself; a run ended before 0.40 s keeps its feet and
    says when the step comes. Forward 400 N x 0.2 s's second step is decided after 1.2 s (the
    capture point out of the new support for ``capture_horizon_s``): a 1.2 s run looks on past
    its end and takes it too, the same to its contact."""

    def run(force, total_s):
        push = Push.from_heading(force, "forward", start_s=0.2, duration_s=0.2)
        return simulate_stepping(character, push, SimulationConfig(total_s=total_s), StepConfig())

    short, long = run(200.0, 1.2), run(200.0, 3.0)
    assert [c["frame"] for c in short.summary["contacts"]] == [70]
    np.testing.assert_array_equal(short.motion.qpos, long.motion.qpos[: len(short.motion.qpos)])
    assert "warning" not in short.summary
    early = run(200.0, 0.35)
    assert early.outcome == "balanced" and "steps at 0.40 s" in early.summary["warning"]
    calm = run(100.0, 1.0)  # balanced: the feet-planted run of the simulated time itself
    push = Push.from_heading(100.0, "forward", start_s=0.2, duration_s=0.2)
    alone = simulate(character, push, SimulationConfig(total_s=1.0))
    assert calm.outcome == "balanced" and "warning" not in calm.summary
    np.testing.assert_array_equal(calm.motion.qpos, alone.motion.qpos)
    short, long = run(400.0, 1.2), run(400.0, 3.0)
    frames = [c["frame"] for c in short.summary["contacts"]]
    assert frames == [c["frame"] for c in long.summary["contacts"]][:2] == [61, 113]
    np.testing.assert_array_equal(short.motion.qpos[:114], long.motion.qpos[:114])
    assert len(short.motion.qpos) == 121
