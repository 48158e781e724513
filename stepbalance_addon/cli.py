"""Headless baking: ``blender -b scene.blend -c stepbalance bake ...`` and batch files.

The same entry point works from plain Python with the ``bpy`` module::

    python -m stepbalance_addon.cli bake --input scene.blend --armature metarig --force 300 ...

Batch files (JSON or TOML) list many bakes run in one process; each line of progress goes to
stdout as ``[i/N] name: outcome ...`` and the last line is a JSON list of every result.
"""

import argparse
import json
import sys
import time
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

import bpy

from . import verdict
from .bake import bake_armature
from .settings import PRESETS, STEP_TIMINGS, BakeSettings
from .solver_api import (
    RUN_ON_MAX_S,
    RUN_ON_STEP_S,
    OneLineParser,
    StepBalanceError,
    add_reaction_arguments,
    finite,
    subject_preset,
)


def _parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="stepbalance", description="Bake push recovery headless.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bake", help="one bake")
    d = BakeSettings()
    b.add_argument("--input", type=Path, help=".blend to open first (default: the loaded file)")
    b.add_argument("--output", type=Path, help=".blend to write (default: save nothing)")
    b.add_argument("--armature", default="", help="armature object name (default: active)")
    b.add_argument("--preset", choices=PRESETS, default=d.preset)
    b.add_argument("--mass", type=finite("mass"), default=d.mass_kg, help="body mass (kg)")
    b.add_argument("--force", type=finite("force"), default=d.force_n, help="push magnitude (N)")
    b.add_argument("--direction", type=finite("direction"), default=d.direction_deg,
                   help="heading (deg): 0 forward, 90 left, 180 backward")  # fmt: skip
    b.add_argument("--direction-empty", default="", help="Empty whose +Z gives the direction")
    b.add_argument("--body", default=d.body, help="solver body pushed")
    b.add_argument(
        "--offset",
        type=finite("offset"),
        nargs=3,
        default=d.offset_m,
        metavar=("FWD", "LEFT", "UP"),
    )
    b.add_argument("--start-frame", type=int, default=None, help="default: scene start")
    b.add_argument(
        "--duration", type=finite("duration"), default=d.duration_s, help="push duration (s)"
    )
    b.add_argument("--delay", type=finite("delay"), default=d.delay_s, help="reaction delay (s)")
    b.add_argument("--step-timing", choices=STEP_TIMINGS, default=d.step_timing)
    add_reaction_arguments(b, "bake", d.head_righting, d.max_trunk_tilt_deg)
    b.add_argument("--total", type=finite("total"), default=d.total_s, help="simulated time (s)")
    b.add_argument("--no-trails", action="store_true")
    b.add_argument("--no-arrow", action="store_true")
    b.add_argument("--no-markers", action="store_true")
    b.add_argument("--no-run-on", action="store_true",
                   help="bake exactly --total seconds, even if the motion ends mid-step or "
                   f"still falling (default: simulate longer, {RUN_ON_STEP_S:g} s at a time up "
                   f"to {RUN_ON_MAX_S:g} s, until the outcome is clear)")  # fmt: skip
    bt = sub.add_parser("batch", help="many bakes from a JSON or TOML file")
    bt.add_argument("file", type=Path)
    return ap


def _open(path: Path | None) -> None:
    if path is not None:
        if not path.is_file():
            raise StepBalanceError(f"input file {str(path)!r} does not exist")
        bpy.ops.wm.open_mainfile(filepath=str(path.resolve()))


def _save(path: Path | None) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(path.resolve()), copy=True)


def run_one(s: BakeSettings, output: Path | None) -> dict[str, Any]:
    """Bake ``s`` in the current file and save to ``output``; a JSON-ready result row."""
    scene = bpy.context.scene
    obj = scene.objects.get(s.armature) if s.armature else bpy.context.view_layer.objects.active
    if s.armature and obj is None:
        raise StepBalanceError(f"no object named {s.armature!r} in scene {scene.name!r}")
    res = bake_armature(scene, obj, s)
    _save(output)
    k = verdict.event_frame(res.outcome, res.summary)
    return {
        "armature": obj.name,
        "outcome": res.outcome,
        "min_zmp_margin_m": res.summary.get("min_zmp_margin_m"),
        "steps": res.summary.get("steps", 0),
        "frames": [res.frame_start, res.frame_end],
        "action": res.action.name,
        "solver_s": round(res.timings["solver"], 4),
        "keys_s": round(res.timings["keys"], 4),
        "output": str(output) if output else None,
        # Why it fell or needs a step (the solver's words, and in scene frames and the rig's
        # bones), and the scene frame it did; whether the simulated time was too short to tell.
        "reason": res.summary.get("reason"),
        "explanation": res.reason,
        "event_frame": None if k is None else res.scene_frame(k),
        "warning": res.summary.get("warning"),
        # The simulated time "run on" took to decide (s), or None: --total was enough.
        "run_on_s": res.summary.get("run_on_s"),
        # Where the soles were measured: "bones", or the mesh skinned to the feet.
        "sole_source": res.sole_source,
    }


