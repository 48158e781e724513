"""Headless CLI / batch runs, and the pure bone-map detection logic."""

import json

import numpy as np
import pytest
from conftest import add_metarig, bpy, fresh_scene

from stepbalance_addon import bonemap as bm
from stepbalance_addon import cli, frames


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    fresh_scene(fps=30)
    add_metarig()
    path = d / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def test_cli_bake_writes_output(scene_file, capsys):
    out = scene_file.parent / "baked.blend"
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--armature", "metarig",
                            "--force", "150", "--duration", "0.3", "--total", "0.6",
                            "--delay", "0.1", "--output", str(out)])  # fmt: skip
    assert code == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["armature"] == "metarig" and row["output"] == str(out)
    assert "reason" in row and "warning" in row  # None unless it fell / ended undecided
    bpy.ops.wm.open_mainfile(filepath=str(out))
    assert row["action"] in bpy.data.actions
    strips = [s for t in bpy.data.objects["metarig"].animation_data.nla_tracks for s in t.strips]
    assert any(s.action.name == row["action"] for s in strips)


def test_cli_warns_when_the_bake_ends_during_a_step(scene_file, capsys):
    """A total time too short for the step to land, baked as it is (``--no-run-on``): the
    row's warning says so."""
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--armature", "metarig",
                            "--force", "300", "--duration", "0.1", "--step-timing",
                            "immediate", "--delay", "0.2", "--total", "0.35",
                            "--no-run-on"])  # fmt: skip
    assert code == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "during a step" in (row["warning"] or ""), row
    assert row["run_on_s"] is None and row["frames"][1] - row["frames"][0] <= round(0.35 * 30)


def test_a_bake_that_ends_undecided_runs_on(scene_file, capsys):
    """The same bake by default: the solver runs on, 1.5 s at a time, until the step has
    landed and the body is over its feet, and the bake is that long, with no warning."""
    from stepbalance_addon.solver_api import RUN_ON_STEP_S

    code = cli.cli_handler(["bake", "--input", str(scene_file), "--armature", "metarig",
                            "--force", "300", "--duration", "0.1", "--step-timing",
                            "immediate", "--delay", "0.2", "--total", "0.35"])  # fmt: skip
    assert code == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["warning"] is None, row
    assert row["outcome"] == "stepped" and row["steps"] >= 1
    assert row["run_on_s"] == pytest.approx(0.35 + RUN_ON_STEP_S * round(
        (row["run_on_s"] - 0.35) / RUN_ON_STEP_S))  # fmt: skip
    assert row["run_on_s"] > 0.35
    assert row["frames"][1] - row["frames"][0] >= round((row["run_on_s"] - 0.05) * 30)


def test_cli_refuses_bad_force(scene_file, capsys):
    """A value that is no finite number is refused as the command line reads it, in one line
    naming the option (exit status 2, as for bad settings); a negative one by the settings."""
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--force", "nan"])
    assert code == 2
    err = capsys.readouterr().err
    assert "--force must be finite, got 'nan'" in err and "usage:" not in err, err
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--force", "-1"])
    assert code == 2
    assert "force_n must be a finite number" in capsys.readouterr().err


def test_cli_refuses_an_unknown_option_in_one_line(scene_file, capsys):
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--forse", "300"])
    assert code == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments: --forse 300" in err and "usage:" not in err, err


def test_cli_refuses_bad_leg_stiffness(scene_file, capsys):
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--leg-stiffness", "0"])
    assert code == 2
    assert "leg_stiffness must be a finite number >= 1000" in capsys.readouterr().err


def test_cli_refuses_bad_head_righting(scene_file, capsys):
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--head-righting", "2"])
    assert code == 2
    assert "head_righting must be a finite number >= 0 and <= 1" in capsys.readouterr().err


def test_cli_refuses_an_unknown_subject(scene_file, capsys):
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--subject", "5"])
    assert code == 2
    assert "unknown subject '5'" in capsys.readouterr().err


def test_a_batch_entry_takes_a_subject_and_its_own_values_win():
    from stepbalance_addon.settings import BakeSettings

    s = BakeSettings.from_dict({"force_n": 200.0, "subject": "2"})
    assert (s.alpha_ratio, s.leg_stiffness) == (1.07, 17.9e3)
    s = BakeSettings.from_dict({"subject": "subject 1", "leg_stiffness": 30e3})
    assert (s.alpha_ratio, s.leg_stiffness) == (1.29, 30e3)
    with pytest.raises(ValueError, match="unknown subject"):
        BakeSettings.from_dict({"subject": "9"})


