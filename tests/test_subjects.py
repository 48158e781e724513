"""The paper's subjects as stepping presets: looked up by name, and each one's ratio met at
Fig. 9's contact, with steps that grow with the ratio."""

import pytest

from solver.errors import InvalidInputError
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.stepping import StepConfig, simulate_stepping
from solver.subjects import PAPER_SUBJECTS, subject_preset


def test_names_are_read_leniently_and_unknown_ones_name_the_choices():
    assert subject_preset("Subject 2") is subject_preset("subject2") is PAPER_SUBJECTS["2"]
    assert subject_preset(" AVERAGE ") is PAPER_SUBJECTS["average"]
    with pytest.raises(InvalidInputError, match=r"unknown subject '5'.*average, 1, 2, 3, 4"):
        subject_preset("5")


def test_the_average_is_the_step_config_default_and_a_base_keeps_its_other_fields():
    avg = PAPER_SUBJECTS["average"].step_config()
    d = StepConfig()
    assert (avg.alpha_ratio, avg.leg_stiffness) == (d.alpha_ratio, d.leg_stiffness)
    assert PAPER_SUBJECTS["2"].values() == (1.07, 17.9e3)
    assert PAPER_SUBJECTS["2"].values(1.2) == (1.2, 17.9e3)  # an explicit value wins
    cfg = PAPER_SUBJECTS["3"].step_config(StepConfig(timing="immediate", swing_s=0.32))
    assert (cfg.timing, cfg.swing_s, cfg.alpha_ratio, cfg.leg_stiffness) == (
        "immediate", 0.32, 1.30, 12.7e3)  # fmt: skip


def test_each_subject_meets_its_own_ratio_and_steps_farther_with_a_larger_one(character):
    """Fig. 9 (300 N x 0.1 s forward, ``immediate``) with each subject's ratio and stiffness:
    one step whose contact meets that subject's alpha_c / theta_c within 0.02; the step is
    longer the larger the ratio (1.07 to 1.30: 0.45 to 0.51 m)."""
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.1)
    lengths = {}
    for p in PAPER_SUBJECTS.values():
        res = simulate_stepping(character, push, SimulationConfig(total_s=1.5),
                                p.step_config(StepConfig(timing="immediate")))  # fmt: skip
        assert res.outcome == "stepped" and res.summary["steps"] == 1, (p.name, res.outcome)
        (c,) = res.summary["contacts"]
        assert abs(c["ratio"] - p.alpha_ratio) <= 0.02, (p.name, c["ratio"])
        lengths[p.alpha_ratio] = res.summary["step_lengths_m"][0]
    ordered = [lengths[r] for r in sorted(lengths)]
    assert ordered == sorted(ordered) and ordered[-1] - ordered[0] > 0.03, lengths
