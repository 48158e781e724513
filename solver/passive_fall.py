"""The body's passive fall after a failed recovery, so a motion that ends ``fell`` goes on to
the ground instead of stopping in mid-air.

From the state where the controllers gave up, MuJoCo integrates the body forward with its own
contact dynamics: every body geom collides with the ground (not with each other; MuJoCo leaves
out parent-child pairs anyway), friction ``mu`` at the soles and elsewhere, and each hinge held
softly toward the pose it fell from by a joint spring and damper, a body that has stopped
balancing but not gone limp. The push goes on acting while it lasts. Nothing here is the
balance controllers' contact model: the frames are phase ``fall``, and
:func:`.validate.check_motion` holds them only to the motion file's integration convention
(``qvel``/``qacc`` consistent with ``qpos``), not to the soles' support polygon.

Stiffness and damping are given per unit of the body's gravity moment ``M g h`` (its mass,
gravity, its standing CoM height): the same ``FallConfig`` folds a 45 kg and a 100 kg body
alike.
"""

from dataclasses import dataclass

import mujoco
import numpy as np

from .arm_clearance import ARM_BODIES, OTHER_BODIES, ArmClearance
from .character import Character
from .errors import FallUnstableError, InvalidInputError
from .push import Push

GROUND = "ground"
LEG_BODIES = ("thigh", "shank", "foot")
ARMATURE = 0.01  # kg m^2 on each hinge: about a hand's inertia about the wrist


@dataclass(frozen=True)
class FallConfig:
    """How the passive fall is simulated.

    Attributes:
        stiffness: Each hinge's spring toward the pose the body fell from, per unit of
            ``M g h`` (1/rad; 0.15 gives a 60 kg body with its CoM at 0.95 m 84 N m/rad): the
            body sinks and folds over about 0.8 s rather than dropping like a rag doll's (0)
            or standing folded on one leg like a statue's (at 0.4 forward 600 N x 0.2 s stood
            0.8 s doubled over its stance leg before it went down).
        damping: Each hinge's damper, per unit of ``M g h`` (s/rad).
        friction: Coulomb coefficient of every contact with the ground.
        substeps: MuJoCo steps per control frame (the frame is 0.01 s; contacts need a finer
            step to stay stable).
    """

    stiffness: float = 0.15
    damping: float = 0.05
    friction: float = 0.8
    substeps: int = 5

    def __post_init__(self) -> None:
        for name in ("stiffness", "damping", "friction"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise InvalidInputError(f"FallConfig.{name} must be a finite number >= 0, got {v}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise InvalidInputError(f"FallConfig.substeps must be an integer >= 1, got "
                                    f"{self.substeps!r}")  # fmt: skip


@dataclass
class FallFrames:
    """The fall's frames, one per control step from the state the controllers gave up in (the
    first frame is that state); each array's first axis is the frame. ``qvel[k]`` and
    ``qacc[k - 1]`` follow the motion file's convention from ``qpos``, ``qvel[0]`` is the
    state's own (``qacc[-1]`` repeats the frame before). ``contact_force``: the ground's total
    force on the body (N, world), from MuJoCo's contact solver."""

    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    com: np.ndarray
    body_pos: np.ndarray
    body_quat: np.ndarray
    push_force: np.ndarray
    push_point: np.ndarray
    contact_force: np.ndarray


def _fall_model(
    character: Character, q_hold: np.ndarray, cfg: FallConfig, dt: float
) -> mujoco.MjModel:
    """A copy of ``character``'s model with ground contacts on and the hinges sprung to
    ``q_hold``."""
    m = mujoco.MjModel.from_xml_string(_with_overlaps_excluded(character, q_hold))
    ground = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, GROUND)
    if ground < 0:
        raise InvalidInputError(f"the character's model has no geom named {GROUND!r}")
    # Collision masks (a pair collides when one's contype meets the other's conaffinity):
    # every body geom meets the ground (bit 2), a left leg's geoms meet the right leg's (bits
    # 4 and 8: falling, the legs must not pass through each other), the arms' geoms meet the
    # trunk's, head's and legs' (bit 16) and the left arm's the right's (bit 32: the pairs the
    # controllers keep clear, :mod:`.arm_clearance`; MuJoCo leaves out an arm and the thorax it
    # hangs from), nothing else meets.
    m.geom_contype[:] = 2
    m.geom_conaffinity[:] = 0
    for side, (own, other) in (("l", (4, 8)), ("r", (8, 4))):
        for part in LEG_BODIES:
            b = character.body_id(f"{part}_{side}")
            geoms = m.geom_bodyid == b
            m.geom_contype[geoms] = 2 | own
            m.geom_conaffinity[geoms] = other
    for name in OTHER_BODIES:
        m.geom_conaffinity[m.geom_bodyid == character.body_id(name)] |= 16
    for side in "lr":
        for part in ARM_BODIES:
            arm = m.geom_bodyid == character.body_id(f"{part}_{side}")
            m.geom_contype[arm] |= 16 | (32 if side == "l" else 0)
            m.geom_conaffinity[arm] |= 32 if side == "r" else 0  # and the left arm the right
    m.geom_contype[ground] = 0
    m.geom_conaffinity[ground] = 2
    # The broad phase filters by body first, with each body's geoms' masks or-ed together.
    for b in range(m.nbody):
        geoms = m.geom_bodyid == b
        m.body_contype[b] = int(np.bitwise_or.reduce(m.geom_contype[geoms])) if geoms.any() else 0
        m.body_conaffinity[b] = (int(np.bitwise_or.reduce(m.geom_conaffinity[geoms]))
                                 if geoms.any() else 0)  # fmt: skip
    m.geom_friction[:, 0] = cfg.friction
    # Stiff contacts: at MuJoCo's default time constant (0.02 s) a falling arm sank 42 mm into
    # the ground on impact. 2.5 substeps is as stiff as the integration stays stable.
    m.geom_solref[:, 0] = 2.5 * dt / cfg.substeps
    m.geom_solimp[:, :3] = (0.95, 0.99, 0.001)
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)  # the balance model has none
    m.opt.timestep = dt / cfg.substeps
    scale = _gravity_moment(m)
    hinge = m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    m.jnt_stiffness[hinge] = cfg.stiffness * scale
    m.qpos_spring[:] = q_hold
    for j in np.flatnonzero(hinge):
        m.dof_damping[m.jnt_dofadr[j]] = cfg.damping * scale
        # The shoulders' and hips' three hinges meet in one point: near gimbal lock the mass
        # matrix loses rank there (a forward 400 N x 0.4 s fall's shoulder went unstable, and
        # MuJoCo reset the state to the rest pose). A rotor inertia keeps it regular.
        m.dof_armature[m.jnt_dofadr[j]] = ARMATURE
    return m


