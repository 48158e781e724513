"""Is the whole-body reaction human-like, and does it earn its keep? The defaults vs the previous ones.

For each parameter set (keyword arguments of :class:`solver.balance.BalanceConfig`) and each
direction (forward, backward, left, right) this finds, by bisection on the force of a 0.1 s
pelvis push (outcome ``balanced`` vs ``needs_step``, 2.5 s simulated), the largest push recovered
without a step by the whole-body controller and by the ankle strategy alone
(``strategy="ankle"``: upper body and hips only follow PD). It prints the peak joint angles (deg,
largest deviation from the first frame) at each whole-body limit and at pushes 1/4, 1/2 and 3/4
of the way between the two limits, where the ankle strategy alone should need a step. Every
simulated motion, bisection runs included, is checked with
:func:`solver.validate.check_motion`. Last, the paper's Fig. 8 (300 N, 0.1 s, forward, start
0.2 s, 3 s) with each set.

What a person does (pushed forward at the pelvis): an ankle strategy for small pushes, a hip
strategy for larger ones — hip flexion, the trunk leaning with a fairly straight spine, the arms
swinging forward — not a spine curled by 50 degrees. Columns: ``hip`` hip flexion (hip_y),
``spine`` lumbar_y + thorax_y, ``lumb``/``thor`` each, ``lean`` the thorax's pitch in the world,
``shld`` shoulder rotation (shoulder_x/y), ``neck`` neck_y, ``ankl`` ankle pitch, ``lat`` lateral
spine bend (lumbar_x + thorax_x), ``abd`` hip ab/adduction (hip_x).

Run: ``PYTHONPATH=. .venv/bin/python experiments/reaction_tuning.py [--sets current,previous]
[--stepping]`` (about 20 s on 2 cores; ``--stepping`` adds the paper's Fig. 7 and Fig. 9 per set,
since stepping builds on the same weights and gains).

Measured (whole body / ankle, N; peak hip, spine, shoulder, neck in deg at the whole-body limit):

    previous  forward 319/309  hip  7 spine 52 shld 23 neck 32 | backward 300/294  5 34 20 25
              sideways 341/103 (lateral spine bend 44) | Fig. 8 balanced, 124 QP frames, 7 mm
    current   forward 322/306  hip 25 spine 13 shld 55 neck 31 | backward 297/291 18 11 58 25
              sideways 331/112 (lateral spine bend 18) | Fig. 8 balanced, 124 QP frames, 2 mm
              (the neck levels the head, ``BalanceConfig.head_righting``; held straight on the
              thorax: forward hip 23 spine 12 shld 47 neck 16, backward 300 N, 87 QP frames)

All motions valid.
"""

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.balance import BalanceConfig
from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig, peak_angles, simulate
from solver.validate import check_motion

#: Parameter sets: keyword arguments of BalanceConfig (missing ones keep their defaults).
#: ``current``: the defaults, which this study chose: a stiff spine in PD (kappa 30: it bends
#: ~10 deg, not ~50) and softer hips (1.5), so the trunk leans by hip flexion; in A the root is
#: cheap (pelvis pitch is what hip flexion with planted legs needs), the arms cheaper (they swing
#: tens of degrees and come back), the neck costly; a gentler capture-point task (com_weight 500,
#: capture_gain 1.5) that starts earlier (8 cm inside the edge). ``previous``: the defaults before.
PARAMETER_SETS: dict[str, dict] = {
    "current": {},
    "previous": {
        "weights": {
            "root": 10.0,
            "lumbar": 3.0,
            "thorax": 3.0,
            "neck": 3.0,
            "shoulder": 0.02,
            "elbow": 0.1,
            "hip": 0.1,
            "knee": 10.0,
            "ankle": 0.3,
        },
        # Merged with solver.posture.DEFAULT_KAPPA (knee, shoulder, elbow 3, ankle 4 unchanged).
        "kappa": {"lumbar": 4.0, "thorax": 4.0, "neck": 3.0, "hip": 3.0},
        "com_weight": 2000.0,
        "capture_gain": 1.0,
        "capture_task_margin_m": 0.03,
    },
}

