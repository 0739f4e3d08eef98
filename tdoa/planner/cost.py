r"""The trajectory planner's per-step plan cost (numba kernels): tr CRLB of a waypoint set, the cost of one
step, and a lower bound on it.

Cost of a plan (:func:`~tdoa.planner.rollout.rollout_plans`): ``sum_h [min(r_h, cap) + w ln r_h]``,
``r_h = tr J(x(k+h))^-1 / limit`` over the horizon (sampled every
:data:`~tdoa.planner.rollout.FIM_EVERY` steps, each sample weighted by it; ``limit`` the UAA bound on
``R_star``), J = J1 (+ J2) at the predicted emitter: the number of steps spent far from the limit
(each counting ``cap``) plus how close to it the others are; the log term ranks plans whose steps
are all far from it (the far field).

The step cost grows with ``r``, and ``r`` has a floor for waypoints that keep ``R_l + b`` of the
emitter (:func:`step_cost_floor`): a partial sum of the cost plus that floor for each step still to
come bounds the plan's cost from below, which lets the rollout abandon a plan that can no longer
beat the cheapest one found.
"""

from __future__ import annotations

import math

import numba as nb

__all__ = ["step_fim_trace", "step_cost", "step_cost_floor"]


@nb.njit(cache=True, error_model="numpy")
def _unit(px, py, var0, r0, distance_dependent, variance_term, i):
    """``(r, u_x, u_y, 1/sigma^2, c)`` of sensor i (``c = 2/r`` beyond ``r0`` when the J2 term is on, else 0)."""
    r = math.sqrt(px[i] * px[i] + py[i] * py[i])
    ux = px[i] / r
    uy = py[i] / r
    if distance_dependent and r > r0:
        var = var0 * (r / r0) * (r / r0)
        c = 2.0 / r if variance_term else 0.0
    else:
        var = var0
        c = 0.0
    return r, ux, uy, 1.0 / var, c


@nb.njit(cache=True, error_model="numpy")
def step_fim_trace(px, py, var0, r0, distance_dependent, variance_term):
    """``tr J^-1`` [m^2] of sensors at ``(px, py) (M,)`` relative to the emitter (J1 + J2 of eq 9-14,
    corrected; +inf if singular). ``var0`` is the variance at ``r <= r0``; beyond ``r0`` it grows
    as ``(r/r0)^2`` when ``distance_dependent``, and J2 is added when also ``variance_term``."""
    M = px.shape[0]
    total = 0.0
    mx = 0.0
    my = 0.0
    for i in range(M):
        r, ux, uy, w, _ = _unit(px, py, var0, r0, distance_dependent, variance_term, i)
        if not r > 0.0:
            return math.inf
        total += w
        mx += w * ux
        my += w * uy
    mx /= total
    my /= total
    j11 = 0.0
    j12 = 0.0
    j22 = 0.0
    bx = 0.0
    by = 0.0
    a11 = 0.0
    a12 = 0.0
    a22 = 0.0
    for i in range(M):
        _, ux, uy, w, c = _unit(px, py, var0, r0, distance_dependent, variance_term, i)
        cx = ux - mx
        cy = uy - my
        j11 += w * cx * cx
        j12 += w * cx * cy
        j22 += w * cy * cy
        p = w / total
        gx = c * ux
        gy = c * uy
        q = 1.0 - 2.0 * p
        a11 += q * gx * gx
        a12 += q * gx * gy
        a22 += q * gy * gy
        bx += p * gx
        by += p * gy
    j11 += 0.5 * (a11 + bx * bx)
    j12 += 0.5 * (a12 + bx * by)
    j22 += 0.5 * (a22 + by * by)
    tr = j11 + j22
    det = j11 * j22 - j12 * j12
    if not det > 1e-13 * tr * tr:
        return math.inf
    return tr / det


@nb.njit(cache=True, error_model="numpy")
def step_cost(ratio, cap, log_weight):
    """Cost of one step, ``min(r, cap) + log_weight ln r`` for ``r = tr J^-1 / limit`` (module docstring)."""
    return min(ratio, cap) + log_weight * math.log(max(ratio, 1e-300))


@nb.njit(cache=True, error_model="numpy")
def step_cost_floor(M, R_lo, var0, r0, distance_dependent, variance_term, limit, cap, log_weight):
    """A lower bound on :func:`step_cost` of a step whose M waypoints all keep ``R_lo`` [m] of the emitter (the
    noise law as in :func:`step_fim_trace`, ``limit`` [m^2] the cost's UAA bound); negative when it cannot
    exclude a negative step cost.

    For a 2x2 FIM, ``tr J^-1 = tr J / det J >= 4 / tr J``; ``tr J1 <= sum_i 1/sigma_i^2 <= M / sigma^2(R_lo)``
    and the J2 part is at most ``(M + 1) c^2 / 2`` with ``c = 2 / max(r0, R_lo)``; the step cost grows with
    ``r``. The ratio is lowered by a relative 1e-6, and the cost by 1e-9, to cover the rounding of the
    kernels' own trace and logarithm.
    """
    var_lo = var0 * (R_lo / r0) * (R_lo / r0) if distance_dependent and R_lo > r0 else var0
    c = 2.0 / max(r0, R_lo) if distance_dependent and variance_term else 0.0
    r_lb = (1.0 - 1e-6) * 4.0 / ((M / var_lo + 0.5 * (M + 1) * c * c) * limit)
    return step_cost(r_lb, cap, log_weight) - 1e-9
