"""Random pushes: every motion physically valid, whatever the push.

Draws pushes at random (seeded): any heading, 20-450 N, 0.05-0.4 s, at the pelvis, abdomen,
thorax or head, starting at 0-0.35 s, ``auto`` or ``immediate`` timing, and simulates each with
stepping (4.5 s, long enough for a stand-up step). Per push one line: outcome, balance steps,
stand-up step, and the validity report's worst figures; then the counts. A push that raises, or
a motion that fails :func:`solver.validate.check_motion` (friction, CoP, unilateral contact,
planted-foot drift, qvel/qacc consistency, the soles' twist, the legs' clearance), is marked
``BAD``.

Usage: ``PYTHONPATH=. python experiments/random_pushes.py [--n 300] [--seed 0] [--jobs 2]``.
"""

import argparse
import sys
import traceback
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.balance import BalanceConfig
from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.stepping import StepConfig, simulate_stepping
from solver.validate import ValidityReport, check_motion

BODIES = ("pelvis", "abdomen", "thorax", "head")


def physically_valid(rep: ValidityReport, mu: float) -> bool:
    """Every frame valid: ground reaction unilateral (the soles pushed, never pulled) and within
    friction, CoP in the soles, planted soles held, qvel/qacc consistent, the soles' twist
    within friction, the legs apart."""
    return rep.min_normal_force > 0.0 and rep.ok(mu, cop_tol=1e-4) and rep.min_leg_clearance > 0


def draw(n: int, seed: int) -> list[tuple]:
    """``n`` pushes as ``(heading deg, force N, duration s, body, start s, timing)``."""
    rng = np.random.default_rng(seed)
    return [(float(rng.uniform(0.0, 360.0)), float(rng.uniform(20.0, 450.0)),
             float(rng.uniform(0.05, 0.4)), BODIES[int(rng.integers(4))],
             float(rng.uniform(0.0, 0.35)), ("auto", "immediate")[int(rng.integers(2))])
            for _ in range(n)]  # fmt: skip


def run_one(args: tuple) -> tuple[str, dict]:
    heading, force, dur, body, start, timing = args
    label = f"{heading:6.1f} deg {force:5.1f} N x {dur:.2f} s at {body:<7} from {start:.2f} s {timing:<9}"
    try:
        push = Push.from_heading(force, heading, body=body, start_s=start, duration_s=dur)
        res = simulate_stepping(default_character(), push, SimulationConfig(total_s=4.5),
                                StepConfig(timing=timing))  # fmt: skip
    except Exception:  # any exception is a finding
        return f"{label} BAD raised {traceback.format_exc(limit=1).splitlines()[-1]}", {"bad": 1}
    mu = BalanceConfig().friction
    rep = check_motion(res.motion, mu)
    valid = physically_valid(rep, mu)
    ups = res.summary.get("stand_up_steps", [])
    line = (f"{label} {res.outcome:>8} steps={res.summary.get('steps', 0)}"
            f"{(' closing' if ups[-1].get('closing') else ' stand-up') if ups else ''}"
            f"{' (stand-up dropped)' if res.summary.get('stand_up_note') else ''}"
            f" legs {1000 * rep.min_leg_clearance:.1f} mm{'' if valid else ' BAD ' + str(rep)}")  # fmt: skip
    closing = sum(bool(u.get("closing")) for u in ups)
    return line, {res.outcome: 1, "stand-up": len(ups), "closing": closing,
                  "dropped": int("stand_up_note" in res.summary),
                  "bad": int(not valid), "clearance": rep.min_leg_clearance}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    total: dict[str, float] = {}
    clearance = np.inf
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for line, counts in pool.map(run_one, draw(args.n, args.seed)):
            print(line, flush=True)
            clearance = min(clearance, counts.pop("clearance", np.inf))
            for k, v in counts.items():
                total[k] = total.get(k, 0) + v
    print(f"\n{args.n} pushes: " + ", ".join(
        f"{k} {int(total.get(k, 0))}" for k in ("balanced", "stepped", "fell", "stand-up",
                                                "closing", "dropped", "bad")))  # fmt: skip
    print(f"closest the legs came: {1000 * clearance:.1f} mm")


if __name__ == "__main__":
    main()
