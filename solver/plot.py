"""Figures of a motion file: CoM and ZMP along the push, and a stick-figure strip.

Drawn like the paper's Figs. 7–9: the strip shows the character every 0.08 s in the vertical plane
of the push direction, from just before the push until the body is still.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import mujoco
import numpy as np

from .motion_file import Motion

PHASE_COLOURS = {
    "pd": "#e8f1e8",
    "delay": "#f6ead2",
    "qp": "#dde7f6",
    "step": "#f3dde8",
    "fall": "#e4e4f4",
}


def _segments(model: mujoco.MjModel) -> list[tuple[int, int]]:
    """(parent, child) body pairs to draw as bones (world body excluded)."""
    return [(int(model.body_parentid[b]), b) for b in range(2, model.nbody)]


def _support_extent(model: mujoco.MjModel, motion: Motion, axis: np.ndarray) -> np.ndarray:
    """(T, 2): min and max of the planted soles' corners along ``axis`` (m)."""
    d = mujoco.MjData(model)
    out = np.full((len(motion.time), 2), np.nan)
    corners = [i for i in range(model.nsite) if "corner" in (model.site(i).name or "")]
    feet = {"l": [], "r": []}
    for i in corners:
        feet[model.site(i).name.split("_")[1]].append(i)
    for k, q in enumerate(motion.qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        pts = [d.site_xpos[feet[s]] for j, s in enumerate("lr") if motion.support[k, j]]
        if pts:
            proj = np.vstack(pts) @ axis
            out[k] = proj.min(), proj.max()
    return out


def push_mask(motion: Motion) -> np.ndarray:
    """(T,) bool: the frames in which the push acts."""
    return np.linalg.norm(motion.push_force, axis=1) > 0


def strip_frames(motion: Motion, every_s: float = 0.08) -> np.ndarray:
    """Frame indices of the stick-figure strip, every ``every_s`` seconds (the paper's 0.08) on a
    grid through the push's first frame: from one figure before the push to 0.3 s after the body
    last moved (CoM faster than 0.05 m/s, or a foot in the air), so a long still end does not
    crowd the action."""
    n = len(motion.time)
    if n == 0:
        return np.zeros(0, dtype=int)
    dt = motion.dt
    step = max(1, round(every_s / dt))
    pushed = np.flatnonzero(push_mask(motion))
    first = int(pushed[0]) - step if len(pushed) else 0
    first = first % step if first < 0 else first  # still on the push's grid
    speed = np.zeros(n)
    speed[1:] = np.linalg.norm(np.diff(motion.com, axis=0), axis=1) / dt
    moving = np.flatnonzero((speed > 0.05) | ~np.asarray(motion.support, bool).all(axis=1))
    last = min(n - 1, int(moving[-1]) + round(0.3 / dt)) if len(moving) else n - 1
    last = max(last, first)
    return np.arange(first, last + 1, step)


def push_axis(motion: Motion, push_direction: np.ndarray | None = None) -> np.ndarray:
    """The unit horizontal axis the figures are seen along: ``push_direction``'s, by default
    the motion's largest push force's (+X where neither has a horizontal part)."""
    if push_direction is None:
        push_direction = motion.push_force[np.argmax(np.linalg.norm(motion.push_force, axis=1))]
    axis = np.array([push_direction[0], push_direction[1], 0.0], float)
    n = np.linalg.norm(axis)
    return axis / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


def plot_motion(
    motion: Motion,
    path: str | Path,
    push_direction: np.ndarray | None = None,
    every_s: float = 0.08,
    title: str | None = None,
) -> None:
    """Write a PNG with the CoM/ZMP plot (top) and the stick-figure strip (bottom, the frames of
    :func:`strip_frames`)."""
    model = mujoco.MjModel.from_xml_string(motion.model_xml)
    axis = push_axis(motion, push_direction)
    t = motion.time
    com = motion.com @ axis
    zmp = motion.zmp @ axis
    support = _support_extent(model, motion, axis)

    frames = strip_frames(motion, every_s)
    # Wide enough for every figure of the strip at a legible size (0.6 in each, as paper_figures).
    fig = plt.figure(figsize=(max(12.0, 0.6 * len(frames)), 7))
    ax = fig.add_axes((0.07, 0.55, 0.9, 0.38))
    k0 = 0
    for k in range(1, len(t) + 1):
        if k == len(t) or motion.phase[k] != motion.phase[k0]:
            ax.axvspan(
                t[k0],
                t[min(k, len(t) - 1)],
                color=PHASE_COLOURS.get(str(motion.phase[k0]), "#eee"),
                lw=0,
            )
            k0 = k
    ax.fill_between(t, support[:, 0], support[:, 1], color="0.8", alpha=0.6, label="support")
    ax.plot(t, com, "k-", label="CoM")
    ax.plot(t, zmp, "r-", lw=1, label="ZMP")
    pushed = push_mask(motion)
    if np.any(pushed):
        ax.axvspan(t[pushed][0], t[pushed][-1] + motion.dt, ymin=0.95, ymax=1.0, color="orange")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("along push (m)")
    handles = ax.get_legend_handles_labels()[0]
    labels = ["support", "CoM", "ZMP"] + [f"phase {p}" for p in PHASE_COLOURS]
    from matplotlib.patches import Patch

    handles += [Patch(color=c) for c in PHASE_COLOURS.values()]
    ax.legend(handles, labels, loc="upper left", fontsize=8, ncol=4)
    ax.set_title(title or _title(motion))

    strip = fig.add_axes((0.03, 0.03, 0.94, 0.42))
    segs = np.array(_segments(model)) - 1  # body_pos rows (the world body has none)
    _draw_strip(strip, motion.body_pos[frames][:, segs], t[frames], axis, pushed[frames])
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_strip(
    strip: plt.Axes,
    segments: np.ndarray,
    times: np.ndarray,
    axis: np.ndarray,
    pushing: np.ndarray,
    gap: float = 0.5,
) -> None:
    """Draw one figure a frame, ``gap`` (m) apart: ``segments`` (F, S, 2, 3) line segments in
    the solver's world (m, Z up) seen along the horizontal ``axis``, each figure shifted so its
    first segment's first point sits at its place; red while ``pushing``, the ground under
    each and its time (s) below."""
    strip.set_aspect("equal")
    strip.axis("off")
    for i, (seg, t, push) in enumerate(zip(segments, times, pushing, strict=True)):
        x, z = seg @ axis, seg[..., 2]
        base = i * gap - x[0, 0]
        colour = "tab:red" if push else "k"
        for (x0, x1), (z0, z1) in zip(x, z, strict=True):
            strip.plot([x0 + base, x1 + base], [z0, z1], "-", color=colour, lw=1)
        strip.plot([i * gap - 0.2, i * gap + 0.2], [0, 0], color="0.6", lw=0.8)
        strip.text(i * gap, -0.12, f"{t:.2f}", ha="center", fontsize=6)


def plot_strip(
    segments: np.ndarray,
    times: np.ndarray,
    path: str | Path,
    axis: np.ndarray,
    pushing: np.ndarray,
    title: str = "",
) -> None:
    """Write a PNG with a stick-figure strip of any segments in the solver's world (m, Z up),
    drawn as :func:`plot_motion` draws the character: ``segments`` (F, S, 2, 3), one figure a
    frame (times ``times``, s; red where ``pushing``), seen along the unit horizontal ``axis``
    (:func:`push_axis`); each figure is placed by its first segment's first point (the demo's
    baked rig, its root bone first)."""
    fig = plt.figure(figsize=(max(12.0, 0.6 * len(times)), 3.5))
    _draw_strip(fig.add_axes((0.03, 0.03, 0.94, 0.84)), segments, times, axis, pushing)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _title(motion: Motion) -> str:
    s = motion.summary
    push = s.get("push", {})
    return (
        f"{np.linalg.norm(push.get('force_n', [0, 0, 0])):.0f} N for {push.get('duration_s', 0):.2f} s"
        f" — outcome: {s.get('outcome', '?')}"
    )
