"""Controller speed: time per control step and per 3 s simulation (paper Fig. 8 push).

Run: ``.venv/bin/python bench/bench_controller.py``. Prints one line per variant: DAQP with the
compiled per-frame algebra (:mod:`solver.kernels`, the default), DAQP with the numpy path (what
runs inside Blender, which has no numba; measured in a subprocess with ``STEPBALANCE_NUMBA=0``),
and SciPy SLSQP as the QP baseline. Times are wall-clock per ``FeetPlantedController.step``
call; the first run of each variant is a warm-up (numba's cached compilation, caches) and is not
counted.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig, simulate


def main() -> None:
    from solver import kernels

    if not kernels.AVAILABLE:  # the child run of the numpy path
        run_variants((("daqp", 3),))
        return
    run_variants((("daqp", 5),))
    env = {**os.environ, "STEPBALANCE_NUMBA": "0"}
    subprocess.run([sys.executable, __file__], env=env, check=True)
    run_variants((("slsqp", 1),))


def run_variants(variants) -> None:
    from solver import kernels

    character = default_character()
    push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=0.1)
    for solver, runs in variants:
        times, qp_times = [], []
        for i in range(runs + 1):
            cfg = SimulationConfig(total_s=3.0)
            cfg.balance.qp_solver = solver
            r = simulate(character, push, cfg)
            if i == 0:
                continue
            times.append(r.step_times_s)
            qp_times.append(r.step_times_s[np.isin(r.motion.phase, ["qp", "delay"])])
        st = np.concatenate(times)
        qt = np.concatenate(qp_times)
        path = "compiled" if kernels.AVAILABLE else "numpy"
        print(
            f"{solver:6s} {path:8s} outcome={r.outcome:9s} step median {np.median(st) * 1e6:6.1f} us"
            f"  p90 {np.percentile(st, 90) * 1e6:7.1f} us  QP-frame median"
            f" {np.median(qt) * 1e6:7.1f} us  3 s simulation {st.sum() / runs:.3f} s controller time"
        )


if __name__ == "__main__":
    main()
