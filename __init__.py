"""StepBalance Blender extension entry point.

Kept thin on purpose: the repo root is both the extension package and the parent of ``solver/``,
which pytest imports without Blender. All bpy code lives in ``stepbalance_addon`` and is imported
only when Blender calls :func:`register`.
"""


def register() -> None:
    from . import stepbalance_addon

    stepbalance_addon.register()


def unregister() -> None:
    from . import stepbalance_addon

    stepbalance_addon.unregister()
