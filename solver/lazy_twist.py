"""A planted support's twist bound handed to a QP lazily (:class:`LazyTwistRows`).

The soles' friction holds only so much moment about the vertical (the twist): the contact wrench
cone of flat soles (:func:`.wrench_cone.twist_rows`) bounds it by rows on the six ground numbers
``y = [F_x, F_y, F_z, P_x, P_y, T_z]`` (N, N m; ``P = p F_z`` the ZMP scaled by the normal force,
``T_z`` the moment about the vertical through the world origin), each an affine function of
``qacc``. A QP takes the few rows that bind; the balance controllers (feet planted, single
support, landing) share this class.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from . import step_kernels
from .character import Character
from .dynamics import Dynamics, GroundWrenchMap
from .support import SupportPolygon, sole_corners_world
from .wrench_cone import shrink_rectangle, twist_rows

if TYPE_CHECKING:
    from .balance import BalanceConfig, FeetPlantedController


class LazyTwistRows:
    """A support's twist rows ``P y <= 0`` (:func:`.wrench_cone.twist_rows`) handed to a QP
    lazily: only the rows active or nearly so at the last solution go in, and a solution that
    breaks one left out is solved again with it (a convex QP's optimum with a row left out
    that the optimum satisfies anyway is the optimum with it). The full set has 68 rows for
    one sole and about 400 for two; a frame needs a few.

    ``P`` rows are on the six ground rows ``y = [F, P_x, P_y, T_z]``: the wrench map's five
    and :meth:`.Dynamics.ground_twist_row`."""

    KEEP_N = 2.0  # a row within this (N, the rows are unit vectors) of binding stays in
    TOL_N = 1e-6  # a row broken by more than this brings a second solve

    def __init__(self, P: np.ndarray, nv: int):
        self.P = np.ascontiguousarray(P)
        self.active = np.zeros(len(P), dtype=bool)
        self._A6, self._b6 = np.zeros((6, nv)), np.zeros(6)
        self._nv = nv
        self._buf = (np.empty((0, nv)), np.empty(0))

    @classmethod
    def of_soles(
        cls,
        character: Character,
        data: mujoco.MjData,
        sides: str,
        balance: BalanceConfig,
        bound: bool = True,
    ) -> LazyTwistRows:
        """The rows of the planted soles ``sides`` (``"l"``, ``"r"`` or ``"lr"``) as they lie in
        ``data``: their support rectangles shrunk by the ZMP margin, with the QPs' friction
        (none when not ``bound``: ``StepConfig.bound_twist`` or ``BalanceConfig.bound_twist``
        off)."""
        P = np.zeros((0, 6))
        if bound:
            corners = [shrink_rectangle(sole_corners_world(character, data, s,
                                                           balance.support_front_fraction)[:, :2],
                                        balance.zmp_margin_m) for s in sides]  # fmt: skip
            P = twist_rows(np.vstack(corners), balance.friction)
        return cls(P, character.nv)

    def ground_rows(
        self,
        base: FeetPlantedController,
        polygon: SupportPolygon,
        wmap: GroundWrenchMap,
        qfrc_push: np.ndarray,
        extra: int = 0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Take the frame's ground rows and write the support's rows ``G a <= g``
        (``physics_rows``) at the head of the buffer, with ``extra`` rows after them for the
        caller; returns the head with the extra rows (the twist rows follow, :meth:`with_rows`)."""
        n = len(base._row_projection(polygon, base.config.zmp_margin_m)[0])
        self.frame(base.dyn, wmap, qfrc_push)
        G, g = self.head(n + extra)
        base.physics_rows(wmap, polygon, base.config.zmp_margin_m, out=(G, g))
        return G, g

    def frame(self, dyn: Dynamics, wmap: GroundWrenchMap | None, qfrc_push: np.ndarray) -> None:
        """Take this frame's six ground rows (nothing to take without rows); ``wmap`` (the
        frame's :meth:`.Dynamics.ground_wrench_map`) is made here when None and needed."""
        A6, b6 = self._A6, self._b6
        if not len(self.P):
            return
        if step_kernels.AVAILABLE:
            step_kernels.twist_frame(dyn.M, dyn.bias, qfrc_push, dyn.root_pos_world,
                                     dyn.root_mat_world, A6, b6)  # fmt: skip
            return
        if wmap is None:
            wmap = dyn.ground_wrench_map(qfrc_push)
        A6[:5], b6[:5] = wmap.A, wmap.b
        A6[5], b6[5] = dyn.ground_twist_row(qfrc_push)

    def head(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The first ``n`` rows of the row buffer, for the caller's own rows (``G a <= g``):
        :meth:`with_rows` puts the active twist rows after them."""
        if self._buf[1].shape[0] != n + len(self.P):
            self._buf = (np.empty((n + len(self.P), self._nv)), np.empty(n + len(self.P)))
        return self._buf[0][:n], self._buf[1][:n]

    def with_rows(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The caller's ``n`` rows (:meth:`head`) followed by the active twist rows (views)."""
        G, g = self._buf
        if step_kernels.AVAILABLE:
            k = step_kernels.twist_rows_into(self.P, self.active, self._A6, self._b6, G, g, n)
        else:
            P = self.P[self.active]
            k = len(P)
            np.matmul(P, self._A6, out=G[n : n + k])
            g[n : n + k] = -(P @ self._b6)
        return G[: n + k], g[: n + k]

    def accept(self, qacc: np.ndarray) -> bool:
        """Whether ``qacc`` keeps every row; if not, the rows it breaks become active. The rows
        within ``KEEP_N`` of binding at ``qacc`` are the next frame's active set."""
        if step_kernels.AVAILABLE:
            return not step_kernels.twist_check(self.P, self._A6, self._b6, qacc, self.active,
                                                self.TOL_N, self.KEEP_N)  # fmt: skip
        return self.accept_wrench(self._A6 @ qacc + self._b6)

    def accept_wrench(self, y: np.ndarray) -> bool:
        """:meth:`accept` for the six ground numbers ``y`` of a motion (without the frame's
        rows: the feet-planted PD check has them already)."""
        value = self.P @ y
        if not len(value) or float(value.max()) <= self.TOL_N:  # the usual case: all kept
            self.active = value > -self.KEEP_N
            return True
        new = (value > self.TOL_N) & ~self.active
        broken = bool(new.any())
        if broken:
            self.active |= value > self.TOL_N
        else:
            self.active = value > -self.KEEP_N
        return not broken
