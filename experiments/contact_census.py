"""Contact census: the issue's per-contact criteria over every push of the strategy map.

For each push of ``strategy_map.py``'s grid (forward, backward, left, right; 50-600 N; 0.1, 0.2
and 0.4 s; ``auto`` timing) that steps, one line per foot contact:

* ``ratio``: alpha_c / theta_c measured on the body at the contact, and its tag: ``ok`` within
  +-0.02 of the configured r; ``reach`` when the planner showed the rule's landing beyond the
  leg at every contact time it may choose (``rule_shortfall_m`` > 0); ``moved`` when the landing
  was narrowed for the ankle's roll or moved off the stance leg; ``MISS`` otherwise (a planned
  rule step whose body did not meet it);
* ``gap``: the lean at contact against the free IPM's (paper Fig. 3 criterion: <= 10 %);
* ``edge``: the share of the swing's frames whose ZMP is on the stance sole's edge (the
  controller's polygon, shrunk by ``BalanceConfig.zmp_margin_m``): there the foot gives no
  more moment, and the CoM leaves its pendulum (the totals compare the lean gaps of the
  contacts with the ZMP on the edge for 90 % of their swing or more with the others, and
  give the correlation of the two);
* ``swing``: lift-off to contact (s; the issue's human swing is about 0.25-0.35 s, counted
  below 0.25 s), and ``cut:`` why the planner landed before ``swing_s`` (the summary's
  ``swing_cut``: a later contact was beyond reach or the ankles' roll; the totals count the
  short swings by it);

and over the stepped pushes' contacts the paper's statistics: the lean gap's mean and standard
deviation (its Fig. 3 table) and those of alpha_c / theta_c for the steps planned to the rule
(its Table 1);

Per stepped push also the ground's twist (its moment about the vertical): the largest part of
it that the planted soles' Coulomb friction could not give (``ValidityReport.max_twist_excess``,
N m, counted as ``twist`` above 1e-3 N m), and the largest single-support twist as an arm
``|tau_n| / F_z`` (m). The QPs bound it (``StepConfig.bound_twist``); ``--set bound_twist=False``
measures the motions without that bound.

Per stepped push: its stand-up step if it takes one (``StepConfig.stand_up_step``: the feet
brought together after a lunge, or ``closing`` a wide side stance; not a balance step, so none
of the criteria above), still (CoM slower than 0.05 m/s 2 s after the last contact, the
stand-up step's included), final height
>= 90 % of standing, CoM over the final support, the motion's physical validity
(:func:`solver.validate.check_motion`), the fastest shoulder or elbow (rad/s; the QPs cap
them while stepping, ``StepConfig.arm_max_speed``), the largest trunk side bend (degrees,
lumbar plus thoracic, whose ranges allow 52), the thorax's and the head's largest tilt
(degrees from the vertical: how far the trunk leans or folds, and the head with it), the
closest the two legs came (mm, ``ValidityReport.min_leg_clearance``) and the closest an arm
came to the trunk, head or legs (mm, ``ValidityReport.min_arm_clearance``; negative: inside,
where a frame's QP kept balance only without the arms' rows). A table of counts
closes the print-out, with the number of pushes that fell before their first contact
(they have no contact line).

Usage: ``PYTHONPATH=. python experiments/contact_census.py [--jobs N] [--step N]
[--directions D ...] [--durations S ...] [--set NAME=VALUE ...]``.
"""

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments.strategy_map import DIRECTIONS, DURATIONS, _value, direction
from solver.balance import BalanceConfig
from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig
from solver.stepping import StepConfig, simulate_stepping
from solver.validate import check_motion, end_state, tilt_from_vertical_deg

RATIO_TOL = 0.02
LEAN_GAP_MAX = 0.10
SETTLE_S = 2.0
TWIST_TOL = 1e-3  # N m
EDGE_TOL = 1e-4  # m: a ZMP this close to the shrunk polygon's edge is on it
EDGE_SWING = 0.9  # the share of a swing on the edge that the totals split the lean gaps at
HUMAN_SWING_S = 0.25  # the human swing, lift-off to contact: about 0.25-0.35 s
SHORT_SWING = f"swing<{HUMAN_SWING_S}s"  # the count of contacts that swing less
CUT_KEY = "short swing cut by "  # + the planner's reason (StepPlan.swing_cut), per short swing


