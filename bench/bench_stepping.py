"""Stepping controller speed on the paper's Fig. 7 (300 N, 0.4 s, ``auto``) and Fig. 9 pushes.

Run: ``.venv/bin/python bench/bench_stepping.py``. Prints, per scenario, the outcome, the total
controller time of the simulation, the median/p90 per frame over all frames and over the
stepping (single-support) frames, with the range of the runs' own medians (this machine's load
moves them by +-10 %). Target (issue 3): <= 300 us median per stepping frame. A first
run of each scenario is a warm-up (numba's cached compilation) and is not counted;
``STEPBALANCE_NUMBA=0`` measures the numpy path (what runs inside Blender).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.stepping import StepConfig, simulate_stepping

SCENARIOS = (("Fig. 7", 0.4, "auto"), ("Fig. 9", 0.1, "immediate"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="timed runs per scenario")
    runs = ap.parse_args().runs
    character = default_character()
    for name, dur, timing in SCENARIOS:
        push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=dur)
        all_t, step_t, total = [], [], 0.0
        for i in range(runs + 1):
            r = simulate_stepping(
                character, push, SimulationConfig(total_s=3.0), StepConfig(timing=timing)
            )
            if i == 0:
                continue
            st = r.step_times_s
            is_step = r.motion.phase[: len(st)] == "step"
            all_t.append(st)
            step_t.append(st[is_step])
            total += st.sum()
        st, sp = np.concatenate(all_t), np.concatenate(step_t)
        per_run = [np.median(x) * 1e6 for x in step_t if len(x)]
        step_txt = (
            f"stepping median {np.median(sp) * 1e6:7.1f} us  p90 {np.percentile(sp, 90) * 1e6:7.1f} us"
            f" ({len(sp) // runs} frames; run medians {min(per_run):.0f}-{max(per_run):.0f} us)"
            if len(sp)
            else "no stepping frames"
        )
        print(
            f"{name}: outcome={r.outcome:8s} steps={r.summary['steps']}  "
            f"step median {np.median(st) * 1e6:7.1f} us  p90 {np.percentile(st, 90) * 1e6:7.1f} us  "
            f"{step_txt}  {r.summary['duration_s']:.2f} s simulation {total / runs:.3f} s "
            "controller time"
        )


if __name__ == "__main__":
    main()
