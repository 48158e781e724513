"""Controller speed: time per control step and per 3 s simulation, DAQP vs SciPy SLSQP.

Run: ``.venv/bin/python bench/bench_controller.py``. Prints one line per QP backend.
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig, simulate


def main() -> None:
    character = default_character()
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.1)
    for solver in ("daqp", "slsqp"):
        runs = 3 if solver == "daqp" else 1
        times, qp_times = [], []
        for _ in range(runs):
            cfg = SimulationConfig(total_s=3.0)
            cfg.balance.qp_solver = solver
            r = simulate(character, push, cfg)
            times.append(r.step_times_s)
            qp = r.step_times_s[np.isin(r.motion.phase, ["qp", "delay"])]
            qp_times.append(qp)
        st = np.concatenate(times)
        qt = np.concatenate(qp_times)
        print(
            f"{solver:6s} outcome={r.outcome:10s} step median {np.median(st) * 1e6:7.1f} us"
            f"  p90 {np.percentile(st, 90) * 1e6:7.1f} us  QP-frame median {np.median(qt) * 1e6:7.1f} us"
            f"  3 s simulation {st.sum() / runs:.3f} s controller time"
        )


if __name__ == "__main__":
    main()
