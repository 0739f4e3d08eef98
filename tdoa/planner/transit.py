r"""The far-field transit: fan the swarm out across the bearing until the range is resolved, then plan.

Why. From the Table 1 start (a 400 m square 11 km out) one snapshot says little about the range. The
mean-only information along it comes from the wavefront's curvature across the swarm and grows as the
fourth power of the swarm's angular spread ``Delta theta``: for four UAVs on an arc of radius r (paper noise,
``sigma^2 = beta r^2``, beta = 1e-4) it is about ``2e-5 / r^2`` at the square's 0.02 rad, ``1 / r^2`` at
0.3 rad and ``16 / r^2`` at 0.6 rad, while the noise-level term J2 gives about ``6 / r^2`` whatever the
layout. A swarm that flies to its slots of a uniform angular array on R_l (the trajectory planner's
candidates) keeps ``Delta theta`` small for tens of steps; two UAVs flying some 40° either side of the
bearing open it to about 0.7 rad within 30 steps, and every later snapshot carries several times J2's range
information. The track bound (every snapshot so far, docs/math.md §6.3) falls accordingly; a planner whose
objective is one snapshot's bound at the planned waypoints does not see that the snapshots add up, and its
candidates do not contain the fan.

The rule (``PlannerConfig(transit="fan")``; the suite's method for a static emitter, ``paper_scenario``):
while the prediction's standard deviation along the range exceeds ``transit_rtol`` of the estimate's distance
from the swarm's centroid (or there is no prediction yet), the two UAVs outermost across the estimated bearing
(fixed at the first transit step) fly ``transit_angle`` off the bearing, outwards, the others along it, each
turning at most ``u_max`` per step (eq 52). Then the wrapped planner plans every step from there on. On a step
where the fan's next waypoints would come within ``R_l + orbit_zone`` of the estimate or of a keep-out
hypothesis, beyond ``R_h - v0 T`` of the estimate, or would move two UAVs closer together inside
``c_l + v0 T`` or farther apart beyond ``c_h - 2 orbit_zone``, the planner flies that step instead,
with room to turn (a first fix inside the swarm does that), and the fan resumes where it has room again.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..dynamics import step_uavs, wrap_angle
from ..geometry import variance_along
from .config import PlannerConfig
from .constraints import margins
from .policy import PlanningState, PlanResult, PlanStatus, Policy

__all__ = ["FanTransit"]


class FanTransit:
    """The far-field fan (module docstring) in front of ``planner``; a fresh object per episode (it keeps the
    fanned pair and whether it has handed over)."""

    name = "fan_transit"

    def __init__(self, config: PlannerConfig, planner: Policy):
        if config.transit != "fan":
            raise ValueError(f"config.transit must be 'fan' for FanTransit; got {config.transit!r}")
        self.config = config
        self.planner = planner
        self.handed_over = False
        self._outer: tuple[int, int] | None = None  # (right, left) across the bearing

    def _resolved(self, state: PlanningState, ux: float, uy: float, rho: float) -> bool:
        P = state.P_pred
        if P is None:
            return False
        var = variance_along(np.asarray(P, dtype=float), ux, uy)
        return not math.isfinite(var) or math.sqrt(max(var, 0.0)) < self.config.transit_rtol * rho

    def _fan_headings(self, X: np.ndarray, c: np.ndarray, H: np.ndarray, bearing: float, ux: float, uy: float):
        """The fan's headings from the waypoints ``X (M, 2)`` (centroid ``c``) flown in on headings ``H``; the
        estimated bearing [rad] and its unit vector ``(ux, uy)``."""
        cfg = self.config
        if self._outer is None:
            lateral = -(X[:, 0] - c[0]) * uy + (X[:, 1] - c[1]) * ux  # left of the bearing is positive
            order = np.argsort(lateral, kind="stable")
            self._outer = (int(order[0]), int(order[-1]))
        right, left = self._outer
        target = np.full(X.shape[0], bearing)
        target[right] -= cfg.transit_angle
        target[left] += cfg.transit_angle
        step = cfg.u_max
        return wrap_angle(H + np.clip(wrap_angle(target - H), -step, step))

    def _room(self, X_next: np.ndarray, state: PlanningState) -> bool:
        """Whether the fan's next waypoints leave the planner room to take over (module docstring).

        A pair limit counts only where the fan moves the pair towards it: UAVs that start closer than
        ``c_l + v0 T`` (M = 5 from the Table 1 square, its fifth UAV at the centre) and fly parallel down
        the bearing keep their distance, and the planner has the same room to part them after the fan."""
        cfg = self.config
        zone, step = cfg.orbit_zone, cfg.step_length
        points = np.asarray(state.estimate, dtype=float).reshape(1, 2)
        if state.keep_out is not None:  # every hypothesis is kept out of as the estimate is (R_l, eq 54)
            points = np.vstack([points, np.asarray(state.keep_out, dtype=float).reshape(-1, 2)])
        g = margins(X_next, points, cfg)  # range margins (K + 1, M), one row per point; pair margins (P,)
        if (g["range_low"] < zone).any() or (g["range_high"][0] < step).any():
            return False
        now = margins(np.asarray(state.positions, dtype=float), points, cfg)
        closing = (g["collision"] < step) & (g["collision"] < now["collision"])
        parting = (g["comm"] < 2.0 * zone) & (g["comm"] < now["comm"])
        return not (closing.any() or parting.any())

    def plan(self, state: PlanningState) -> PlanResult:
        """The fan's headings while the transit lasts and leaves room, else the planner's."""
        if not self.handed_over:
            t0 = time.perf_counter()
            X = np.asarray(state.positions, dtype=float)
            c = X.mean(axis=0)
            dx, dy = (np.asarray(state.estimate, dtype=float) - c).tolist()
            rho = math.hypot(dx, dy)
            if rho > 0.0:
                ux, uy = dx / rho, dy / rho
                if self._resolved(state, ux, uy, rho):
                    self.handed_over = True
                else:
                    H = self._fan_headings(X, c, np.asarray(state.headings, dtype=float), math.atan2(dy, dx), ux, uy)
                    if self._room(step_uavs(X, H, self.config.v0, self.config.T), state):
                        return PlanResult(H, PlanStatus.TRANSIT, math.nan, 0, time.perf_counter() - t0)
        return self.planner.plan(state)
