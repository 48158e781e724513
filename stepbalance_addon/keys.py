"""Write keyframes in bulk through the layered-action API (Blender 4.4+; 5.0 has no
``Action.fcurves``): action -> slot -> layer -> keyframe strip -> channelbag -> F-curves."""

from dataclasses import dataclass
from typing import Any

import bpy
import numpy as np

_LINEAR = 1  # KeyframePoint.interpolation enum index: CONSTANT, LINEAR, BEZIER, ...
_CONSTANT = 0


@dataclass
class Channel:
    """One F-curve: ``data_path[index]`` keyed with ``values`` (N,) at the writer's frames."""

    data_path: str
    index: int
    values: np.ndarray
    group: str = ""
    constant: bool = False


def new_action(name: str, id_obj: Any) -> tuple[Any, Any, Any]:
    """A new action with one slot for ``id_obj``; returns (action, slot, channelbag)."""
    act = bpy.data.actions.new(name)
    slot = act.slots.new(id_type=id_obj.id_type, name=id_obj.name)
    layer = act.layers.new("StepBalance")
    strip = layer.strips.new(type="KEYFRAME")
    return act, slot, strip.channelbag(slot, ensure=True)


def keyed_paths(action: Any) -> set[str]:
    """The data paths keyed in an action made by :func:`new_action` (its one layer, strip and
    slot)."""
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    return {fc.data_path for fc in bag.fcurves}


def write_channels(channelbag: Any, frames: np.ndarray, channels: list[Channel]) -> int:
    """Key every channel at ``frames`` (N,) with ``keyframe_points.add`` + ``foreach_set``.

    Dense baked data is keyed LINEAR (Bezier handles would overshoot between 100 Hz-derived
    samples); ``constant`` channels (visibility) are keyed CONSTANT. Returns the key count.
    """
    n = len(frames)
    co = np.empty((n, 2), dtype=np.float32)
    co[:, 0] = frames
    total = 0
    for ch in channels:
        fc = _new_fcurve(channelbag, ch.data_path, ch.index, ch.group)
        fc.keyframe_points.add(n)
        co[:, 1] = ch.values
        fc.keyframe_points.foreach_set("co", co.ravel())
        interp = np.full(n, _CONSTANT if ch.constant else _LINEAR, dtype=np.int32)
        fc.keyframe_points.foreach_set("interpolation", interp)
        fc.update()
        total += n
    return total


def _new_fcurve(
    channelbag: "bpy.types.ActionChannelbag", data_path: str, index: int, group: str | None
) -> bpy.types.FCurve:
    """An F-curve in ``group``: Blender 5.0 takes ``group_name``; 4.5 needs the group set after."""
    try:
        return channelbag.fcurves.new(data_path, index=index, group_name=group)
    except TypeError:
        fc = channelbag.fcurves.new(data_path, index=index)
        if group:
            grp = channelbag.groups.get(group) or channelbag.groups.new(group)
            fc.group = grp
        return fc
