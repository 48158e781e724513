"""The NPZ motion file: the public seam between the solver and its users (the Blender add-on).

Format version 1. All arrays are sampled at the control step (``time[1] - time[0]``, 0.01 s).
World frame: Z up, ground z = 0, the character initially facing +X, left toward +Y. SI units.

========================  ===========  =====================================================
key                       shape/dtype  meaning
========================  ===========  =====================================================
``format_version``        () int       1
``time``                  (T,) float   seconds from the start of the simulation
``qpos``                  (T, nq)      MuJoCo joint coordinates (root position m, root
                                       quaternion w x y z, hinge angles rad)
``qvel``                  (T, nv)      joint velocities (root: linear world m/s, angular
                                       body-frame rad/s; hinges rad/s)
``qacc``                  (T, nv)      the acceleration applied at frame k:
                                       ``qvel[k+1] = qvel[k] + dt*qacc[k]`` and
                                       ``qpos[k+1] = integrate(qpos[k], qvel[k+1], dt)``
``model_xml``             () str       the complete MJCF the motion was computed with
``dof_names``             (nv,) str    name of each velocity coordinate
``body_names``            (B,) str     bodies of ``body_pos``/``body_quat`` (world body excluded)
``body_pos``              (T, B, 3)    world position of each body frame (its joint centre)
``body_quat``             (T, B, 4)    world orientation of each body frame, w x y z (identity
                                       in the rest pose: every body frame is world-aligned there)
``push_force``            (T, 3)       external push force (N, world); zero outside the push
``push_point``            (T, 3)       its point of application (m, world)
``phase``                 (T,) str     controller at frame k: ``pd``, ``delay``, ``qp``, ``step``;
                                       ``fall`` for a fall's passive frames (no controller)
``support``               (T, 2) bool  (left, right) foot planted (neither in a ``fall`` frame)
``com``                   (T, 3)       whole-body centre of mass (m)
``zmp``                   (T, 3)       zero-moment point / centre of pressure on the ground (m;
                                       NaN in a ``fall`` frame)
``grf``                   (T, 3)       total ground reaction force (N; in a ``fall`` frame on
                                       any body part, from MuJoCo's contact solver)
``summary_json``          () str       the run summary (the CLI's last stdout line)
========================  ===========  =====================================================

Readers must ignore keys they do not know; writers only ever add keys (backward compatibility).
"""

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1


@dataclass
class Motion:
    """A motion as stored in the NPZ file (see the module docstring for units and frames)."""

    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    model_xml: str
    dof_names: list[str]
    body_names: list[str]
    body_pos: np.ndarray
    body_quat: np.ndarray
    push_force: np.ndarray
    push_point: np.ndarray
    phase: np.ndarray
    support: np.ndarray
    com: np.ndarray
    zmp: np.ndarray
    grf: np.ndarray
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0]) if len(self.time) > 1 else 0.01

    def save(self, path: str | Path) -> None:
        """Write the motion as an uncompressed NPZ file."""
        np.savez(
            path,
            format_version=np.int64(FORMAT_VERSION),
            time=self.time,
            qpos=self.qpos,
            qvel=self.qvel,
            qacc=self.qacc,
            model_xml=np.str_(self.model_xml),
            dof_names=np.array(self.dof_names, dtype=str),
            body_names=np.array(self.body_names, dtype=str),
            body_pos=self.body_pos,
            body_quat=self.body_quat,
            push_force=self.push_force,
            push_point=self.push_point,
            phase=np.asarray(self.phase, dtype=str),
            support=np.asarray(self.support, dtype=bool),
            com=self.com,
            zmp=self.zmp,
            grf=self.grf,
            summary_json=np.str_(json.dumps(self.summary)),
        )


def load_motion(path: str | Path) -> Motion:
    """Read a motion file written by :meth:`Motion.save` (any format version so far)."""
    with np.load(path, allow_pickle=False) as z:
        return Motion(
            time=z["time"],
            qpos=z["qpos"],
            qvel=z["qvel"],
            qacc=z["qacc"],
            model_xml=str(z["model_xml"]),
            dof_names=[str(s) for s in z["dof_names"]],
            body_names=[str(s) for s in z["body_names"]],
            body_pos=z["body_pos"],
            body_quat=z["body_quat"],
            push_force=z["push_force"],
            push_point=z["push_point"],
            phase=z["phase"],
            support=z["support"],
            com=z["com"],
            zmp=z["zmp"],
            grf=z["grf"],
            summary=json.loads(str(z["summary_json"])) if "summary_json" in z else {},
        )
