"""Dynamics layer against finite differences and against MuJoCo's inverse dynamics."""

import mujoco
import numpy as np
import pytest

from solver.dynamics import Dynamics, ground_reaction_from_motion
from solver.posture import standing_pose
from solver.push import Push


@pytest.fixture
def state(character):
    rng = np.random.default_rng(1)
    q = standing_pose(character)
    q[7:] += rng.uniform(-0.2, 0.2, character.model.nq - 7)
    v = rng.normal(0.0, 0.5, character.nv)
    return q, v


def _site_pos(character, q, site):
    d = mujoco.MjData(character.model)
    d.qpos[:] = q
    mujoco.mj_kinematics(character.model, d)
    return d.site_xpos[site].copy()


def test_site_jacobian_matches_finite_differences(character, state):
    q, v = state
    dyn = Dynamics(character)
    dyn.update(q, v)
    site = character.feet["l"].site
    J = dyn.site_jacobian(site)[:3]
    eps = 1e-6
    fd = np.zeros_like(J)
    for i in range(character.nv):
        dv = np.zeros(character.nv)
        dv[i] = 1.0
        qp = q.copy()
        mujoco.mj_integratePos(character.model, qp, dv, eps)
        qm = q.copy()
        mujoco.mj_integratePos(character.model, qm, dv, -eps)
        fd[:, i] = (_site_pos(character, qp, site) - _site_pos(character, qm, site)) / (2 * eps)
    np.testing.assert_allclose(J, fd, atol=1e-6)


def test_jacobian_dot_matches_finite_differences(character, state):
    q, v = state
    site = character.feet["r"].site
    dyn = Dynamics(character)
    dyn.update(q, v)
    jdv = dyn.site_jacobian_dot_qvel(site)
    h = 1e-6
    qp = q.copy()
    mujoco.mj_integratePos(character.model, qp, v, h)
    qm = q.copy()
    mujoco.mj_integratePos(character.model, qm, v, -h)
    dyn.update(qp, v)
    Jp = dyn.site_jacobian(site)
    dyn.update(qm, v)
    Jm = dyn.site_jacobian(site)
    np.testing.assert_allclose(jdv, (Jp - Jm) @ v / (2 * h), atol=1e-5)


def _thorax_push_frame(character, state, seed: int, point_body=(0.05, 0.0, 0.1)):
    """A random ``qacc`` at ``state`` with a thorax push: ``(dyn, qfrc_push, qacc, mj_rne's
    ground force, moment about the origin and ZMP)``."""
    q, v = state
    qacc = np.random.default_rng(seed).normal(0.0, 3.0, character.nv)
    push = Push(body="thorax", force_world=(120.0, -40.0, 10.0), point_body=point_body)
    dyn = Dynamics(character)
    dyn.update(q, v)
    qfrc = dyn.push_generalized_force(push, np.asarray(push.force_world))
    ref = ground_reaction_from_motion(
        character, q, v, qacc, np.asarray(push.force_world), dyn.push_point_world(push),
        character.body_id("thorax"),
    )  # fmt: skip
    return (dyn, qfrc, qacc, *ref)


