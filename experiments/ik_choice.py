"""Which IK for the stepping lower body: the paper's pseudo-inverse (Fig. 6), mink, or neither.

The issue asks for the lower body (the CoM over the stance chain, the swing sole on its B-spline)
by a maintained IK library (mink) or by the paper's pseudo-inverse iteration, whichever is shown
the more robust and fast. This script shows the choice on five stepping pushes.

For each push it runs :func:`solver.stepping.simulate_stepping` and records, per single-support
frame, the lower-body targets for the next frame: the stance sole's anchor, the swing sole on
its path (with the landing correction) held flat, the CoM of the dipped pendulum. Then it runs
the paper's scheme (Sections 4-5) over each swing, from the lift-off state: each frame the IK
puts the lower body on the targets, starting from the pose the IK motion's own velocity leads to
(the damping then keeps the motion smooth), the upper body held. Two IKs, the same tasks and
weights (the single-support QP's; the stance sole, a hard row there, stiff):

* ``pinv``: :class:`solver.ik.LegIK`, the paper's pseudo-inverse iteration, damped
  (Levenberg-Marquardt), with an active set on the joint limits;
* ``mink``: mink 1.3 (differential IK as a QP, DAQP), the joint ranges as its constraints.

Each is iterated to 1e-5 (m or rad), at most 20 iterations a frame. Printed: time per frame
(median, worst), iterations (median/worst), the worst residuals (swing sole, CoM, stance sole;
mm) and joint-range excess (rad). Then, at each frame of the IK's motion (the lower body's
velocities and accelerations as the semi-implicit Euler step reads them), a QP asks whether
any upper-body acceleration (each joint within 250 rad/s^2, the swing leg's bound) keeps the
ground reaction valid over the stance foot (:meth:`FeetPlantedController.physics_rows`: ZMP
inside, unilateral, within friction); printed are the frames where none does (``invalid``;
of them ``pull``, ``zmp`` and ``slip`` by the rows broken, with the median |F_t|/F_z of the
slipping ones) and the peak leg acceleration (rad/s^2).

``ours`` is the stepping controller itself: one QP per frame with the lower-body tasks as
weighted acceleration-level rows under those rows as hard constraints, so every frame is valid;
printed are its task errors at the same frames and its peak leg acceleration.

Usage: ``.venv/bin/python experiments/ik_choice.py`` (about 5 s; mink is a dev dependency).
"""

import itertools
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from solver import stepping
from solver.character import default_character
from solver.dynamics import Dynamics
from solver.ik import IKTask, LegIK
from solver.push import Push
from solver.qp import QPProblem, solve_qp
from solver.simulate import SimulationConfig
from solver.single_support import SingleSupportController
from solver.task_qp import lower_body_dofs, upper_body_dofs
from solver.validate import joint_range_excess

PUSHES = (  # (name, heading, force N, duration s, timing)
    ("Fig. 7", "forward", 300.0, 0.4, "auto"),
    ("Fig. 9", "forward", 300.0, 0.1, "immediate"),
    ("forward 400 N x 0.2 s", "forward", 400.0, 0.2, "auto"),
    ("backward 500 N x 0.1 s", "backward", 500.0, 0.1, "auto"),
    ("left 300 N x 0.2 s", "left", 300.0, 0.2, "auto"),
)
#: Task weights (per row) of the single-support QP; the stance sole, a hard row there, is stiff.
#: No pelvis task: an upright pelvis reached in one frame from its lift-off tilt would make the
#: scheme's first frames a jump (the QP reaches it with a PD).
_SS = SingleSupportController
W_STANCE_POS, W_STANCE_ROT = 300.0, 300.0
W_SWING_POS, W_SWING_ROT = _SS.SWING_W, _SS.SWING_ROT_W
W_COM = _SS.COM_W  # one weight for the three rows (LegIK's tasks have one)
SCHEME_MAX_ACC = stepping.StepConfig().swing_max_joint_acc  # rad/s^2, the swing leg's bound


@dataclass
class Frame:
    """One single-support frame: the state at ``t`` and the lower-body targets for ``t + dt``."""

    t: float
    q: np.ndarray
    v: np.ndarray
    swing_pos: np.ndarray
    flat_rot: np.ndarray
    com: np.ndarray


@dataclass
class Swing:
    """One swing's frames with what stays fixed through it."""

    ctrl: "SingleSupportController"
    stance_site: int
    stance_pos: np.ndarray
    stance_rot: np.ndarray
    swing_site: int
    push: Push
    frames: list[Frame] = field(default_factory=list)


