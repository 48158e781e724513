import mujoco
import numpy as np
import pytest

from solver.character import build_character
from solver.errors import InvalidInputError
from solver.pose import local_rotations, qpos_from_pose
from solver.posture import standing_pose
from solver.skeleton import Skeleton, default_skeleton


def test_default_character_mass_height_and_dofs(character):
    m = character.model
    assert character.total_mass == pytest.approx(60.0, rel=1e-9)
    assert character.skeleton.height_m == pytest.approx(1.70)
    groups = character.groups
    assert len(groups["root"]) == 6
    for g in ("lumbar", "thorax", "neck", "shoulder_l", "shoulder_r", "hip_l", "hip_r"):
        assert len(groups[g]) == 3, g
    for g in ("elbow_l", "elbow_r", "knee_l", "knee_r"):
        assert len(groups[g]) == 1, g
    assert len(groups["ankle_l"]) == len(groups["ankle_r"]) == 2
    d = mujoco.MjData(m)
    d.qpos[:] = standing_pose(character)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    # de Leva: standing CoM at about 55-57 % of height, over the feet.
    assert 0.53 < d.subtree_com[0][2] / 1.70 < 0.58
    assert abs(d.subtree_com[0][1]) < 1e-9


def test_builder_scales_with_the_skeleton():
    base = default_skeleton()
    child = Skeleton({k: v * 0.7 for k, v in base.landmarks.items()}, 25.0, base.foot_width_m * 0.7)
    a, b = build_character(base), build_character(child)
    assert b.total_mass == pytest.approx(25.0)
    # Inertia scales with m L^2: compare the thigh's largest principal moment.
    ia = a.model.body_inertia[a.body_id("thigh_l")].max()
    ib = b.model.body_inertia[b.body_id("thigh_l")].max()
    assert ib / ia == pytest.approx((25.0 / 60.0) * 0.7**2, rel=1e-6)


def test_missing_landmark_is_named():
    lm = dict(default_skeleton().landmarks)
    del lm["ankle_l"]
    with pytest.raises(InvalidInputError, match="ankle_l"):
        Skeleton(lm, 60.0, 0.09)


def test_mirrored_skeleton_is_rejected():
    lm = {k: v * np.array([1, -1, 1]) for k, v in default_skeleton().landmarks.items()}
    with pytest.raises(InvalidInputError, match="wrong side"):
        Skeleton(lm, 60.0, 0.09)


def test_pose_round_trip(character):
    rng = np.random.default_rng(0)
    q = standing_pose(character)
    hinges = np.arange(7, character.model.nq)
    q[hinges] += rng.uniform(-0.3, 0.3, len(hinges))
    rots = local_rotations(character, q)
    from scipy.spatial.transform import Rotation

    root = Rotation.from_quat(q[[4, 5, 6, 3]])
    q2 = qpos_from_pose(character, q[:3], root, rots)
    np.testing.assert_allclose(q2, q, atol=1e-9)
