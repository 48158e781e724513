"""Reproduce the paper's three experiments (Kudoh et al., Section 6, Figs. 7-9) and print a table.

Fig. 7: 300 N for 0.4 s, ``auto`` timing. In the paper the character first keeps its feet,
rotating its arms, then steps. Here the capture-point prediction fails within the reaction
delay (at 0.31 s), so the steps start right after it (0.40 s), as in Fig. 9.
Fig. 8: 300 N for 0.1 s, ``auto`` (no step expected).
Fig. 9: 300 N for 0.1 s, ``immediate`` (a step right after the reaction delay, shorter than Fig. 7's).

Usage: ``PYTHONPATH=. python experiments/paper_figures.py [--out DIR] [--subject NAME]`` — writes
each motion as NPZ and a stick-figure strip PNG (every 0.08 s, as in the paper) into DIR when
given; ``--subject`` takes the step ratio and landing stiffness of one of the paper's subjects
(``average``, the default, or ``1``-``4``; :mod:`solver.subjects`).
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.stepping import StepConfig, simulate_stepping
from solver.subjects import subject_preset

EXPERIMENTS = (
    ("Fig. 7", 0.4, "auto"),
    ("Fig. 8", 0.1, "auto"),
    ("Fig. 9", 0.1, "immediate"),
)


def stick_strip(motion, path: Path, every_s: float = 0.08) -> None:
    """Side view (x-z) stick figures every ``every_s`` seconds from just before the push until
    the body is still (:func:`solver.plot.strip_frames`), offset along x like the paper's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from solver.plot import strip_frames

    names = list(motion.body_names)
    chains = [
        ["foot_l", "shank_l", "thigh_l", "pelvis", "abdomen", "thorax", "head"],
        ["foot_r", "shank_r", "thigh_r", "pelvis"],
        ["thorax", "upper_arm_l", "forearm_l", "hand_l"],
        ["thorax", "upper_arm_r", "forearm_r", "hand_r"],
    ]
    idx = [[names.index(b) for b in c if b in names] for c in chains]
    frames = strip_frames(motion, every_s)  # from just before the push until still
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(frames)), 2.5))
    for j, k in enumerate(frames):
        off = 0.6 * j
        col = "tab:red" if motion.phase[k] == "step" else "k"
        for c in idx:
            p = motion.body_pos[k][c]
            ax.plot(p[:, 0] + off, p[:, 2], color=col, lw=1)
        ax.plot(motion.com[k, 0] + off, motion.com[k, 2], "o", color="tab:blue", ms=2)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="directory for NPZ and PNG files")
    ap.add_argument("--subject", default="average", help="the paper's subject: average, 1-4")
    args = ap.parse_args()
    subject = subject_preset(args.subject)
    print(f"subject {subject.name}: alpha_c/theta_c {subject.alpha_ratio:.2f}, "
          f"k_b {subject.leg_stiffness:.0f} N/m")  # fmt: skip
    ch = default_character()
    print(
        f"{'experiment':<8} {'push':>12} {'timing':>9} {'outcome':>8} {'steps':>5} "
        f"{'step m':>14} {'theta_c':>8} {'alpha_c':>8} {'ratio':>6} {'lean gap':>8} "
        f"{'end h/h0':>8} {'ctrl us med':>11}"
    )
    for name, dur, timing in EXPERIMENTS:
        push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=dur)
        step = subject.step_config(StepConfig(timing=timing))
        res = simulate_stepping(ch, push, SimulationConfig(total_s=3.0), step)
        s = res.summary
        c = s.get("contacts") or [{}]
        lengths = ",".join(f"{x:.3f}" for x in s.get("step_lengths_m", [])) or "-"
        print(
            f"{name:<8} {f'300N x {dur}s':>12} {timing:>9} {res.outcome:>8} {s['steps']:>5} "
            f"{lengths:>14} {c[0].get('theta_c', float('nan')):>8.3f} "
            f"{c[0].get('alpha_c', float('nan')):>8.3f} {c[0].get('ratio') or float('nan'):>6.3f} "
            f"{c[0].get('lean_gap', float('nan')):>8.3f} "
            f"{float(res.motion.com[-1, 2] / res.motion.com[0, 2]):>8.3f} "
            f"{s['step_time_median_us']:>11}"
        )
        if s.get("reason"):
            print(f"         reason: {s['reason']} (frame {s.get('fell_frame')})")
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            tag = name.replace(". ", "").lower()
            res.motion.save(args.out / f"{tag}.npz")
            stick_strip(res.motion, args.out / f"{tag}.png")


if __name__ == "__main__":
    main()
