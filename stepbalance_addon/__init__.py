"""StepBalance add-on: panel, operators, keyframe writer and headless CLI.

Pure modules (``bonemap``, ``frames``, ``settings``, ``sole``, ``verdict``) import no bpy; the
rest does and is imported only from :func:`register`, so the solver and the pure helpers stay
testable without Blender.
"""

_cli_handle = None


def register() -> None:
    global _cli_handle
    import bpy

    from . import cli, ui

    ui.register()
    if hasattr(bpy.utils, "register_cli_command"):
        _cli_handle = bpy.utils.register_cli_command("stepbalance", cli.cli_handler)


def unregister() -> None:
    global _cli_handle
    import bpy

    from . import ui

    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    ui.unregister()
