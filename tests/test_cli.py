import json
import subprocess
import sys

import numpy as np
import pytest

from solver.motion_file import load_motion

KEYS = ("time", "qpos", "qvel", "qacc", "model_xml", "push_force", "push_point", "phase",
        "support", "com", "zmp")  # fmt: skip


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "solver", "simulate", *args], capture_output=True, text=True
    )


@pytest.mark.parametrize(
    "args,word",
    [
        (["--duration", "-1"], "--duration"),
        (["--force", "nan"], "--force"),
        (["--point", "tail"], "--point"),
        (["--direction", "sideways"], "--direction"),
        (["--step-timing", "auto", "--alpha-ratio", "-1"], "--alpha-ratio"),
        (["--step-timing", "later"], "--step-timing"),
        (["--head-righting", "1.5"], "--head-righting"),
        (["--step-timing", "auto", "--max-trunk-tilt", "0"], "--max-trunk-tilt"),
        (["--step-timing", "auto", "--max-trunk-tilt", "200"], "--max-trunk-tilt"),
        (["--step-timing", "auto", "--subject", "5"], "--subject"),
    ],
)
def test_bad_input_names_the_parameter(tmp_path, args, word):
    p = _cli(*args, "--out", str(tmp_path / "x.npz"))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0]
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "x.npz").exists()


def test_simulate_writes_motion_file_and_summary(tmp_path):
    out, png = tmp_path / "m.npz", tmp_path / "m.png"
    p = _cli("--force", "150", "--direction", "45", "--total", "1.0", "--out", str(out),
             "--plot", str(png))  # fmt: skip
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    for k in ("outcome", "strategies", "min_zmp_margin_m", "steps"):
        assert k in summary
    with np.load(out) as z:
        for k in KEYS:
            assert k in z.files, k
    m = load_motion(out)
    assert m.qpos.shape == (101, 36) and m.phase.shape == (101,)
    f = m.push_force[np.linalg.norm(m.push_force, axis=1) > 0][0]
    np.testing.assert_allclose(f / np.linalg.norm(f), [np.sqrt(0.5), np.sqrt(0.5), 0], atol=1e-12)
    assert png.stat().st_size > 10_000


def test_stepping_summary_has_the_common_keys(tmp_path):
    p = _cli("--force", "300", "--duration", "0.1", "--step-timing", "immediate", "--total", "1.5",
             "--out", str(tmp_path / "s.npz"))  # fmt: skip
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "stepped"
    assert summary["steps"] == len(summary["step_lengths_m"]) >= 1
    assert summary["stand_up_steps"] == []  # a short step: no lunge to stand up from
    assert 0.0 < summary["min_zmp_margin_m"] < 0.2
    for c in summary["contacts"]:
        assert {"theta_c", "alpha_c"} <= set(c)


def test_a_subject_sets_the_ratio_and_an_explicit_flag_overrides_it(tmp_path):
    """Fig. 9 with the paper's subject 2 (alpha_c / theta_c 1.07), then with its ratio
    overridden by --alpha-ratio 1.2: each contact meets the ratio asked for."""
    ratios = []
    for extra in ([], ["--alpha-ratio", "1.2"]):
        p = _cli("--force", "300", "--duration", "0.1", "--step-timing", "immediate",
                 "--total", "1.5", "--subject", "2", *extra, "--out", str(tmp_path / "s.npz"))  # fmt: skip
        assert p.returncode == 0, p.stderr
        summary = json.loads(p.stdout.strip().splitlines()[-1])
        (c,) = summary["contacts"]
        ratios.append(c["alpha_c"] / c["theta_c"])
        # The summary, and the motion file's copy of it, say what the run used.
        used = {"timing": "immediate", "alpha_ratio": 1.2 if extra else 1.07,
                "leg_stiffness": 17.9e3, "stand_up_step": True, "passive_fall": True}  # fmt: skip
        assert summary["step_config"] == used
        assert load_motion(tmp_path / "s.npz").summary["step_config"] == used
    assert abs(ratios[0] - 1.07) <= 0.02 and abs(ratios[1] - 1.20) <= 0.02, ratios


