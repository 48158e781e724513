"""The lower-body IK choice (``experiments/ik_choice.py``): the paper's scheme, an IK pose for the
lower body each frame, leaves frames with no valid ground reaction, whichever IK makes the
pose; both IKs reach every frame's targets."""

import pytest

from experiments import ik_choice
from solver.character import default_character
from solver.push import Push


@pytest.fixture(scope="module")
def fig7_scheme():
    character = default_character()
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.4)
    swings, res = ik_choice.record_swings(character, push, "auto")
    stats = {}
    for solver in (ik_choice.PinvIK, ik_choice.MinkIK):
        st = stats[solver.name] = ik_choice.SchemeStats()
        for sw in swings:
            ik_choice.paper_scheme(character, sw, solver(character, sw), st)
    return res, stats


def test_per_frame_ik_pose_breaks_the_ground_reaction(fig7_scheme):
    res, stats = fig7_scheme
    assert res.outcome == "stepped"
    n_frames = sum(1 for p in res.motion.phase if p == "step")
    for st in stats.values():
        assert st.failed == 0, st.failure
        assert st.frames >= n_frames - 2 * res.summary["steps"]  # every swing's inner frames
        assert st.invalid >= 0.1 * st.frames, (st.invalid, st.frames)
        assert st.peak_acc > 250.0  # beyond the legs' bound in the stepping QP


def test_both_iks_reach_every_frame_within_the_ranges(fig7_scheme):
    """The damped pseudo-inverse with its active set on the joint limits converges where
    mink does (with clipping alone it stalled at a limit, its stance sole 7 mm off)."""
    _, stats = fig7_scheme
    for st in stats.values():
        assert max(st.iterations) < ik_choice.MAX_ITERATIONS
        assert max(st.e_swing, st.e_com, st.e_stance) < 0.01  # mm
        assert st.range_excess <= 1e-5  # rad: mink's QP tolerance