def test_ground_wrench_map_matches_mj_rne(character, state):
    dyn, qfrc, qacc, f_ref, _tau, zmp_ref = _thorax_push_frame(character, state, 2)
    force, zmp = dyn.ground_wrench_map(qfrc).evaluate(qacc)
    np.testing.assert_allclose(force, f_ref, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(zmp, zmp_ref, rtol=1e-9, atol=1e-9)


def test_ground_twist_row_matches_mj_rne(character, state):
    """The sixth ground row, the moment about the world's vertical, is mj_rne's (and so, by the
    momentum test below, the rate of angular momentum)."""
    dyn, qfrc, qacc, _f, tau_ref, _zmp = _thorax_push_frame(character, state, 4, (0.05, 0.1, 0.1))
    row, const = dyn.ground_twist_row(qfrc)
    assert abs(tau_ref[2]) > 1.0  # a twist to get right
    np.testing.assert_allclose(row @ qacc + const, tau_ref[2], rtol=1e-9, atol=1e-8)


def test_ground_wrench_is_the_momentum_rate(character, state):
    """F_ground + f_push + m g = dp/dt and the moment balance about the CoM = dL/dt (finite diff.)."""
    q, v = state
    m = character.model
    rng = np.random.default_rng(3)
    qacc = rng.normal(0.0, 3.0, character.nv)
    push = Push(body="pelvis", force_world=(200.0, 30.0, 0.0))
    f_push = np.asarray(push.force_world)
    dyn = Dynamics(character)
    dyn.update(q, v)
    p_push = dyn.push_point_world(push)
    force, tau0, _ = ground_reaction_from_motion(
        character, q, v, qacc, f_push, p_push, character.body_id("pelvis")
    )
    d = mujoco.MjData(m)

    def momentum(qq, vv):
        d.qpos[:] = qq
        d.qvel[:] = vv
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        mass = m.body_subtreemass[0]
        c = d.subtree_com[0].copy()
        p = mass * d.subtree_linvel[0].copy()
        L_com = d.subtree_angmom[0].copy()
        return c, p, L_com + np.cross(c, p)  # angular momentum about the world origin

    h = 1e-6
    v1 = v + h * qacc
    q1 = q.copy()
    mujoco.mj_integratePos(m, q1, v, h)
    v0 = v - h * qacc
    q0 = q.copy()
    mujoco.mj_integratePos(m, q0, v, -h)
    c, _, _ = momentum(q, v)
    _, p1, L1 = momentum(q1, v1)
    _, p0, L0 = momentum(q0, v0)
    mass = m.body_subtreemass[0]
    g = np.array([0.0, 0.0, -9.81])
    np.testing.assert_allclose((p1 - p0) / (2 * h), force + f_push + mass * g, atol=1e-3)
    torque = tau0 + np.cross(p_push, f_push) + np.cross(c, mass * g)
    np.testing.assert_allclose((L1 - L0) / (2 * h), torque, atol=1e-3)


def test_static_zmp_is_the_com_projection(character):
    q = standing_pose(character)
    dyn = Dynamics(character)
    dyn.update(q, np.zeros(character.nv))
    _, zmp = dyn.ground_wrench_map(np.zeros(character.nv)).evaluate(np.zeros(character.nv))
    np.testing.assert_allclose(zmp[:2], dyn.com_world[:2], atol=1e-9)


def test_com_velocity_matches_mujoco(character, state):
    q, v = state
    dyn = Dynamics(character)
    dyn.update(q, v)
    mujoco.mj_subtreeVel(character.model, dyn.data)
    np.testing.assert_allclose(dyn.com_velocity(), dyn.data.subtree_linvel[0], atol=1e-12)


def test_armature_solve_matches_dense_solve(character, state):
    """The controller's inertia shift (armature) enters only the hinge diagonal, on a private
    copy of the model, and MuJoCo's factor then solves the shifted system."""
    q, v = state
    plain = Dynamics(character)
    plain.update(q, v)
    rng = np.random.default_rng(4)
    diag = np.concatenate([np.zeros(6), rng.uniform(0.1, 2.0, character.nv - 6)])
    dyn = Dynamics(character, armature=diag)
    dyn.update(q, v)
    assert not np.any(character.model.dof_armature), "the character's own model is unchanged"
    np.testing.assert_allclose(dyn.M, plain.M + np.diag(diag), atol=1e-12)
    np.testing.assert_allclose(dyn.bias, plain.bias, atol=1e-12)
    Y = rng.normal(size=(5, character.nv))
    X = np.empty_like(Y)
    dyn.solve_mass(X, Y)
    np.testing.assert_allclose(X, np.linalg.solve(plain.M + np.diag(diag), Y.T).T, atol=1e-10)
    with pytest.raises(ValueError, match="root"):
        Dynamics(character, armature=np.ones(character.nv))
