"""Body sizes: every motion physically valid for characters of other sizes and masses.

The default skeleton scaled by 0.85-1.1 at 45-100 kg; each body pushed forward, left, backward
and right at the pelvis, 300 N x 0.1 s and 150 N x 0.4 s, with stepping (``auto``, 4.5 s, long
enough for a stand-up step). One line per body (the outcome of each push; ``+u`` a stand-up
step, ``+c`` a closing step), then the counts; a motion that fails
:func:`solver.validate.check_motion` or a push that raises is marked ``BAD``.

Usage: ``PYTHONPATH=. python experiments/body_sizes.py [--jobs 2]``.
"""

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments.random_pushes import physically_valid
from solver.balance import BalanceConfig
from solver.character import build_character
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.skeleton import Skeleton, default_skeleton
from solver.stepping import StepConfig, simulate_stepping
from solver.validate import check_motion

SCALES = (0.85, 0.9, 0.95, 1.0, 1.05, 1.1)
MASSES_KG = (45.0, 60.0, 80.0, 100.0)
HEADINGS = ("forward", "left", "backward", "right")
PUSHES = ((300.0, 0.1), (150.0, 0.4))  # (N, s)


def run_body(args: tuple[float, float]) -> tuple[str, dict]:
    scale, mass = args
    base = default_skeleton().scaled(scale)
    character = build_character(Skeleton(base.landmarks, mass, base.foot_width_m, base.sex,
                                         base.name))  # fmt: skip
    mu = BalanceConfig().friction
    cells, counts = [], {}
    for heading in HEADINGS:
        for force, dur in PUSHES:
            push = Push.from_heading(force, heading, start_s=0.2, duration_s=dur)
            try:
                res = simulate_stepping(character, push, SimulationConfig(total_s=4.5),
                                        StepConfig())  # fmt: skip
            except Exception as err:  # any exception is a finding
                cells.append(f"BAD raised {type(err).__name__}")
                counts["bad"] = counts.get("bad", 0) + 1
                continue
            rep = check_motion(res.motion, mu)
            ok = physically_valid(rep, mu)
            tag = {"balanced": "B", "stepped": f"S{res.summary['steps']}", "fell": "F"}.get(
                res.outcome, res.outcome
            )
            ups = res.summary.get("stand_up_steps") or []
            closing = bool(ups) and bool(ups[-1].get("closing"))
            tag += ("+c" if closing else "+u") if ups else ""
            cells.append(tag if ok else f"{tag} BAD {rep}")
            for k in (res.outcome, "stand-up" if ups else None, "closing" if closing else None,
                      None if ok else "bad"):  # fmt: skip
                if k:
                    counts[k] = counts.get(k, 0) + 1
    head = f"scale {scale:.2f} ({character.skeleton.height_m:.2f} m) {mass:5.1f} kg:"
    return f"{head} " + " ".join(f"{c:>5}" for c in cells), counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    bodies = [(s, m) for s in SCALES for m in MASSES_KG]
    print("pushes: " + ", ".join(f"{h} {f:g} N x {d:g} s" for h in HEADINGS for f, d in PUSHES))
    total: dict[str, int] = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for line, counts in pool.map(run_body, bodies):
            print(line, flush=True)
            for k, v in counts.items():
                total[k] = total.get(k, 0) + v
    n = len(bodies) * len(HEADINGS) * len(PUSHES)
    print(f"\n{len(bodies)} bodies, {n} pushes: " + ", ".join(
        f"{k} {total.get(k, 0)}" for k in ("balanced", "stepped", "fell", "stand-up", "closing",
                                           "bad")))  # fmt: skip


if __name__ == "__main__":
    main()