def test_batch_toml_reports_progress(scene_file, capsys):
    batch = scene_file.parent / "batch.toml"
    batch.write_text(f"""
[defaults]
input = "{scene_file.name}"
armature = "metarig"
duration_s = 0.3
total_s = 0.5
delay_s = 0.1
[[bake]]
name = "fwd"
force_n = 150.0
output = "out/fwd.blend"
[[bake]]
name = "left"
force_n = 120.0
direction_deg = 90.0
output = "out/left.blend"
[[bake]]
name = "broken"
force_n = 0.0
""")
    assert cli.cli_handler(["batch", str(batch)]) == 1  # one bake failed
    lines = capsys.readouterr().out.strip().splitlines()
    prog = [ln for ln in lines if ln.startswith("[") and "/3]" in ln]
    assert [p.split("]")[0] for p in prog] == ["[1/3", "[2/3", "[3/3"]
    assert "FAILED: force_n" in prog[2]
    rows = json.loads(lines[-1])
    assert (scene_file.parent / "out" / "left.blend").is_file()
    assert rows[1]["name"] == "left" and "error" not in rows[1]


def test_cli_command_registered():
    # register_cli_command returns a handle; the add-on keeps it for unregister
    import stepbalance_addon

    assert stepbalance_addon._cli_handle is not None


def test_presets_detected_from_names():
    fresh_scene()
    obj = add_metarig()
    assert bm.detect_preset([b.name for b in obj.data.bones]) == "RIGIFY_METARIG"
    mix = [f"mixamorig:{n}" for n in ("Hips", "Spine", "Spine1", "Neck", "Head", "HeadTop_End")]
    mix += [f"mixamorig:{s}{n}" for s in ("Left", "Right") for n in
            ("Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase", "Toe_End")]  # fmt: skip
    assert bm.detect_preset(mix) == "MIXAMO"
    assert bm.detect_preset(mix[1:]) is None  # no hips


def test_name_detector_on_unreal_names():
    names = ["root", "pelvis", "spine_01", "spine_02", "spine_03", "neck_01", "head"]
    names += [f"{n}_{s}" for s in "lr" for n in
              ("clavicle", "upperarm", "lowerarm", "hand", "thigh", "calf", "foot", "ball")]  # fmt: skip
    m = bm.detect_by_names(names)
    assert m["bodies"]["pelvis"] == "pelvis"
    assert m["bodies"]["thigh_l"] == "thigh_l" and m["bodies"]["shank_r"] == "calf_r"
    assert m["bodies"]["upper_arm_l"] == "upperarm_l" and m["bodies"]["forearm_r"] == "lowerarm_r"
    assert m["bodies"]["abdomen"] == "spine_01" and m["bodies"]["thorax"] == "spine_02"
    assert m["landmarks"]["toe_l"] == {"ground": "ball_l:tail"}
    assert not bm.missing_bones(m, names)


