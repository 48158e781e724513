"""Graded response of feet-planted balance and the value of the whole-body strategy.

Prints, for 0.1 s pushes at the pelvis:
1. a forward sweep 25..800 N: outcome and phases used (PD only -> QP -> needs_step) and the
   thresholds between them;
2. per direction and strategy (whole_body, ankle), the largest push recovered without a step
   (bisection to 4 N) and the peak joint angles at that push.

Run: ``.venv/bin/python experiments/feet_planted_sweep.py`` (a few seconds on 2 cores).
"""

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig, simulate

_CHARACTER = None


def run(force: float, direction: str = "forward", strategy: str = "whole_body") -> dict:
    global _CHARACTER
    if _CHARACTER is None:
        _CHARACTER = default_character()
    cfg = SimulationConfig(total_s=2.5)
    cfg.balance.strategy = strategy
    r = simulate(_CHARACTER, Push.from_heading(force, direction, duration_s=0.1), cfg)
    return r.summary


def limit(direction: str, strategy: str) -> tuple[float, dict]:
    lo, hi, best = 0.0, 800.0, {}
    while hi - lo > 4.0:
        mid = 0.5 * (lo + hi)
        s = run(mid, direction, strategy)
        if s["outcome"] == "balanced":
            lo, best = mid, s
        else:
            hi = mid
    return lo, best


def main() -> None:
    forces = list(range(25, 801, 25))
    with ProcessPoolExecutor(max_workers=2) as pool:
        sweep = list(pool.map(run, forces))
        print("force_N  outcome     phases")
        kind_prev, thresholds = None, []
        for f, s in zip(forces, sweep, strict=True):
            kind = (
                "needs_step" if s["outcome"] != "balanced" else ("qp" if s["qp_frames"] else "pd")
            )
            if kind != kind_prev and kind_prev is not None:
                thresholds.append(f"{kind_prev} -> {kind} at {f} N")
            kind_prev = kind
            print(f"{f:7d}  {s['outcome']:10s}  {','.join(s['strategies'])}")
        print("thresholds:", "; ".join(thresholds))
        jobs = [(d, st) for d in ("forward", "backward", "left", "right")
                for st in ("whole_body", "ankle")]  # fmt: skip
        limits = list(pool.map(limit, *zip(*jobs, strict=True)))
    print("\ndirection  strategy    largest_recovered_N  peak angles (deg) at that push")
    for (d, st), (f, s) in zip(jobs, limits, strict=True):
        print(f"{d:9s}  {st:10s}  {f:19.0f}  {s.get('peak_angles_deg')}")


if __name__ == "__main__":
    main()
