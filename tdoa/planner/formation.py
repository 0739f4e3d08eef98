r"""The formation-time bound: the fewest steps after which the swarm can stand as a UAA on R_l.

The best feasible layout is a uniform angular array (UAA) on the circle R_l about the emitter
(Theorem 3 with the distance rule): M UAVs at equal angular spacing, any rotation. No policy can
stand as that UAA before every UAV can stand on its slot at the same step, so the first such step
is a lower bound on when any policy can form it. For M = 3, 4, 5 the UAA is the only equal-range
layout with the bound, so this also bounds when the limit can be reached; from M = 6 other layouts tie
(two interleaved equilateral triangles for M = 6), which a swarm may reach sooner. With Table 1's
R_l = r0 the layout exactly on R_l has no variance term (J2 = 0 for r <= r0); just outside r0 it has,
and the infimum over r > R_l is about 0.01% below the bound on R_l (99.990 against 100 m² for M = 4,
sigma0 = 10 m), immaterial next to the margins the report's rows use.

Per UAV, a lower bound on the steps to stand exactly on a point ``q``: the flown polygon (steps of
length ``L = v0 T``, heading change ``<= u_max`` at each waypoint), preceded by the step flown into
the current waypoint ``p`` with heading ``psi``, is shortened by replacing every corner with a
circular arc of radius ``r = L / (2 tan(u_max / 2))`` (its tangent points lie ``<= L/2`` from the
corner, so arcs of neighbouring corners never overlap). That gives a curve from
``p - L e(psi)``, starting with heading ``psi``, to ``q``, with curvature ``<= 1/r`` and length
``<= (n + 1) L``. Hence ``n >= l(q) / L - 1``, with ``l`` the length of the shortest such curve:
a turn at radius r then a straight line (Dubins' CS path to a point with free final heading)
when ``q`` lies outside both turning circles, and (a weaker bound) the straight distance when
it lies inside one. The swarm's bound is the smallest, over the circle's rotation and the
assignment of UAVs to slots, of the largest per-UAV bound (a bottleneck assignment).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment, minimize_scalar

from .._validate import as_integer
from .config import PlannerConfig, Platform

__all__ = ["FormationBound", "steps_to_point", "formation_time"]

#: Rotations of the UAA sampled per slot spacing 2 pi / M (the best is then refined between its neighbours).
ROTATIONS = 720
#: Tolerance [steps] of the final ceiling (the refined rotation is exact to ~1e-10 rad).
STEP_TOL = 1e-6


@dataclass(frozen=True)
class FormationBound:
    """The earliest step at which a UAA on R_l is reachable by every UAV at once.

    Attributes
    ----------
    steps : int
        Lower bound N on the steps: the waypoints x(k0 + N) are the first that can form the UAA.
    seconds : float
        ``N T`` [s].
    rotation : float
        Bearing [rad] of slot 0 seen from the emitter at the bound (slot j at ``rotation + 2 pi j / M``).
    assignment : ndarray (M,) of int
        Slot of each UAV at the bound.
    uav_steps : ndarray (M,)
        Each UAV's (fractional) lower bound on the steps to its slot; ``steps`` is the ceiling of the largest.
    """

    steps: int
    seconds: float
    rotation: float
    assignment: np.ndarray
    uav_steps: np.ndarray


def _shortest_length(start: np.ndarray, heading: np.ndarray, target: np.ndarray, r: float) -> np.ndarray:
    """Lower bound [m] on the length of a curve with curvature <= 1/r from ``start (..., 2)`` with heading
    ``heading (...)`` to ``target (..., 2)``: the shorter CS path (turn left or right, then straight) when the
    target lies outside both turning circles, else the straight distance."""
    c, s = np.cos(heading), np.sin(heading)
    d = target - start
    straight = np.hypot(d[..., 0], d[..., 1])
    best = np.full(straight.shape, np.inf)
    inside = np.zeros(straight.shape, dtype=bool)
    for side in (1.0, -1.0):  # +1: counter-clockwise (left) circle, -1: clockwise
        centre = start + r * side * np.stack([-s, c], axis=-1)
        q = target - centre
        dc = np.hypot(q[..., 0], q[..., 1])
        inside |= dc < r
        tangent = np.sqrt(np.maximum(dc * dc - r * r, 0.0))
        phi = np.arctan2(q[..., 1], q[..., 0]) - side * np.arctan2(tangent, r)  # bearing of the tangent point
        phi0 = heading - side * 0.5 * np.pi  # bearing of the start point from the centre
        arc = np.mod(side * (phi - phi0), 2.0 * np.pi)
        arc = np.where(arc > 2.0 * np.pi - 1e-9, 0.0, arc)  # straight ahead: no turn (rounding)
        best = np.minimum(best, np.where(dc < r, np.inf, r * arc + tangent))
    return np.where(inside, straight, np.maximum(best, straight))


def steps_to_point(position, heading, target, config: Platform | PlannerConfig) -> np.ndarray:
    """Lower bound on the steps a UAV at ``position (..., 2)`` [m], having flown in with ``heading (...)``
    [rad], needs to stand exactly on ``target (..., 2)``: ``l / (v0 T) - 1`` (module docstring), >= 0."""
    p = np.asarray(position, dtype=float)
    h = np.asarray(heading, dtype=float)
    L = config.v0 * config.T
    r = 0.5 * L / math.tan(0.5 * config.u_max)
    back = p - L * np.stack([np.cos(h), np.sin(h)], axis=-1)
    return np.maximum(_shortest_length(back, h, np.asarray(target, dtype=float), r) / L - 1.0, 0.0)


def _bottleneck(cost: np.ndarray) -> tuple[float, np.ndarray]:
    """The assignment minimising the largest cost of ``cost (M, M)`` (exact: a threshold search over the
    sorted costs, each tested for a perfect matching below it by linear_sum_assignment)."""
    values = np.unique(cost)
    lo, hi = 0, len(values) - 1
    best = None
    while lo <= hi:
        mid = (lo + hi) // 2
        over = (cost > values[mid]).astype(float)
        rows, cols = linear_sum_assignment(over)
        if over[rows, cols].sum() == 0:
            best, hi = cols, mid - 1
        else:
            lo = mid + 1
    return float(cost[np.arange(len(cost)), best].max()), best


def formation_time(
    positions, headings, emitter, config: Platform | PlannerConfig, *, rotations: int = ROTATIONS
) -> FormationBound:
    """The formation-time bound of a swarm (module docstring).

    Parameters
    ----------
    positions : array (M, 2)
        Current waypoints [m], M >= 2.
    headings : array (M,)
        Headings [rad] flown into them (``PlanningState.headings``).
    emitter : array (2,)
        Emitter position [m] (static).
    config : Platform or PlannerConfig
        v0, T, u_max and R_l.
    rotations : int
        Rotations of the UAA sampled per slot spacing; the best is refined between its neighbours
        (a local minimisation: the bound holds if the best rotation lies near the best sample).

    Returns
    -------
    FormationBound
    """
    X = np.asarray(positions, dtype=float)
    if X.ndim != 2 or X.shape[1] != 2 or X.shape[0] < 2 or not np.isfinite(X).all():
        raise ValueError(f"positions must be a finite (M, 2) array with M >= 2; got shape {X.shape}")
    psi = np.asarray(headings, dtype=float)
    if psi.shape != (X.shape[0],) or not np.isfinite(psi).all():
        raise ValueError(f"headings must be a finite array of shape ({X.shape[0]},); got shape {psi.shape}")
    e = np.asarray(emitter, dtype=float)
    if e.shape != (2,) or not np.isfinite(e).all():
        raise ValueError(f"emitter must be a finite array of shape (2,); got {emitter!r}")
    rotations = as_integer(rotations, "rotations", 1)
    M = len(X)
    spacing = 2.0 * np.pi / M

    def costs(theta: np.ndarray) -> np.ndarray:
        """(M UAVs, len(theta), M slots): each UAV's bound to slot j of the UAA rotated by theta."""
        b = theta[:, None] + spacing * np.arange(M)  # (n, M)
        pts = e + config.R_l * np.stack([np.cos(b), np.sin(b)], axis=-1)
        return steps_to_point(X[:, None, None, :], psi[:, None, None], pts[None], config)

    grid = spacing * np.arange(rotations) / rotations
    cost = costs(grid)
    lower = cost.min(axis=2).max(axis=0)  # no assignment beats the UAV slowest to its nearest slot
    best = (np.inf, None, 0.0)
    for k in np.argsort(lower, kind="stable"):  # rotations by that bound, until none can beat the best found
        if lower[k] >= best[0]:
            break
        value, assign = _bottleneck(cost[:, k, :])
        if value < best[0]:
            best = (value, assign, float(grid[k]))
    # the sampled rotation refined between its neighbours (the bound is a minimum over a continuum)
    step = spacing / rotations
    res = minimize_scalar(
        lambda t: _bottleneck(costs(np.array([t]))[:, 0, :])[0],
        bounds=(best[2] - step, best[2] + step),
        method="bounded",
        options={"xatol": 1e-10},
    )
    if res.fun < best[0]:
        best = (*_bottleneck(costs(np.array([res.x]))[:, 0, :]), float(res.x))
    value, assign, theta = best
    steps = math.ceil(value - STEP_TOL)
    return FormationBound(
        steps=steps,
        seconds=steps * config.T,
        rotation=float(np.mod(theta, spacing)),
        assignment=np.asarray(assign),
        uav_steps=costs(np.array([theta]))[np.arange(M), 0, assign],
    )
