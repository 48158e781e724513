"""Simulate a pushed character frame by frame and say how it ended.

``simulate`` runs the feet-planted controller (:mod:`.balance`) at dt = 0.01 s and watches the
capture point ``xi = com_xy + v_com_xy / omega`` (``omega = sqrt(g / z_com)``). Balance is not
feasibility: a body falling over its toes is physically valid frame by frame, so failure is decided
by prediction. When the capture point leaves the support polygon the controller may still bring it
back with angular momentum (arms, trunk); if it has not come back within ``capture_horizon_s``,
or no physically valid motion exists any more, feet-planted balance is judged lost *at the frame
the capture point left*: the outcome is ``needs_step`` with that frame, and the motion is cut there
(everything up to it is valid). Otherwise the outcome is ``balanced``.
"""

import time
from dataclasses import dataclass, field, replace
from typing import Any

import mujoco
import numpy as np

from .balance import BalanceConfig, ControlOutput, FeetPlantedController, integrate
from .character import Character
from .errors import InvalidInputError, QPInfeasibleError
from .motion_file import Motion
from .pose import check_qpos
from .posture import place_on_ground, standing_pose
from .push import Push
from .threads import single_threaded_blas


@dataclass
class SimulationConfig:
    """Simulation parameters.

    Attributes:
        total_s: Simulated time (s).
        delay_s: Reaction delay (s), copied into the balance config.
        capture_horizon_s: How long the capture point may stay outside the support before
            feet-planted balance is judged lost (s).
        balance: Feet-planted controller parameters.
    """

    total_s: float = 3.0
    delay_s: float = 0.2
    capture_horizon_s: float = 0.6
    balance: BalanceConfig = field(default_factory=BalanceConfig)

    def __post_init__(self) -> None:
        for name in ("total_s", "delay_s", "capture_horizon_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise InvalidInputError(f"{name} must be a finite number >= 0, got {v}")
        if self.total_s <= 0.0:
            raise InvalidInputError(f"total_s must be > 0, got {self.total_s}")


@dataclass
class SimulationResult:
    """Motion and verdict of one simulation.

    Attributes:
        motion: The motion (see :mod:`.motion_file`).
        outcome: ``"balanced"`` or ``"needs_step"``.
        summary: JSON-ready summary (the CLI prints it).
        step_times_s: Controller wall time of each frame (s).
        zmp_margin_m: Signed distance of each frame's ZMP inside the controller's support
            polygon (m; NaN where a frame has none).
    """

    motion: Motion
    outcome: str
    summary: dict[str, Any]
    step_times_s: np.ndarray
    zmp_margin_m: np.ndarray = field(default_factory=lambda: np.zeros(0))


#: The per-frame series a run records (``record_frame``), the motion file's and the summary's.
FRAME_KEYS = ("qpos", "qvel", "qacc", "phase", "grf", "zmp", "zmp_margin", "cp_margin", "com",
              "push_force", "push_point", "body_pos", "body_quat")  # fmt: skip


def record_frame(
    rec: dict[str, list], q: np.ndarray, v: np.ndarray, out: ControlOutput, data: mujoco.MjData
) -> None:
    """Append one frame to ``rec`` (lists under :data:`FRAME_KEYS`): the state ``(q, v)``, what
    the controller decided (``out``) and the bodies' poses and CoM in ``data`` (kinematics at
    ``q``)."""
    for key, val in (
        ("qpos", q.copy()), ("qvel", v.copy()), ("qacc", out.qacc), ("phase", out.phase),
        ("grf", out.grf), ("zmp", out.zmp), ("zmp_margin", out.zmp_margin),
        ("cp_margin", out.capture_margin), ("com", data.subtree_com[0].copy()),
        ("push_force", out.push_force), ("push_point", out.push_point),
        ("body_pos", data.xpos[1:].copy()), ("body_quat", data.xquat[1:].copy()),
    ):  # fmt: skip
        rec[key].append(val)


@single_threaded_blas
def simulate(
    character: Character,
    push: Push,
    config: SimulationConfig | None = None,
    initial_qpos: np.ndarray | None = None,
    decide_until_s: float | None = None,
) -> SimulationResult:
    """Simulate ``character`` standing in ``initial_qpos`` (default: :func:`standing_pose`),
    pushed by ``push``; the initial pose is also the posture reference.

    ``decide_until_s`` (s, past ``config.total_s``): the verdict is decided over that longer
    time. A run balanced over it is the run of ``total_s`` (the same frames), with no warning:
    its end is decided; a ``needs_step`` run ends at its exit frame, which may then lie past
    ``total_s`` (stepping's prediction, ``StepConfig.predict_s``)."""
    config = config or SimulationConfig()
    character.body_id(push.body)  # unknown body -> InvalidInputError naming it
    m = character.model
    if initial_qpos is None:
        q = standing_pose(character)
    else:
        q = place_on_ground(character, check_qpos(character, initial_qpos))
    bal = replace(config.balance, delay_s=config.delay_s)
    ctrl = FeetPlantedController(character, q, bal)
    ctrl.plant(q)
    dt = ctrl.dt
    n_clip = round(config.total_s / dt) + 1
    n = max(n_clip, round(decide_until_s / dt) + 1) if decide_until_s is not None else n_clip
    v = np.zeros(m.nv)
    rec: dict[str, list] = {k: [] for k in FRAME_KEYS}
    step_times = []
    exit_frame: int | None = None
    failure: str | None = None
    for k in range(n):
        t = k * dt
        t0 = time.perf_counter()
        try:
            out = ctrl.step(q, v, t, push)
        except QPInfeasibleError as err:
            failure = f"no physically valid feet-planted motion at t={t:.2f} s ({err})"
            if exit_frame is None:
                exit_frame = k - 1
            break
        step_times.append(time.perf_counter() - t0)
        record_frame(rec, q, v, out, ctrl.dyn.data)
        if out.capture_margin < 0.0:
            if exit_frame is None:
                exit_frame = k
            elif t - exit_frame * dt > config.capture_horizon_s:
                failure = f"capture point outside the support for {config.capture_horizon_s:.2f} s"
                break
        else:
            exit_frame = None
        q, v = integrate(m, q, v, out.qacc, dt)
    outcome = "balanced" if failure is None else "needs_step"
    recorded = len(rec["qpos"])
    keep = min(recorded, n_clip) if failure is None else min(max(exit_frame, 0) + 1, recorded)
    arr = {k: np.asarray(v_[:keep]) for k, v_ in rec.items()}
    time_s = np.arange(keep) * dt
    motion = Motion(
        time=time_s,
        qpos=arr["qpos"],
        qvel=arr["qvel"],
        qacc=arr["qacc"],
        model_xml=character.xml,
        dof_names=list(character.dof_names),
        body_names=list(character.body_names),
        body_pos=arr["body_pos"],
        body_quat=arr["body_quat"],
        push_force=arr["push_force"],
        push_point=arr["push_point"],
        phase=arr["phase"].astype(str),
        support=np.ones((keep, 2), dtype=bool),
        com=arr["com"],
        zmp=arr["zmp"],
        grf=arr["grf"],
    )
    st = np.asarray(step_times if failure is not None else step_times[:keep])
    summary = _summary(character, motion, push, outcome, failure, exit_frame, arr, st, config)
    if failure is None and recorded > n_clip:  # balanced over the longer time: decided
        summary.pop("warning", None)
    motion.summary = summary
    return SimulationResult(motion, outcome, summary, st, arr["zmp_margin"])


def end_warning(cp_margin_m: np.ndarray, phase: np.ndarray) -> str | None:
    """Why the motion's end does not show how the push ended, or None: the run stopped during a
    step, or with the capture point outside the support (the last frame's ``cp_margin_m`` < 0,
    m) before balance was decided."""
    if len(phase) and phase[-1] == "step":
        return "the simulation ended during a step (a longer total time shows how it ends)"
    if len(cp_margin_m) and cp_margin_m[-1] < 0.0:
        return ("the simulation ended with the capture point outside the support (a longer "
                "total time shows how it ends)")  # fmt: skip
    return None


def _summary(
    character: Character,
    motion: Motion,
    push: Push,
    outcome: str,
    failure: str | None,
    exit_frame: int | None,
    arr: dict[str, np.ndarray],
    st: np.ndarray,
    config: SimulationConfig,
) -> dict[str, Any]:
    phases = list(dict.fromkeys(motion.phase.tolist()))
    peaks = peak_angles(character, motion.qpos)
    s: dict[str, Any] = {
        "outcome": outcome,
        "strategies": phases,
        "min_zmp_margin_m": round(float(np.min(arr["zmp_margin"])), 5) if len(st) else None,
        "steps": 0,
        "qp_frames": int(np.sum(motion.phase == "qp")),
        "delay_frames": int(np.sum(motion.phase == "delay")),
        "duration_s": round(float(motion.time[-1]), 3) if len(motion.time) else 0.0,
        "push": push.summary(),
        "peak_angles_deg": {k: round(v, 2) for k, v in peaks.items()},
        "controller_time_s": round(float(st.sum()), 5),
        "step_time_median_us": round(float(np.median(st) * 1e6), 1) if len(st) else None,
        "step_time_p90_us": round(float(np.percentile(st, 90) * 1e6), 1) if len(st) else None,
        "qp_solver": config.balance.qp_solver,
    }
    if outcome == "needs_step":
        s["needs_step_frame"] = int(exit_frame)
        s["needs_step_time_s"] = round(float(exit_frame * motion.dt), 3)
        s["reason"] = failure
    else:
        com = motion.com
        warning = end_warning(arr["cp_margin"], motion.phase)
        if warning:
            s["warning"] = warning
        s["final_com_offset_m"] = round(float(np.linalg.norm(com[-1, :2] - com[0, :2])), 4)
        s["final_com_speed_mps"] = round(
            float(np.linalg.norm(com[-1] - com[-2]) / motion.dt) if len(com) > 1 else 0.0, 4
        )
    return s


def peak_angles(character: Character, qpos: np.ndarray) -> dict[str, float]:
    """Largest deviation (deg) from the first frame of hip, spine, shoulder and ankle angles."""
    if len(qpos) == 0:
        return {}
    m = character.model
    names = {
        "hip_flexion": ["hip_l_y", "hip_r_y"],
        "spine_flexion": ["lumbar_y", "thorax_y"],
        "shoulder_rotation": ["shoulder_l_y", "shoulder_r_y", "shoulder_l_x", "shoulder_r_x"],
        "ankle_pitch": ["ankle_l_y", "ankle_r_y"],
    }
    out = {}
    for key, joints in names.items():
        adr = [m.jnt_qposadr[m.joint(j).id] for j in joints]
        dev = np.abs(qpos[:, adr] - qpos[0, adr])
        if key == "spine_flexion":  # the two spine joints add up
            dev = np.abs((qpos[:, adr] - qpos[0, adr]).sum(axis=1))
        out[key] = float(np.degrees(dev.max()))
    return out