@pytest.mark.parametrize(
    "family,names,expect",
    [
        ("VRoid/VRM",
         ["Root", "J_Bip_C_Hips", "J_Bip_C_Spine", "J_Bip_C_Chest", "J_Bip_C_UpperChest",
          "J_Bip_C_Neck", "J_Bip_C_Head"]
         + [f"J_Bip_{s}_{n}" for s in "LR" for n in ("UpperLeg", "LowerLeg", "Foot", "ToeBase",
                                                     "Shoulder", "UpperArm", "LowerArm", "Hand")],
         {"pelvis": "J_Bip_C_Hips", "thigh_l": "J_Bip_L_UpperLeg", "shank_r": "J_Bip_R_LowerLeg",
          "abdomen": "J_Bip_C_Spine", "thorax": "J_Bip_C_Chest", "head": "J_Bip_C_Neck",
          "forearm_l": "J_Bip_L_LowerArm"}),
        ("Character Creator",
         ["CC_Base_BoneRoot", "CC_Base_Hip", "CC_Base_Pelvis", "CC_Base_Waist", "CC_Base_Spine01",
          "CC_Base_Spine02", "CC_Base_NeckTwist01", "CC_Base_NeckTwist02", "CC_Base_Head"]
         + [f"CC_Base_{s}_{n}" for s in "LR" for n in ("Thigh", "Calf", "Foot", "ToeBase",
                                                       "Clavicle", "Upperarm", "Forearm", "Hand")],
         {"pelvis": "CC_Base_Hip", "shank_l": "CC_Base_L_Calf", "abdomen": "CC_Base_Spine01",
          "thorax": "CC_Base_Spine02", "head": "CC_Base_NeckTwist01"}),
        ("3ds Max Biped",
         ["Bip01", "Bip01 Pelvis", "Bip01 Spine", "Bip01 Spine1", "Bip01 Neck", "Bip01 Head"]
         + [f"Bip01 {s} {n}" for s in "LR" for n in ("Thigh", "Calf", "Foot", "Toe0", "Clavicle",
                                                     "UpperArm", "Forearm", "Hand")],
         {"pelvis": "Bip01 Pelvis", "thigh_r": "Bip01 R Thigh", "foot_l": "Bip01 L Foot",
          "thorax": "Bip01 Spine1", "upper_arm_l": "Bip01 L UpperArm"}),
    ],
)  # fmt: skip
def test_name_detector_on_other_rig_families(family, names, expect):
    """The naming schemes of other rig families (Genesis has a round trip of its own): every
    role found, on the bone that carries its joint, every landmark's bone present."""
    m = bm.detect_by_names(names)
    assert {b: m["bodies"].get(b) for b in expect} == expect, family
    assert all(f"{b}_{s}" in m["bodies"] for b in ("upper_arm", "forearm", "hand") for s in "lr")
    assert not bm.missing_bones(m, names)
    toe = m["landmarks"]["toe_l"]["ground"]
    assert toe.split(":")[0] in names and toe.split(":")[0] != m["bodies"]["foot_l"]  # the toe bone


def test_name_detector_names_what_is_missing():
    with pytest.raises(bm.BoneMapError, match="foot_l"):
        bm.detect_by_names(["Hips", "LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg", "RightFoot"])


def test_rebind_follows_landmarks():
    m = bm.load_preset("RIGIFY_METARIG")
    m2 = bm.rebind(m, "shank_l", "knee_ctrl.L")
    assert m2["bodies"]["shank_l"] == "knee_ctrl.L"
    assert m2["landmarks"]["knee_l"] == "knee_ctrl.L:head"
    assert m["landmarks"]["knee_l"] == "shin.L:head"  # original untouched


def test_world_to_solver_for_rig_facing_minus_y():
    # Blender convention: faces -Y, left toward +X; 1 unit = 1 m.
    S = frames.world_to_solver(np.array([0.1, 0, 1]), np.array([-0.1, 0, 1]),
                               np.array([0, 0, 1]), 0.0, 1.0)  # fmt: skip
    fwd = S[:3, :3] @ np.array([0.0, -1.0, 0.0])
    assert np.allclose(fwd, [1, 0, 0]) and np.allclose(S @ [0.3, 0.0, 0.0, 1.0], [0, 0.3, 0, 1])


def test_euler_channels_reproduce_rotation():
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec([[0.3, -0.2, 0.5], [0.31, -0.2, 0.52]]).as_matrix()
    for order in ("XYZ", "ZXY", "YZX"):
        _, v = frames.rotation_channels(R, order)
        # Blender's order "ZXY" applies Z first: R = Ry Rx Rz
        parts = {a: Rotation.from_euler(a.lower(), v[:, ["XYZ".index(a)]]) for a in "XYZ"}
        rec = parts[order[2]] * parts[order[1]] * parts[order[0]]
        assert np.allclose(rec.as_matrix(), R, atol=1e-9)


def test_panel_outcome_line_says_when_the_body_stood_up():
    from stepbalance_addon.verdict import outcome_line

    assert outcome_line("stepped", {"steps": 1, "stand_up_steps": []}) == "stepped 1"
    assert outcome_line("stepped", {"steps": 1, "stand_up_steps": [{"frame": 190}]}) == (
        "stepped 1, stood up"
    )
    closing = {"steps": 1, "stand_up_steps": [{"frame": 120, "closing": True}]}
    assert outcome_line("stepped", closing) == "stepped 1, closed the stance"
    assert outcome_line("needs_step", {}) == "needs step"