def record_swings(character, push: Push, timing: str) -> tuple[list[Swing], object]:
    """Run the stepping simulation, recording each single-support frame's targets: the swings
    of the motion it returns (a run made again after a stand-up step that went wrong leaves
    the swings of the run before it out of the motion, and out of these)."""
    swings: dict[int, Swing] = {}
    step = SingleSupportController.step

    def recording_step(self, q, v, t, p):
        out = step(self, q, v, t, p)
        sw = swings.get(id(self))
        if sw is None:
            feet = character.feet
            pos0, quat0 = self.base.anchors[self.plan.stance]
            rot0 = np.zeros(9)
            mujoco.mju_quat2Mat(rot0, np.asarray(quat0, float))
            sw = swings[id(self)] = Swing(self, feet[self.plan.stance].site, np.array(pos0),
                                          rot0.reshape(3, 3), self.swing_site, p)  # fmt: skip
        # The swing sole's path (with the landing correction) at the next frame.
        sw.frames.append(Frame(t, q.copy(), v.copy(), self.path(t + self.dt),
                               self.stance_site_rot.copy(),
                               self.plan.targets(t + self.dt)[0].copy()))  # fmt: skip
        return out

    SingleSupportController.step = recording_step
    try:
        res = stepping.simulate_stepping(character, push, SimulationConfig(total_s=3.0),
                                         stepping.StepConfig(timing=timing))  # fmt: skip
    finally:
        SingleSupportController.step = step
    dt = res.motion.dt

    kept: dict[int, Swing] = {}  # by lift-off frame: a run made again replays the same swings
    for sw in swings.values():
        k = round(sw.frames[0].t / dt)
        if k < len(res.motion.qpos) and np.array_equal(res.motion.qpos[k], sw.frames[0].q):
            kept[k] = sw
    return [kept[k] for k in sorted(kept)], res


class PinvIK:
    """:class:`solver.ik.LegIK`: the paper's pseudo-inverse iteration, damped, within the
    joint ranges (an active set on the limits)."""

    name = "pinv"

    def __init__(self, character, sw: Swing):
        self.ik = LegIK(character.model, lower_body_dofs(character), damping=1e-3,
                        limits=True)  # fmt: skip
        self.sw = sw

    def solve(self, q: np.ndarray, f: Frame) -> tuple[np.ndarray, int]:
        sw = self.sw
        tasks = [IKTask("site_pos", sw.stance_pos, W_STANCE_POS, sw.stance_site),
                 IKTask("site_rot", sw.stance_rot, W_STANCE_ROT, sw.stance_site),
                 IKTask("site_pos", f.swing_pos, W_SWING_POS, sw.swing_site),
                 IKTask("site_rot", f.flat_rot, W_SWING_ROT, sw.swing_site),
                 IKTask("com", f.com, W_COM, 0)]  # fmt: skip
        q, _ = self.ik.solve(q, tasks, iterations=MAX_ITERATIONS, tol=TOL)
        return q, self.ik.last_iterations


class MinkIK:
    """mink 1.3: differential IK as a QP (DAQP), joint ranges as constraints, the upper body
    frozen; iterated (unit time step) until its step is below ``TOL``."""

    name = "mink"

    def __init__(self, character, sw: Swing):
        import mink

        self.mink = mink
        m = character.model
        self.cfg = mink.Configuration(m, sw.frames[0].q.copy())
        site = lambda i: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i)  # noqa: E731
        stance = mink.FrameTask(site(sw.stance_site), "site", W_STANCE_POS, W_STANCE_ROT)
        stance.set_target(self._se3(sw.stance_rot, sw.stance_pos))
        self.swing = mink.FrameTask(site(sw.swing_site), "site", W_SWING_POS, W_SWING_ROT)
        self.com = mink.ComTask(W_COM)
        self.tasks = [stance, self.swing, self.com]
        self.frozen = [mink.DofFreezingTask(m, upper_body_dofs(character).tolist())]
        self.limits = [mink.ConfigurationLimit(m)]

    def _se3(self, R: np.ndarray, p: np.ndarray):
        return self.mink.SE3.from_rotation_and_translation(self.mink.SO3.from_matrix(R), p)

    def solve(self, q: np.ndarray, f: Frame) -> tuple[np.ndarray, int]:
        self.swing.set_target(self._se3(f.flat_rot, f.swing_pos))
        self.com.set_target(f.com)
        self.cfg.update(q)
        for it in range(1, MAX_ITERATIONS + 1):  # noqa: B007 (the count is returned)
            vel = self.mink.solve_ik(self.cfg, self.tasks, 1.0, "daqp", damping=1e-3,
                                     limits=self.limits, constraints=self.frozen)  # fmt: skip
            self.cfg.integrate_inplace(vel, 1.0)
            if float(np.abs(vel).max()) < TOL:
                break
        return self.cfg.q.copy(), it


