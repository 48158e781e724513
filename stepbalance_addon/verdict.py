"""A bake's verdict in the animator's terms (pure: no bpy).

The solver speaks of its own frames (100 per second from the push frame), its seconds and its
joints (``ankle_r_x``); an animator reads scene frames and the rig's bones. This module turns
the solver's outcome and reason into the panel's outcome line (``fell at frame 52``) and a
reason that names both (``... at frame 49 ...: ankle_r_x (foot.R)``).
"""

import re
from collections.abc import Callable, Mapping
from typing import Any

from .bonemap import BODY_JOINT

#: Solver joint group -> the body it moves (``ankle_r`` -> ``foot_r``).
JOINT_BODY = {joint: body for body, joint in BODY_JOINT.items() if body != "pelvis"}

# A solver hinge in a reason: a 3-DOF group with its axis, an ankle with its axis, or a
# single-axis knee or elbow.
_HINGE = re.compile(
    r"\b((?:lumbar|thorax|neck|(?:shoulder|hip|ankle)_[lr])_[xyz]|(?:knee|elbow)_[lr])\b"
)
_TIME = re.compile(r"\bt=(\d+(?:\.\d+)?) s\b")
# The stepping QPs' tilt bound in a reason (solver.tilt_bound.TiltBound.blame).
_TILT = re.compile(r"\bthe (\w+)'s tilt bound \((\d+) deg\)")


def frame_at(t_s: float, start: int, fps: float) -> int:
    """Scene frame of solver time ``t_s`` (s; time 0 at scene frame ``start``)."""
    return start + round(t_s * fps)


def scene_frame(k: int, start: int, dt: float, fps: float) -> int:
    """Scene frame of solver frame ``k`` (``dt`` s apart, frame 0 at scene frame ``start``)."""
    return frame_at(k * dt, start, fps)


def event_frame(outcome: str, summary: Mapping[str, Any]) -> int | None:
    """The solver frame where the push fell or needs a step (``outcome``), or None (no such
    event, or the summary lacks its frame)."""
    key = {"fell": "fell_frame", "needs_step": "needs_step_frame"}.get(outcome)
    k = summary.get(key) if key else None
    return None if k is None else int(k)


def outcome_line(
    outcome: str, summary: Mapping[str, Any], frame_of: Callable[[int], int] | None = None
) -> str:
    """``balanced``, ``needs step``, ``fell`` or ``stepped N`` (the balance steps), with
    ``, stood up`` after a stand-up step from a lunge or ``, closed the stance`` after one that
    closed a wide side stance (``closing``); ``fell`` and ``needs step`` get ``at frame N`` when
    ``frame_of`` (solver frame -> scene frame) is given and the summary has the frame; and
    ``, undecided`` when the run ended before its outcome was clear (the summary's
    ``warning``: during a step, or with the capture point outside the support), so a
    ``stepped 8`` that is still staggering is not read as a recovery."""
    undecided = ", undecided" if summary.get("warning") else ""
    if outcome != "stepped":
        line = outcome.replace("_", " ")
        k = event_frame(outcome, summary)
        if frame_of is not None and k is not None:
            line += f" at frame {frame_of(k)}"
        return line + undecided
    ups = summary.get("stand_up_steps") or []
    up = ""
    if ups:
        up = ", closed the stance" if ups[-1].get("closing") else ", stood up"
    return f"stepped {summary.get('steps') or 0}{up}{undecided}"


def explain(reason: str, bones: Mapping[str, str], start: int, fps: float) -> str:
    """``reason`` (the solver's) with its times as scene frames (``t=0.60 s`` -> ``frame 19``
    from scene frame ``start`` at ``fps``) and each joint followed by the rig's bone that it
    moves (``ankle_r_x`` -> ``ankle_r_x (foot.R)``; ``bones``: solver body -> bone name), and
    the thorax's tilt bound with its bone and the panel setting that sets it."""

    def frame(m: re.Match) -> str:
        return f"frame {frame_at(float(m.group(1)), start, fps)}"

    def bone(m: re.Match) -> str:
        name = m.group(1)
        group = name[:-2] if name[-2] == "_" and name[-1] in "xyz" else name
        b = bones.get(JOINT_BODY.get(group, ""))
        return f"{name} ({b})" if b else name

    def tilt(m: re.Match) -> str:
        b = bones.get(m.group(1))
        body = f"{m.group(1)}'s ({b})" if b else f"{m.group(1)}'s"
        return f"the {body} tilt bound ({m.group(2)} deg, the panel's Max trunk tilt)"

    return _TILT.sub(tilt, _HINGE.sub(bone, _TIME.sub(frame, reason)))