def load_batch(path: Path) -> list[dict[str, Any]]:
    """Entries of a batch file: ``{"defaults": {...}, "bake": [{...}, ...]}`` (JSON or TOML).

    Each entry takes every :class:`BakeSettings` field plus ``name``, ``input`` and ``output``
    (paths relative to the batch file).
    """
    text = path.read_text(encoding="utf-8")
    data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    if isinstance(data, list):
        data = {"bake": data}
    bakes = data.get("bake") or data.get("bakes")
    if not bakes:
        raise StepBalanceError(f"{path}: no bakes listed (expected a 'bake' list)")
    out = []
    for i, b in enumerate(bakes):
        e = {**data.get("defaults", {}), **b}
        for k in ("input", "output"):
            if e.get(k):
                e[k] = str((path.parent / e[k]).resolve())
        e.setdefault("name", f"bake{i + 1}")
        out.append(e)
    return out


def run_batch(path: Path) -> int:
    """Run every bake of a batch file; returns the number that failed."""
    entries = load_batch(path)
    rows, failed = [], 0
    known = {f.name for f in fields(BakeSettings)}
    for i, e in enumerate(entries, 1):
        t0 = time.perf_counter()
        name = e["name"]
        try:
            s = BakeSettings.from_dict({k: v for k, v in e.items() if k in known or
                                        k not in ("name", "input", "output")})  # fmt: skip
            _open(Path(e["input"]) if e.get("input") else None)
            if "start_frame" not in e:
                s.start_frame = bpy.context.scene.frame_start
            row = run_one(s, Path(e["output"]) if e.get("output") else None)
            row["name"] = name
            m = row["min_zmp_margin_m"]
            print(f"[{i}/{len(entries)}] {name}: {row['outcome']}, min ZMP margin "
                  f"{'n/a' if m is None else f'{1000 * m:.1f} mm'}, frames {row['frames']}, "
                  f"{time.perf_counter() - t0:.2f} s -> {row['output']}", flush=True)  # fmt: skip
            if row["explanation"]:
                print(f"[{i}/{len(entries)}] {name}: {row['outcome']} at frame "
                      f"{row['event_frame']}: {row['explanation']}", flush=True)  # fmt: skip
            if row["warning"]:
                print(f"[{i}/{len(entries)}] {name}: warning: {row['warning']}", flush=True)
        except (StepBalanceError, ValueError, OSError, RuntimeError) as err:
            failed += 1
            row = {"name": name, "error": str(err)}
            print(f"[{i}/{len(entries)}] {name}: FAILED: {err}", flush=True)
        rows.append(row)
    print(json.dumps(rows), flush=True)
    return failed


def main(argv: list[str]) -> int:
    """CLI entry point; returns the process exit code."""
    try:
        args = _parser().parse_args(argv)
        if args.cmd == "batch":
            return 1 if run_batch(args.file) else 0
        alpha_ratio, leg_stiffness = subject_preset(args.subject).values(
            args.alpha_ratio, args.leg_stiffness
        )
        _open(args.input)
        s = BakeSettings(
            armature=args.armature, preset=args.preset, mass_kg=args.mass, force_n=args.force,
            direction_deg=args.direction, direction_empty=args.direction_empty, body=args.body,
            offset_m=tuple(args.offset),
            start_frame=(bpy.context.scene.frame_start if args.start_frame is None
                         else args.start_frame),
            duration_s=args.duration, delay_s=args.delay, step_timing=args.step_timing,
            alpha_ratio=alpha_ratio, leg_stiffness=leg_stiffness,
            head_righting=args.head_righting, max_trunk_tilt_deg=args.max_trunk_tilt,
            total_s=args.total,
            trails=not args.no_trails, arrow=not args.no_arrow, markers=not args.no_markers,
            stand_up=not args.no_stand_up, passive_fall=not args.no_passive_fall,
            arm_clearance=not args.no_arm_clearance, run_on=not args.no_run_on,
        )  # fmt: skip
        row = run_one(s, args.output)
    except (StepBalanceError, ValueError, OSError) as err:
        print(f"stepbalance: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(row), flush=True)
    return 0


def cli_handler(argv: list[str]) -> int:
    """``bpy.utils.register_cli_command`` handler (``blender -c stepbalance ...``)."""
    return main(list(argv))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
