"""The lower-body IK choice (``experiments/ik_choice.py``): the paper's scheme, an IK pose for the
lower body each frame, leaves frames with no valid ground reaction, whichever IK makes the
pose; mink converges where the clipped pseudo-inverse stalls."""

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


def test_mink_converges_where_the_pseudo_inverse_stalls(fig7_scheme):
    _, stats = fig7_scheme
    pinv, mink = stats["pinv"], stats["mink"]
    assert max(pinv.iterations) == ik_choice.MAX_ITERATIONS
    assert max(pinv.e_swing, pinv.e_stance) > 1.0  # mm
    assert max(mink.iterations) < ik_choice.MAX_ITERATIONS
    assert max(mink.e_swing, mink.e_com, mink.e_stance) < 0.01  # mm
    assert mink.range_excess <= 1e-5  # rad: its QP's tolerance