def test_the_solvers_reason_in_scene_frames_and_the_rigs_bones():
    """The reason names the scene frame for the solver's time and, after each joint, the rig's
    bone it moves; a joint whose body has no bone stays as the solver named it."""
    from stepbalance_addon.verdict import explain, outcome_line, scene_frame

    bones = {"foot_r": "foot.R", "shank_l": "shin.L", "abdomen": "spine.001"}
    reason = ("no physically valid single-support motion (single-support QP at t=0.32 s "
              "infeasible; braking before a range limit: ankle_r_x, knee_l, lumbar_z, neck_y)")  # fmt: skip
    assert explain(reason, bones, start=1, fps=30.0) == (
        "no physically valid single-support motion (single-support QP at frame 11 infeasible; "
        "braking before a range limit: ankle_r_x (foot.R), knee_l (shin.L), "
        "lumbar_z (spine.001), neck_y)"
    )
    tilt = (
        "no physically valid single-support motion (single-support QP at t=0.61 s "
        "infeasible; this frame is solvable without the thorax's tilt bound (10 deg))"
    )
    assert explain(tilt, {**bones, "thorax": "spine.003"}, start=1, fps=30.0) == (
        "no physically valid single-support motion (single-support QP at frame 19 infeasible; "
        "this frame is solvable without the thorax's (spine.003) tilt bound (10 deg, the "
        "panel's Max trunk tilt))"
    )
    assert explain("still not balanced after 4 steps", bones, 1, 30.0) == (
        "still not balanced after 4 steps"
    )
    frame_of = lambda k: scene_frame(k, 1, 0.01, 30.0)  # noqa: E731
    assert outcome_line("fell", {"fell_frame": 32}, frame_of) == "fell at frame 11"
    assert outcome_line("needs_step", {"needs_step_frame": 60}, frame_of) == (
        "needs step at frame 19"
    )
    assert outcome_line("fell", {}, frame_of) == "fell"  # no frame: none invented
    # A run that ended still staggering (the summary's warning) is not read as a recovery.
    ended = {"steps": 8, "warning": "the simulation ended during a step"}
    assert outcome_line("stepped", ended, frame_of) == "stepped 8, undecided"
    assert outcome_line("balanced", {"warning": "capture point outside"}) == "balanced, undecided"


def test_a_fall_is_reported_with_its_frame_and_the_rigs_bones():
    """A push the metarig cannot catch: the panel's outcome line says at which scene frame it
    fell (the frame of the fell marker), the reason names the rig's own bones, and the
    operator reports it as a warning, not an error (the bake up to the fall is kept)."""
    import re

    fresh_scene(fps=30)
    obj = add_metarig()
    sb = bpy.context.scene.stepbalance
    for k, v in {"force_n": 600.0, "duration_s": 0.4, "direction_deg": 90.0, "total_s": 2.0,
                 "start_frame": 1, "step_timing": "auto"}.items():  # fmt: skip
        setattr(sb, k, v)
    assert bpy.ops.stepbalance.bake() == {"FINISHED"}
    marker = bpy.context.scene.timeline_markers["SB metarig: fell"]
    assert sb.result_outcome == f"fell at frame {marker.frame}"
    named = re.findall(r"\(([^()]+)\)", sb.result_reason)  # the innermost brackets: bones
    assert named and all(b in obj.data.bones for b in named), sb.result_reason
    assert "t=" not in sb.result_reason and "frame" in sb.result_reason


@pytest.mark.parametrize("flags, clear", [([], True), (["--no-arm-clearance"], False)])
def test_cli_passes_the_arms_clearance_switch_to_the_bake(scene_file, monkeypatch, capsys, flags,
                                                          clear):  # fmt: skip
    """``--no-arm-clearance`` turns ``BakeSettings.arm_clearance`` off (the bake's effect of it
    is tested in ``test_roundtrip``); by default it is on."""
    seen = []
    monkeypatch.setattr(cli, "run_one", lambda s, output: seen.append(s) or {"ok": True})
    code = cli.cli_handler(["bake", "--input", str(scene_file), "--armature", "metarig",
                            *flags])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    (s,) = seen
    assert s.arm_clearance is clear