def test_no_stand_up_flag_keeps_the_lunge(tmp_path):
    """Forward 250 N x 0.2 s leaves a lunge: by default (``--step-timing auto`` is the default)
    a stand-up step follows (in the summary and the motion file's copy of it), with
    ``--no-stand-up`` none."""
    for extra, n in (([], 1), (["--no-stand-up"], 0)):
        out = tmp_path / "s.npz"
        p = _cli("--force", "250", "--duration", "0.2", "--total", "3.0", *extra, "--out", str(out))
        assert p.returncode == 0, p.stderr
        summary = json.loads(p.stdout.strip().splitlines()[-1])
        assert summary["steps"] == 1 and len(summary["stand_up_steps"]) == n
        assert summary["step_config"]["timing"] == "auto"
        assert summary["step_config"]["stand_up_step"] is (n == 1)
        assert load_motion(out).summary["stand_up_steps"] == summary["stand_up_steps"]


def test_no_passive_fall_flag_ends_a_fall_where_the_balance_gave_up(tmp_path):
    """Forward 600 N x 0.2 s falls at 0.60 s: by default its motion goes on to the end of
    ``--total`` as the passive fall (phase ``fall``), with ``--no-passive-fall`` it ends at the
    fall's frame."""
    for extra, passive in (([], True), (["--no-passive-fall"], False)):
        out = tmp_path / "f.npz"
        p = _cli("--force", "600", "--duration", "0.2", "--total", "2.0", *extra, "--out",
                 str(out))  # fmt: skip
        assert p.returncode == 0, p.stderr
        summary = json.loads(p.stdout.strip().splitlines()[-1])
        assert summary["outcome"] == "fell" and summary["step_config"]["passive_fall"] is passive
        m = load_motion(out)
        k = summary["fell_frame"]
        assert len(m.time) == (201 if passive else k)
        assert ("fall" in summary["strategies"]) is passive


def test_step_timing_off_keeps_the_feet_planted(tmp_path):
    """``--step-timing off``: the same push ends at ``needs_step``, feet planted, no step."""
    p = _cli("--force", "250", "--duration", "0.2", "--total", "1.5", "--step-timing", "off",
             "--out", str(tmp_path / "s.npz"))  # fmt: skip
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "needs_step" and summary["steps"] == 0
    assert load_motion(tmp_path / "s.npz").support.all()


def test_no_arm_clearance_flag_lets_the_arms_into_the_body(tmp_path):
    """Left 300 N x 0.1 s, absorbed feet planted: the trunk bends onto the hanging arm. By
    default the arms keep clear of the body; with ``--no-arm-clearance`` one goes in."""
    from solver.validate import check_motion

    gaps = {}
    for extra in ([], ["--no-arm-clearance"]):
        out = tmp_path / "a.npz"
        p = _cli("--force", "300", "--direction", "left", "--duration", "0.1", "--total", "2.0",
                 *extra, "--out", str(out))  # fmt: skip
        assert p.returncode == 0, p.stderr
        gaps[bool(extra)] = check_motion(load_motion(out)).min_arm_clearance
    assert gaps[False] > 0.0 and gaps[True] < -0.05, gaps


def test_run_on_simulates_until_the_outcome_is_clear(tmp_path):
    """A run that ends with the capture point still outside the feet says so (``warning``);
    with ``--run-on`` it is simulated again longer (1.5 s at a time) until that is decided, and
    the summary says how long it took (``run_on_s``), as the add-on's bakes do."""
    args = ("--step-timing", "off", "--force", "600", "--duration", "0.15", "--start", "0",
            "--total", "0.35", "--out", str(tmp_path / "r.npz"))  # fmt: skip
    short = json.loads(_cli(*args).stdout.strip().splitlines()[-1])
    assert short["outcome"] == "balanced" and "capture point outside" in short["warning"]
    assert "run_on_s" not in short
    p = _cli(*args, "--run-on")
    assert p.returncode == 0, p.stderr
    on = json.loads(p.stdout.strip().splitlines()[-1])
    assert on["outcome"] == "needs_step" and "warning" not in on
    assert on["run_on_s"] == pytest.approx(0.35 + 1.5)