DIRECTIONS = ("forward", "backward", "left", "right")
STRATEGIES = ("whole_body", "ankle")
MAX_FORCE_N = 800.0
TOLERANCE_N = 4.0
LIMIT_TOTAL_S = 2.5
#: Pushes between the ankle and whole-body limits, as fractions of the interval.
BETWEEN = (0.25, 0.5, 0.75)

_CHARACTER = None


def _character():
    global _CHARACTER
    if _CHARACTER is None:
        _CHARACTER = default_character()
    return _CHARACTER


def _qpos_adr(character, joints):
    m = character.model
    return [int(m.jnt_qposadr[m.joint(j).id]) for j in joints]


def angles(character, motion) -> dict[str, float]:
    """Peak angles (deg) of ``motion``: :func:`peak_angles` plus neck, spine parts, trunk lean."""
    q = motion.qpos
    if len(q) == 0:
        return {}
    pk = peak_angles(character, q)
    out = {
        "hip": pk["hip_flexion"],
        "spine": pk["spine_flexion"],
        "shld": pk["shoulder_rotation"],
        "ankl": pk["ankle_pitch"],
    }

    def peak(joints, summed=False):
        dev = q[:, _qpos_adr(character, joints)] - q[0, _qpos_adr(character, joints)]
        dev = np.abs(dev.sum(axis=1)) if summed else np.abs(dev)
        return float(np.degrees(dev.max()))

    out["lumb"] = peak(["lumbar_y"])
    out["thor"] = peak(["thorax_y"])
    out["neck"] = peak(["neck_y"])
    out["lat"] = peak(["lumbar_x", "thorax_x"], summed=True)
    out["abd"] = peak(["hip_l_x", "hip_r_x"])
    # Thorax pitch in the world: angle between its z axis now and at the first frame.
    k = motion.body_names.index("thorax")
    quat = motion.body_quat[:, k]
    z = np.empty((len(quat), 3))
    w, x, y, zz = quat.T
    z[:, 0] = 2 * (x * zz + w * y)
    z[:, 1] = 2 * (y * zz - w * x)
    z[:, 2] = 1 - 2 * (x * x + y * y)
    out["lean"] = float(np.degrees(np.arccos(np.clip(z @ z[0], -1.0, 1.0)).max()))
    return out


def run(
    params: dict,
    force: float,
    direction: str,
    strategy: str = "whole_body",
    total_s: float = LIMIT_TOTAL_S,
) -> dict:
    """One 0.1 s pelvis push starting at 0.2 s: outcome, summary, peak angles, validity."""
    character = _character()
    balance = BalanceConfig(**{**params, "strategy": strategy})
    cfg = SimulationConfig(total_s=total_s, balance=balance)
    push = Push.from_heading(force, direction, start_s=0.2, duration_s=0.1)
    r = simulate(character, push, cfg)
    return {
        "force": force,
        "outcome": r.outcome,
        "summary": r.summary,
        "angles": angles(character, r.motion),
        "valid": check_motion(r.motion).ok(),
    }


def limit(params: dict, direction: str, strategy: str) -> dict:
    """Largest force (to TOLERANCE_N) recovered without a step; bisection on [0, MAX_FORCE_N]."""
    lo, hi, best, all_valid, runs = 0.0, MAX_FORCE_N, None, True, 0
    while hi - lo > TOLERANCE_N:
        mid = 0.5 * (lo + hi)
        res = run(params, mid, direction, strategy)
        runs += 1
        all_valid &= res["valid"]
        if res["outcome"] == "balanced":
            lo, best = mid, res
        else:
            hi = mid
    return {"limit": lo, "at_limit": best, "all_valid": all_valid, "runs": runs}


def _fmt_angles(a: dict | None) -> str:
    if not a:
        return "-"
    keys = ("hip", "spine", "lumb", "thor", "lean", "shld", "neck", "ankl", "lat", "abd")
    return " ".join(f"{a[k]:5.1f}" for k in keys)


HEADER = "  hip spine  lumb  thor  lean  shld  neck  ankl   lat   abd"