LEGEND = """\
IK per frame: time (us, median and worst), iterations (median/worst), worst residuals (mm: swing
sole, CoM, stance sole), joint-range excess (rad). The scheme on the IK's motion: frames where no
upper-body acceleration keeps the ground reaction valid (invalid; rows broken: pull = unilateral,
zmp = ZMP edges, slip = friction; the QP's least violation spreads over rows), peak leg
acceleration (rad/s^2). ours: the stepping controller's task errors and peak leg acceleration.
"""
MAX_ITERATIONS = 20
TOL = 1e-5  # m (weighted residual, pinv) or rad (step, mink)


@dataclass
class SchemeStats:
    """One solver's figures over a push's swings."""

    times: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    e_swing: float = 0.0  # mm
    e_com: float = 0.0  # mm
    e_stance: float = 0.0  # mm
    range_excess: float = 0.0  # rad
    frames: int = 0
    failed: int = 0  # frames where the IK found no step
    failure: str = ""
    invalid: int = 0
    pulling: int = 0  # invalid frames whose ground would have to pull (F_z below the floor)
    zmp_out: int = 0  # invalid frames with the ZMP outside the stance foot (less the margin)
    slipping: int = 0  # invalid frames beyond friction
    peak_acc: float = 0.0  # rad/s^2, lower-body hinges


def residuals(model, data, sw: Swing, f: Frame, q: np.ndarray) -> tuple[float, float, float]:
    """(swing sole, CoM, stance sole) errors (mm) of pose ``q`` for frame ``f``'s targets."""
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    e_sw = np.linalg.norm(data.site_xpos[sw.swing_site] - f.swing_pos)
    e_com = np.linalg.norm(data.subtree_com[1] - f.com)
    e_st = np.linalg.norm(data.site_xpos[sw.stance_site] - sw.stance_pos)
    return 1e3 * e_sw, 1e3 * e_com, 1e3 * e_st


def paper_scheme(character, sw: Swing, ik, st: SchemeStats) -> None:
    """The paper's scheme over one swing: the IK puts the lower body on each frame's targets
    (the pendulum's CoM, the swing sole's path), starting from the pose the IK motion's own
    velocity leads to (its damping keeps the motion smooth), the upper body held; the lower
    body's velocities and accelerations follow as the semi-implicit Euler step reads them.
    At each frame a QP then asks whether some upper-body acceleration keeps the ground
    reaction valid over the stance foot (the least violation where none does). Adds to ``st``."""
    m, ctrl = character.model, sw.ctrl
    base, poly, dt = ctrl.base, ctrl.polygon, ctrl.dt
    data = mujoco.MjData(m)
    low, up = lower_body_dofs(character), upper_body_dofs(character)
    legs = low[6:]
    dyn = Dynamics(character)
    margin = base.config.zmp_margin_m
    nu = len(up)
    # The IK's motion: poses at the frame times, the lift-off state first.
    f0 = sw.frames[0]
    poses, v = [f0.q.copy()], f0.v.copy()
    v[up] = 0.0  # the upper body held
    for f in sw.frames:
        q_pred = poses[-1].copy()
        mujoco.mj_integratePos(m, q_pred, v, dt)
        t0 = time.perf_counter()
        try:
            q_ik, iters = ik.solve(q_pred, f)
        except Exception as err:  # a solver that finds no step: the swing has no IK motion
            st.failed += 1
            st.failure = f"{type(err).__name__}: {err}"
            return
        st.times.append(time.perf_counter() - t0)
        st.iterations.append(iters)
        a_sw, a_com, a_st = residuals(m, data, sw, f, q_ik)
        st.e_swing, st.e_com = max(st.e_swing, a_sw), max(st.e_com, a_com)
        st.e_stance = max(st.e_stance, a_st)
        st.range_excess = max(st.range_excess, joint_range_excess(m, q_ik))
        mujoco.mj_differentiatePos(m, v, dt, poses[-1], q_ik)
        poses.append(q_ik)
    vels = [f0.v.copy()]
    for a, b in itertools.pairwise(poses):
        dv = np.zeros(m.nv)
        mujoco.mj_differentiatePos(m, dv, dt, a, b)
        vels.append(dv)
    # Frame 0 (the lift-off state's own velocity to the IK's) is left out: a switch, not the
    # scheme.
    for k in range(1, len(poses) - 1):
        q, v = poses[k], vels[k]
        a = np.zeros(m.nv)
        a[low] = (vels[k + 1][low] - v[low]) / dt
        st.peak_acc = max(st.peak_acc, float(np.abs(a[legs]).max()))
        dyn.update(q, v)
        f_push = sw.push.force_at(sw.frames[k].t)
        wmap = dyn.ground_wrench_map(dyn.push_generalized_force(sw.push, f_push))
        G, g = base.physics_rows(wmap, poly, margin)
        g_u = g - G[:, low] @ a[low]
        # The smallest upper-body accelerations (the upper body is held in the IK's motion,
        # at rest on its lift-off pose, so its posture PD asks for none); each ground row has
        # a slack.
        nr = len(g_u)
        H = np.diag(np.concatenate([np.full(nu, 1e-4), np.full(nr, 1.0)]))
        fq = np.zeros(nu + nr)
        A = np.hstack([G[:, up], -np.eye(nr)])
        lo = np.concatenate([np.full(nu, -SCHEME_MAX_ACC), np.zeros(nr), np.full(nr, -1e30)])
        hi = np.concatenate([np.full(nu, SCHEME_MAX_ACC), np.full(nr, 1e30), g_u])
        sol = solve_qp(QPProblem(H, fq, A, lo, hi))
        a[up] = sol.x[:nu] if sol.found else 0.0
        st.frames += 1
        # A row whose slack is left above 1e-3 (N, or N m for the ZMP rows) has no valid
        # upper-body motion; which rows (physics_rows' order): ZMP edges, friction, unilateral.
        slack = sol.x[nu:] if sol.found else np.maximum(G @ a - g, 0.0)
        broken = slack > 1e-3
        if broken.any():
            n_edges = len(poly.offsets)
            st.invalid += 1
            st.pulling += bool(broken[-1])
            st.zmp_out += bool(broken[:n_edges].any())
            st.slipping += bool(broken[n_edges:-1].any())