def _with_overlaps_excluded(character: Character, qpos: np.ndarray) -> str:
    """``character``'s model XML with a contact exclusion for each arm pair that overlaps in
    ``qpos`` (a frame whose QP kept balance only without the arms' rows,
    :mod:`.arm_clearance`): a stiff contact from inside would throw the arm out."""
    m = character.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    arms = ArmClearance(character)
    inside = arms.pairs[arms.gaps(d)[:, 0] < 0.0]
    if not len(inside):
        return character.xml
    body = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)]
    excl = "".join(f'<exclude body1="{body[m.geom_bodyid[a]]}" body2="{body[m.geom_bodyid[b]]}"/>'
                   for a, b in inside)  # fmt: skip
    return character.xml.replace("</mujoco>", f"<contact>{excl}</contact></mujoco>")


def _gravity_moment(m: mujoco.MjModel) -> float:
    """``M g h`` (N m): the body's weight times its CoM height in the model's rest pose
    (``qpos0``, standing)."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    g = float(np.linalg.norm(m.opt.gravity))
    return float(m.body_subtreemass[0]) * g * float(d.subtree_com[0][2])


def _point_world(d: mujoco.MjData, body: int, push: Push) -> np.ndarray:
    """World position (m) of ``push``'s point on ``body`` (its kinematics computed)."""
    return d.xpos[body] + d.xmat[body].reshape(3, 3) @ np.asarray(push.point_body)


def simulate_fall(
    character: Character,
    qpos: np.ndarray,
    qvel: np.ndarray,
    t0: float,
    n_frames: int,
    push: Push,
    cfg: FallConfig | None = None,
) -> FallFrames:
    """The passive fall from state ``(qpos, qvel)`` at time ``t0`` (s), ``n_frames`` control
    frames long (the first is that state itself)."""
    cfg = cfg or FallConfig()
    dt = float(character.model.opt.timestep)
    m = _fall_model(character, qpos, cfg, dt)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    push_body = character.body_id(push.body)
    nb = m.nbody - 1
    out = {k: np.zeros((n_frames, *shape)) for k, shape in (
        ("qpos", (m.nq,)), ("qvel", (m.nv,)), ("com", (3,)), ("body_pos", (nb, 3)),
        ("body_quat", (nb, 4)), ("push_force", (3,)), ("push_point", (3,)),
        ("contact_force", (3,)))}  # fmt: skip
    frc = np.zeros(6)
    for k in range(n_frames):
        t = t0 + k * dt
        mujoco.mj_forward(m, d)
        f = push.force_at(t)
        point = _point_world(d, push_body, push)
        out["qpos"][k] = d.qpos
        out["com"][k] = d.subtree_com[0]
        out["body_pos"][k] = d.xpos[1:]
        out["body_quat"][k] = d.xquat[1:]
        out["push_force"][k] = f
        out["push_point"][k] = point
        total = np.zeros(3)
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if b1 != 0 and b2 != 0:  # the legs against each other: internal, not the ground's
                continue
            mujoco.mj_contactForce(m, d, i, frc)
            # frc is in the contact frame (normal first), acting on geom2 from geom1.
            world = c.frame.reshape(3, 3).T @ frc[:3]
            total += world if b2 != 0 else -world
        out["contact_force"][k] = total
        if k == n_frames - 1:
            break
        for _ in range(cfg.substeps):
            d.qfrc_applied[:] = 0.0
            if push.acts_at(d.time + t0):
                # The point, and the CoM terms mj_applyFT's Jacobian needs, at this substep.
                mujoco.mj_kinematics(m, d)
                mujoco.mj_comPos(m, d)
                mujoco.mj_applyFT(m, d, push.force_at(d.time + t0), np.zeros(3),
                                  _point_world(d, push_body, push), push_body,
                                  d.qfrc_applied)  # fmt: skip
            mujoco.mj_step(m, d)
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0:
            raise FallUnstableError(f"the passive fall went unstable at t={t0 + d.time:.2f} s")
    # Velocities and accelerations by the motion file's convention, from the positions.
    qv = np.zeros((n_frames, m.nv))
    qv[0] = qvel
    for k in range(1, n_frames):
        mujoco.mj_differentiatePos(m, qv[k], dt, out["qpos"][k - 1], out["qpos"][k])
    qa = np.zeros((n_frames, m.nv))
    qa[:-1] = np.diff(qv, axis=0) / dt
    if n_frames > 1:
        qa[-1] = qa[-2]
    return FallFrames(qpos=out["qpos"], qvel=qv, qacc=qa, com=out["com"],
                      body_pos=out["body_pos"], body_quat=out["body_quat"],
                      push_force=out["push_force"], push_point=out["push_point"],
                      contact_force=out["contact_force"])  # fmt: skip