def evaluate(names: list[str], workers: int = 2) -> dict:
    """Limits, between-limit pushes and Fig. 8 for the named parameter sets (printed)."""
    sets = {n: PARAMETER_SETS[n] for n in names}
    jobs = [(n, d, s) for n in sets for d in DIRECTIONS for s in STRATEGIES]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futs = {j: pool.submit(limit, sets[j[0]], j[1], j[2]) for j in jobs}
        fig8 = {n: pool.submit(run, sets[n], 300.0, "forward", "whole_body", 3.0) for n in sets}
        limits = {j: f.result() for j, f in futs.items()}
        mids = {}
        for n in sets:
            for d in DIRECTIONS:
                wb, an = limits[(n, d, "whole_body")]["limit"], limits[(n, d, "ankle")]["limit"]
                for frac in BETWEEN:
                    f = round(an + frac * (wb - an))
                    if an < f < wb:
                        mids[(n, d, f)] = (
                            pool.submit(run, sets[n], f, d, "whole_body"),
                            pool.submit(run, sets[n], f, d, "ankle"),
                        )
        mids = {k: (a.result(), b.result()) for k, (a, b) in mids.items()}
        fig8 = {n: f.result() for n, f in fig8.items()}

    print("Largest 0.1 s pelvis push recovered without a step (N) and peak angles (deg) there")
    print(f"set       direction  whole_body  ankle  margin  valid |{HEADER}")
    for n in sets:
        for d in DIRECTIONS:
            wb, an = limits[(n, d, "whole_body")], limits[(n, d, "ankle")]
            ok = wb["all_valid"] and an["all_valid"]
            at = wb["at_limit"]["angles"] if wb["at_limit"] else None
            print(
                f"{n:9s} {d:9s}  {wb['limit']:10.0f}  {an['limit']:5.0f}  "
                f"{wb['limit'] - an['limit']:6.0f}  {ok!s:5s} | {_fmt_angles(at)}"
            )
    print("\nBetween the limits: whole body should balance, the ankle strategy alone needs a step")
    print(f"set       direction  force  strategy    outcome     valid |{HEADER}")
    for (n, d, f), pair in mids.items():
        for st, r in zip(STRATEGIES, pair, strict=True):
            print(
                f"{n:9s} {d:9s}  {f:5d}  {st:10s}  {r['outcome']:10s}  {r['valid']!s:5s} | "
                f"{_fmt_angles(r['angles'])}"
            )
    print("\nFig. 8: 300 N, 0.1 s, forward, 3 s")
    for n, r in fig8.items():
        s = r["summary"]
        print(
            f"{n:9s} {r['outcome']:10s} qp_frames={s['qp_frames']:3d} "
            f"final_com_offset={s.get('final_com_offset_m')} m valid={r['valid']} | "
            f"{_fmt_angles(r['angles'])}"
        )
    return {"limits": limits, "between": mids, "fig8": fig8}


def stepping_figures(params: dict) -> list[str]:
    """Fig. 7 (300 N x 0.4 s, step when needed) and Fig. 9 (300 N x 0.1 s, step at once) with
    ``params``: stepping builds on the feet-planted controller's weights and gains."""
    from solver.stepping import StepConfig, simulate_stepping

    out = []
    for name, dur, timing in (("Fig. 7", 0.4, "auto"), ("Fig. 9", 0.1, "immediate")):
        push = Push.from_heading(300.0, "forward", start_s=0.2, duration_s=dur)
        cfg = SimulationConfig(total_s=3.0, balance=BalanceConfig(**params))
        r = simulate_stepping(_character(), push, cfg, StepConfig(timing=timing))
        s = r.summary
        lengths = ",".join(f"{x:.2f}" for x in s.get("step_lengths_m", [])) or "-"
        out.append(
            f"{name}: {r.outcome} steps={s['steps']} lengths_m={lengths} {s.get('reason') or ''}"
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", default="current,previous", help="comma-separated set names")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--stepping", action="store_true", help="also run Fig. 7 and Fig. 9 (stepping) per set"
    )
    args = ap.parse_args()
    names = args.sets.split(",")
    evaluate(names, args.workers)
    if args.stepping:
        print("\nStepping with each set (solver.stepping uses the same weights and gains)")
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            results = pool.map(stepping_figures, [PARAMETER_SETS[n] for n in names])
            for n, lines in zip(names, results, strict=True):
                for line in lines:
                    print(f"{n:9s} {line}")


if __name__ == "__main__":
    main()
