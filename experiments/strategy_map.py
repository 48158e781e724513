"""Strategy map: outcome of pushes by direction, magnitude and duration (issue 3).

Directions forward, backward, left, right; 50-600 N; 0.1, 0.2 and 0.4 s; ``auto`` timing. Prints
one line per push (outcome, steps, step lengths) and writes a PNG grid when ``--png`` is given.
Each push runs 4.5 s (``--total``), as in ``contact_census.py``: long enough for a stagger of
backward steps to end. A run that ends before its outcome is clear (the summary's ``warning``:
during a step, or with the capture point outside the support) is marked ``?``.
``--directions`` also takes headings in degrees (0 forward, 90 left), e.g. ``45 135`` for the
diagonals.

Usage: ``PYTHONPATH=. python experiments/strategy_map.py [--png FILE] [--step N] [--total S]
[--directions D ...] [--durations S ...] [--set NAME=VALUE ...]`` (``--set``: StepConfig overrides).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver.character import default_character
from solver.errors import InvalidInputError
from solver.push import Push, heading_to_unit
from solver.simulate import SimulationConfig
from solver.stepping import StepConfig, simulate_stepping

DIRECTIONS = ("forward", "backward", "left", "right")
DURATIONS = (0.1, 0.2, 0.4)
CODE = {"balanced": 0, "stepped": 1, "fell": 2}


def run(magnitudes, total_s: float, directions=DIRECTIONS, durations=DURATIONS, **step_kw) -> dict:
    ch = default_character()
    out = {}
    for direction in directions:
        for dur in durations:
            for f in magnitudes:
                push = Push.from_heading(float(f), direction, start_s=0.2, duration_s=dur)
                try:
                    res = simulate_stepping(
                        ch, push, SimulationConfig(total_s=total_s), StepConfig(**step_kw)
                    )
                    oc, s = res.outcome, res.summary
                except Exception as err:  # a crash is a result to report, not to hide
                    oc, s = "error", {"steps": 0, "step_lengths_m": [], "reason": repr(err)}
                lengths = ",".join(f"{x:.2f}" for x in s.get("step_lengths_m", []))
                print(
                    f"{direction:>8} {dur:.1f}s {f:5.0f}N {f * dur:6.1f}Ns {oc:>8} "
                    f"steps={s.get('steps', 0)} [{lengths}] {s.get('reason', '')}"
                    f"{' UNDECIDED: ' + s['warning'] if s.get('warning') else ''}",
                    flush=True,
                )
                out[(direction, dur, f)] = (oc, s.get("steps", 0), bool(s.get("warning")))
    return out


def print_grid(results: dict, magnitudes, directions, durations) -> None:
    """One row per direction and duration: B balanced, S<n> stepped n times, F fell, E error;
    ``?`` after a run that ended before its outcome was clear."""
    letter = {"balanced": "B", "stepped": "S", "fell": "F"}
    print("force (N):      " + " ".join(f"{f:>3.0f}" for f in magnitudes))
    for direction in directions:
        for d in durations:
            cells = []
            for f in magnitudes:
                oc, n, undecided = results[(direction, d, f)]
                c = letter.get(oc, "E")
                cells.append(f"{c + (str(n) if c == 'S' else '') + ('?' if undecided else ''):>3}")
            print(f"{direction:>8} {d:.1f}s: " + " ".join(cells))


def plot(results: dict, magnitudes, path: Path, directions=DIRECTIONS, durations=DURATIONS) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    fig, axes = plt.subplots(1, len(directions), figsize=(4 * len(directions), 2.6), sharey=True)
    axes = np.atleast_1d(axes)
    cmap = ListedColormap(["tab:green", "tab:orange", "tab:red", "0.6"])
    for ax, direction in zip(axes, directions, strict=True):
        grid = np.array(
            [[CODE.get(results[(direction, d, f)][0], 3) for f in magnitudes] for d in durations]
        )
        ax.imshow(grid, cmap=cmap, vmin=0, vmax=3, aspect="auto", origin="lower")
        for i, d in enumerate(durations):
            for j, f in enumerate(magnitudes):
                _, n, undecided = results[(direction, d, f)]
                if n or undecided:
                    label = (str(n) if n else "") + ("?" if undecided else "")
                    ax.text(j, i, label, ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(magnitudes)), [str(int(f)) for f in magnitudes], fontsize=6)
        ax.set_yticks(range(len(durations)), [f"{d} s" for d in durations])
        ax.set_title(direction if direction.isalpha() else f"{direction}°")
        ax.set_xlabel("force (N)")
    fig.suptitle(
        "green balanced, orange stepped, red fell (number = steps taken), grey error;"
        " ? undecided at the end of the run",
        y=1.06,
    )
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def direction(text: str) -> str:
    """A ``--directions`` entry: a word (forward, backward, left, right) or a heading in degrees
    (0 forward, 90 left), as :meth:`.Push.from_heading` takes it."""
    try:
        heading_to_unit(text)
    except InvalidInputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def _value(text: str) -> bool | float | str:
    """A ``--set`` value: ``True``/``False`` (any case), a number if it reads as one, else the
    text (e.g. ``timing=auto``)."""
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    try:
        return float(text)
    except ValueError:
        return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--png", type=Path, default=None)
    ap.add_argument("--step", type=float, default=50.0, help="force increment (N)")
    ap.add_argument("--total", type=float, default=4.5, help="simulated time per push (s)")
    ap.add_argument("--directions", nargs="+", default=list(DIRECTIONS), type=direction,
                    help="words or headings in degrees (0 forward, 90 left)")  # fmt: skip
    ap.add_argument("--durations", nargs="+", type=float, default=list(DURATIONS))
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="StepConfig overrides (numbers or words)",
    )
    args = ap.parse_args()
    magnitudes = np.arange(50.0, 600.0 + 1e-9, args.step)
    step_kw = {k: _value(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    results = run(magnitudes, args.total, args.directions, args.durations, **step_kw)
    print_grid(results, magnitudes, args.directions, args.durations)
    if args.png:
        plot(results, magnitudes, args.png, args.directions, args.durations)


if __name__ == "__main__":
    main()