def _tag(c: dict, r: float) -> str:
    ratio = c.get("ratio")
    if ratio is not None and abs(ratio - r) <= RATIO_TOL:
        return "ok"
    if c["rule_shortfall_m"] > 0.0:
        return "reach"
    if not c["ratio_met"]:
        return "moved"
    return "MISS"


def _trunk_side_bend_deg(character, qpos: np.ndarray) -> float:
    """Largest side bend of the trunk (degrees): the lumbar and thoracic joints' lateral
    flexion summed (``lumbar_x + thorax_x``, each +-26 deg), over the motion ``qpos``."""
    m = character.model
    adr = [m.jnt_qposadr[m.joint(n).id] for n in ("lumbar_x", "thorax_x")]
    return float(np.degrees(np.abs(qpos[:, adr].sum(axis=1)).max()))


def run_one(args: tuple) -> tuple[tuple, str, list[str], dict]:
    direction, dur, f, step_kw = args
    character = default_character()
    cfg = StepConfig(**step_kw)
    push = Push.from_heading(float(f), direction, start_s=0.2, duration_s=dur)
    # Long enough for the settle check after a late last contact.
    res = simulate_stepping(character, push, SimulationConfig(total_s=4.5), cfg)
    lines, counts = [], {}
    gaps, rule_ratios = [], []  # every contact's lean gap; alpha/theta of the rule's steps
    edges = []  # every contact's share of swing frames with the ZMP on the sole's edge
    on_edge = BalanceConfig().zmp_margin_m + EDGE_TOL
    for i, c in enumerate(res.summary.get("contacts", [])):
        tag = _tag(c, cfg.alpha_ratio)
        gaps.append(c["lean_gap"])
        if tag in ("ok", "MISS"):
            rule_ratios.append(c["ratio"])
        gap_ok = c["lean_gap"] <= LEAN_GAP_MAX
        counts[tag] = counts.get(tag, 0) + 1
        counts["gap>10%"] = counts.get("gap>10%", 0) + (not gap_ok)
        short = c["swing_s"] < HUMAN_SWING_S - 1e-9
        counts[SHORT_SWING] = counts.get(SHORT_SWING, 0) + short
        cut = c.get("swing_cut", "")
        if short:  # why it lands before swing_s: the first (latest) reason the planner gives
            key = CUT_KEY + (cut.split(", ")[0] if cut else "nothing")
            counts[key] = counts.get(key, 0) + 1
        ratio = c.get("ratio") or float("nan")
        edge = float(np.mean(res.zmp_margin_m[c["lift_frame"] : c["frame"]] <= on_edge))
        edges.append(edge)
        lines.append(
            f"  c{i + 1} t={c['time_s']:.2f}s {c['swing']} ratio {ratio:.3f} {tag:<5} "
            f"gap {100 * c['lean_gap']:5.1f}%{'' if gap_ok else ' >10%'} edge {100 * edge:3.0f}% "
            f"swing {c['swing_s']:.2f}s{f' (cut: {cut})' if cut else ''} "
            f"dip {c['dip_m']:.3f} {c.get('dip_profile', '')} {c['note']}"
        )
    head = f"{direction:>8} {dur:.1f}s {f:5.0f}N {res.outcome:>8} steps={res.summary['steps']}"
    if res.outcome == "stepped":
        # Still and upright after the last contact, a stand-up step's included.
        ups = res.summary.get("stand_up_steps", [])
        last = max(c["frame"] for c in res.summary["contacts"] + ups)
        speed, h, inside = end_state(res.motion, last, SETTLE_S)
        lines += [f"  {'closing' if u.get('closing') else 'stand-up'} step t={u['time_s']:.2f}s "
                  f"{u['swing']} {u['step_length_m']:.2f} m" for u in ups]  # fmt: skip
        counts["stand-up"] = len(ups)
        counts["closing"] = sum(bool(u.get("closing")) for u in ups)
        if res.summary.get("stand_up_note"):  # tried, and the run made again without it
            lines.append(f"  {res.summary['stand_up_note']}")
            counts["stand-up dropped"] = 1
        still = speed < 0.05
        mu = BalanceConfig().friction
        rep = check_motion(res.motion, mu)
        # Valid apart from the twist, which is counted on its own.
        valid = rep.min_normal_force > 0.0 and rep.ok(mu, cop_tol=1e-4, twist_tol=np.inf)
        counts["stepped"] = 1
        counts["not still"] = int(not still)
        counts["low"] = int(h < 0.9)
        counts["outside"] = int(not inside)
        counts["invalid"] = int(not valid)
        counts["twist"] = int(rep.max_twist_excess > TWIST_TOL)
        arms = character.dofs("shoulder", "elbow")
        counts["arm speed"] = float(np.abs(res.motion.qvel[:, arms]).max())
        counts["side bend"] = _trunk_side_bend_deg(character, res.motion.qpos)
        counts["thorax tilt"] = float(tilt_from_vertical_deg(res.motion, "thorax").max())
        counts["head tilt"] = float(tilt_from_vertical_deg(res.motion, "head").max())
        counts["leg gap"] = rep.min_leg_clearance
        counts["arm gap"] = rep.min_arm_clearance
        counts["gaps"], counts["rule ratios"], counts["edges"] = gaps, rule_ratios, edges
        head += (
            f" | speed {speed:.3f} m/s{'' if still else ' MOVING'} h {h:.3f}"
            f"{'' if h >= 0.9 else ' LOW'}{'' if inside else ' OUTSIDE'}"
            f"{'' if valid else ' INVALID ' + str(rep)}"
            f" twist arm {rep.max_torsion_arm:.3f} m, beyond friction"
            f" {rep.max_twist_excess:.1f} N m{' TWIST' if counts['twist'] else ''},"
            f" arms at most {counts['arm speed']:.1f} rad/s,"
            f" trunk side bend at most {counts['side bend']:.0f} deg,"
            f" thorax tilt at most {counts['thorax tilt']:.0f} deg,"
            f" head tilt at most {counts['head tilt']:.0f} deg,"
            f" legs at least {1000 * counts['leg gap']:.0f} mm apart,"
            f" arms at least {1000 * counts['arm gap']:.0f} mm from the body"
        )
    elif res.outcome == "fell":
        head += f" ({res.summary.get('reason')})"
    return (direction, dur, f), head, lines, counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--step", type=float, default=50.0, help="force increment (N)")
    ap.add_argument("--directions", nargs="+", default=list(DIRECTIONS), type=direction,
                    help="words or headings in degrees (0 forward, 90 left)")  # fmt: skip
    ap.add_argument("--durations", nargs="+", type=float, default=list(DURATIONS))
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="StepConfig overrides (numbers or words)")  # fmt: skip
    args = ap.parse_args()
    step_kw = {k: _value(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    tasks = [
        (d, dur, float(f), step_kw)
        for d in args.directions
        for dur in args.durations
        for f in np.arange(50.0, 600.0 + 1e-9, args.step)
    ]
    total: dict[str, int] = {}
    fell_contacts: dict[str, int] = {}
    arm_speed = side_bend = thorax_tilt = head_tilt = 0.0
    leg_gap = np.inf
    arm_gaps: list[float] = []  # each stepped push's closest arm approach
    gaps: list[float] = []  # the stepped pushes' contacts
    rule_ratios: list[float] = []
    edges: list[float] = []
    fell_first = 0  # pushes that fell before any foot contact (no contact line to print)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for _, head, lines, counts in pool.map(run_one, tasks):
            if not lines:
                fell_first += " fell " in head
                continue  # balanced, or fell in its first swing
            print(head, flush=True)
            for line in lines:
                print(line)
            into = total if counts.get("stepped") else fell_contacts
            arm_speed = max(arm_speed, counts.pop("arm speed", 0.0))
            side_bend = max(side_bend, counts.pop("side bend", 0.0))
            thorax_tilt = max(thorax_tilt, counts.pop("thorax tilt", 0.0))
            head_tilt = max(head_tilt, counts.pop("head tilt", 0.0))
            leg_gap = min(leg_gap, counts.pop("leg gap", np.inf))
            if "arm gap" in counts:
                arm_gaps.append(counts.pop("arm gap"))
            gaps += counts.pop("gaps", [])
            rule_ratios += counts.pop("rule ratios", [])
            edges += counts.pop("edges", [])
            for k, v in counts.items():
                into[k] = into.get(k, 0) + v
    n = sum(total.get(k, 0) for k in ("ok", "reach", "moved", "MISS"))
    print(f"\nstepped pushes: {total.get('stepped', 0)}; their contacts: {n}")
    for k in ("ok", "reach", "moved", "MISS", "gap>10%", SHORT_SWING):
        print(f"  {k:<8} {total.get(k, 0):4d}")
    cuts = {k[len(CUT_KEY) :]: v for k, v in total.items() if k.startswith(CUT_KEY)}
    if cuts:  # the "land earlier": a later contact was out of reach or roll
        print("    landing earlier for: " + ", ".join(f"{k} {v}" for k, v in sorted(cuts.items())))
    if gaps:  # the paper's statistics (Fig. 3: lean gap; Table 1: alpha_c / theta_c)
        g = 100 * np.asarray(gaps)
        print(f"  lean gap: mean {g.mean():.1f} %, std {g.std():.1f} %, largest {g.max():.1f} %"
              " (paper Fig. 3: 'generally within 10 %')")  # fmt: skip
        e = np.asarray(edges)
        held = e >= EDGE_SWING
        print(f"  correlation of the lean gap with the share of the swing on the sole's edge:"
              f" {np.corrcoef(g, e)[0, 1]:.2f}")  # fmt: skip
        for name, sel in ((f">= {EDGE_SWING:.0%}", held), (f"< {EDGE_SWING:.0%}", ~held)):
            if sel.any():
                print(f"  lean gap of the {sel.sum()} contacts with the ZMP on the sole's edge"
                      f" for {name} of the swing: mean {g[sel].mean():.1f} %,"
                      f" largest {g[sel].max():.1f} %")  # fmt: skip
    if rule_ratios:
        r = np.asarray(rule_ratios)
        print(f"  alpha/theta of the {len(r)} steps planned to the rule: mean {r.mean():.3f},"
              f" std {r.std():.3f} (paper Table 1, four subjects: 1.20, std 0.256)")  # fmt: skip
    print(f"  pushes with a stand-up step {total.get('stand-up', 0):4d}"
          f" (closing a wide stance: {total.get('closing', 0)};"
          f" tried and dropped: {total.get('stand-up dropped', 0)})")  # fmt: skip
    for k in ("not still", "low", "outside", "invalid", "twist"):
        print(f"  pushes {k:<10} {total.get(k, 0):4d}")
    print(f"  fastest arm joint of a stepped push: {arm_speed:.1f} rad/s")
    print(f"  largest trunk side bend of a stepped push: {side_bend:.0f} deg")
    print(f"  largest thorax tilt (from the vertical) of a stepped push: {thorax_tilt:.0f} deg")
    print(f"  largest head tilt (from the vertical) of a stepped push: {head_tilt:.0f} deg")
    print(
        f"  closest the legs came (left to right geoms) in a stepped push: {1000 * leg_gap:.1f} mm"
    )
    if arm_gaps:  # BalanceConfig.arm_clearance keeps 10 mm where the QPs allow
        inside = sum(g < 0.0 for g in arm_gaps)
        print(f"  closest an arm came to the trunk, head or legs in a stepped push:"
              f" {1000 * min(arm_gaps):.1f} mm; {inside} of {len(arm_gaps)} pushes had one inside")  # fmt: skip
    print(f"pushes that fell before their first contact: {fell_first}")
    m = sum(fell_contacts.get(k, 0) for k in ("ok", "reach", "moved", "MISS"))
    print(f"contacts of pushes that fell: {m}, " + ", ".join(
        f"{k} {fell_contacts.get(k, 0)}" for k in ("ok", "reach", "moved", "MISS", "gap>10%")))  # fmt: skip


if __name__ == "__main__":
    main()