def ours(character, swings: list[Swing], motion) -> tuple[float, float, float, int]:
    """The stepping controller's own motion at the same frames: (worst swing sole and CoM
    error against the targets (mm), peak lower-body hinge acceleration (rad/s^2), frames)."""
    m = character.model
    data = mujoco.MjData(m)
    legs = lower_body_dofs(character)[6:]
    e_sw, e_com, peak, n = 0.0, 0.0, 0.0, 0
    for sw in swings:
        for f in sw.frames:
            k = round(f.t / sw.ctrl.dt)
            a, b, _ = residuals(m, data, sw, f, motion.qpos[k + 1])
            e_sw, e_com = max(e_sw, a), max(e_com, b)
            peak = max(peak, float(np.abs(motion.qacc[k, legs]).max()))
            n += 1
    return e_sw, e_com, peak, n


def main() -> None:
    character = default_character()
    print(LEGEND)
    head = (f"{'push':<23} {'IK':<5} {'frames':>6} {'us med':>7} {'max':>6} {'it':>5} "
            f"{'swing':>6} {'CoM':>5} {'stance':>6} {'range':>6} | {'invalid':>7} "
            f"{'pull':>4} {'zmp':>4} {'slip':>4} {'peak acc':>8}")  # fmt: skip
    print(head)
    pooled: dict[str, list] = {"pinv": [], "mink": []}
    for name, heading, force, dur, timing in PUSHES:
        push = Push.from_heading(force, heading, start_s=0.2, duration_s=dur)
        swings, res = record_swings(character, push, timing)
        for solver in (PinvIK, MinkIK):
            st = SchemeStats()
            for sw in swings:
                paper_scheme(character, sw, solver(character, sw), st)
            pooled[solver.name] += st.times
            print(f"{name:<23} {solver.name:<5} {st.frames:>6} {np.median(st.times) * 1e6:>7.0f} "
                  f"{max(st.times) * 1e6:>6.0f} {np.median(st.iterations):>2.0f}/"
                  f"{max(st.iterations):<2d} {st.e_swing:>6.1f} {st.e_com:>5.1f} "
                  f"{st.e_stance:>6.2f} {st.range_excess:>6.3f} | {st.invalid:>7d} "
                  f"{st.pulling:>4d} {st.zmp_out:>4d} {st.slipping:>4d} "
                  f"{st.peak_acc:>8.0f}{'  ' + st.failure if st.failed else ''}")  # fmt: skip
        e_sw, e_com, peak, n = ours(character, swings, res.motion)
        print(f"{name:<23} {'ours':<5} {n:>6} {'':>7} {'':>6} {'':>5} {e_sw:>6.1f} {e_com:>5.1f} "
              f"{'':>6} {'':>6} | {0:>7d} {'':>4} {'':>4} {'':>4} {peak:>8.0f}"
              f"   ({res.outcome})")  # fmt: skip
    for solver_name, ts in pooled.items():
        print(f"{solver_name}: median {np.median(ts) * 1e6:.0f} us per frame, "
              f"{len(ts)} frames")  # fmt: skip


if __name__ == "__main__":
    main()
