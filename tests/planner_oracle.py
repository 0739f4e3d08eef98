"""Independent general forms of the planner's horizon, margins, viability wall and barrier objective.

Complex-step safe (any input may be complex; comparisons and minima by real part), written on
``(..., 2)`` rows and dense formulas, sharing no code with ``tdoa.planner`` or ``tdoa.fim``: the
package's fast forms are tested against these, and the planner's gradient against their complex step.
"""

from __future__ import annotations

import numpy as np

from tdoa.noise import ConstantNoise, DistanceDependentNoise


def _norm(d):
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])


def _pairs(M):
    return np.triu_indices(M, k=1)


def _rmin(a, b):
    return np.where(np.real(a) < np.real(b), a, b)


def _rabs(a):
    return np.where(np.real(a) < 0, -a, a)


def schedule(state, config):
    """Sampled horizon steps and weights (the schedule of PlannerConfig's horizon fields)."""
    H, s = config.horizon, config.horizon_stride
    H_eff = H
    if H > 1 and config.horizon_max > H and "range_low" in config.constraints:
        d = state.positions - state.estimate
        need = (float(np.sqrt((d * d).sum(axis=1)).max()) - config.R_l) / (config.v0 * config.T)
        H_eff = int(min(config.horizon_max, max(H, np.ceil(need))))
    dense = np.arange(1, H + 1, s, dtype=float)
    tail = np.arange(dense[-1] + 3 * s, H_eff + 1, 3 * s, dtype=float)
    return np.concatenate([dense, tail]), np.concatenate([np.full(dense.size, float(s)), np.full(tail.size, 3.0 * s)])


def emitter_path(state, config):
    """Emitter at the sampled steps (n, 2), or the estimate (2,) when static."""
    v = state.velocity
    if v is None or not np.any(v):
        return state.estimate
    return state.estimate + schedule(state, config)[0][:, None] * (config.T * np.asarray(v, float))


def horizon_waypoints(delta, state, config):
    """Waypoints (..., n, M, 2): each heading held, then on the circle R_l (orbit) or projected onto it."""
    psi = state.headings + delta
    L = config.v0 * config.T
    steps = schedule(state, config)[0][:, None]
    em = emitter_path(state, config)
    drift = None if em.ndim == 1 else config.T * np.asarray(state.velocity, float)
    dx, dy = L * np.cos(psi), L * np.sin(psi)
    if drift is not None:
        dx, dy = dx - drift[0], dy - drift[1]
    speed = np.sqrt(dx * dx + dy * dy)
    x0, y0 = (state.positions - state.estimate).T
    x = x0 + steps * dx[..., None, :]
    y = y0 + steps * dy[..., None, :]
    if config.horizon > 1 and "range_low" in config.constraints:
        R = config.R_l * (1.0 + 1e-9)
        if config.continuation == "project":
            r2 = np.real(x * x + y * y)
            inside = r2 < R * R
            inside[..., 0, :] = False
            scale = np.where(inside, R / np.sqrt(np.where(inside, x * x + y * y, 1.0)), 1.0)
            x, y = x * scale, y * scale
        else:
            wx, wy = dx / speed, dy / speed
            b = x0 * wx + y0 * wy
            disc = b * b - (x0 * x0 + y0 * y0 - R * R)
            hits = (np.real(disc) > 0) & (np.real(b) < 0)
            t_in = -b - np.sqrt(np.where(hits, disc, 1.0))
            s_in = t_in / speed
            s_in = np.where(hits, np.where(np.real(s_in) < 1.0, 1.0, s_in), np.inf)
            on = np.real(steps) > np.real(s_in)[..., None, :]
            on[..., 0, :] = False
            s_e = np.where(hits, s_in, 0.0)
            qx, qy = x0 + s_e * dx, y0 + s_e * dy
            sign = {"ccw": 1.0, "cw": -1.0, None: 0.0}[config.orbit]
            if sign == 0.0:
                sense = np.where(np.real(qx * dy - qy * dx) >= 0, 1.0, -1.0)[..., None, :]
            else:
                sense = sign
            phi = (sense * L / R) * (steps - s_e[..., None, :])
            qx, qy = qx[..., None, :], qy[..., None, :]
            x = np.where(on, qx * np.cos(phi) - qy * np.sin(phi), x)
            y = np.where(on, qx * np.sin(phi) + qy * np.cos(phi), y)
    if em.ndim == 2:
        return np.stack([x + em[:, 0, None], y + em[:, 1, None]], axis=-1)
    return np.stack([x + em[0], y + em[1]], axis=-1)


def fim_closed_form(S, e, noise, variance_term=True):
    """(J11, J12, J22) of sensors ``S (..., M, 2)`` at ``e (..., 2)`` by the closed form J1 + J2 (complex safe)."""
    d = e[..., None, :] - S
    r = _norm(d)
    ux, uy = d[..., 0] / r, d[..., 1] / r
    if isinstance(noise, ConstantNoise):
        var = noise.sigma**2 + 0 * r
        knee = np.zeros(r.shape, bool)
    else:
        assert isinstance(noise, DistanceDependentNoise)
        var0 = noise.a / 10.0 ** (noise.snr0_db / 10.0)
        knee = np.real(r) > noise.r0
        var = np.where(knee, var0 * (r / noise.r0) ** 2, var0 + 0 * r)
    w = 1.0 / var
    W = w.sum(-1)
    mx, my = (w * ux).sum(-1), (w * uy).sum(-1)
    J11 = (w * ux * ux).sum(-1) - mx * mx / W
    J12 = (w * ux * uy).sum(-1) - mx * my / W
    J22 = (w * uy * uy).sum(-1) - my * my / W
    if variance_term:
        p = w / W[..., None]
        gx, gy = np.where(knee, 2 * ux / r, 0), np.where(knee, 2 * uy / r, 0)
        bx, by = (p * gx).sum(-1), (p * gy).sum(-1)
        q = 1 - 2 * p
        J11 = J11 + 0.5 * (q * gx * gx).sum(-1) + 0.5 * bx * bx
        J12 = J12 + 0.5 * (q * gx * gy).sum(-1) + 0.5 * bx * by
        J22 = J22 + 0.5 * (q * gy * gy).sum(-1) + 0.5 * by * by
    return J11, J12, J22


def log_objective(W, state, config):
    """ln f of eq (51) for horizon waypoints ``W (..., n, M, 2)``; +inf where J is singular."""
    weights = schedule(state, config)[1]
    em = emitter_path(state, config) if W.shape[-3] > 1 else state.estimate
    J11, J12, J22 = fim_closed_form(W, np.broadcast_to(em, W.shape[-3:-2] + (2,)), state.noise, config.variance_term)
    post = config.objective == "posterior"
    w = weights[: W.shape[-3]] if W.shape[-3] > 1 else np.ones(1)
    w = w if post else w / w.sum()
    J11, J12, J22 = (J11 * w).sum(-1), (J12 * w).sum(-1), (J22 * w).sum(-1)
    if post and state.P_pred is not None and state.k > config.crlb_steps:
        Pi = np.linalg.inv(state.P_pred)
        J11, J12, J22 = J11 + Pi[0, 0], J12 + Pi[0, 1], J22 + Pi[1, 1]
    det = J11 * J22 - J12 * J12
    tr = J11 + J22
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.log(tr / det)
    return np.where(~(np.real(det) > 1e-13 * np.real(tr) ** 2) | ~np.isfinite(out), np.inf, out)


def margins(X, estimate, config):
    """g1..g4 of eq (53)-(56) for waypoints ``X (..., M, 2)``."""
    dist = _norm(X - estimate)
    i, j = _pairs(X.shape[-2])
    sep = _norm(X[..., i, :] - X[..., j, :])
    g1, g2 = config.R_h - dist, dist - config.R_l
    return {"range_high": g1, "range_low": g2, "comm": config.c_h - sep, "collision": sep - config.c_l}


def viability_margin(X, heading, estimate, config, *, families=("range", "pair"), buffer=0.0):
    """The full closed form of the best joint escape turn's worst-case margin (no limit skipped)."""
    rho = 0.5 * config.v0 * config.T / np.sin(0.5 * config.u_max)
    M = X.shape[-2]
    side = np.array([1.0, -1.0])
    h = heading[..., None] + side * config.u_max
    half, inset = 0.5 * config.v0 * config.T, rho * np.cos(0.5 * config.u_max)
    cx = X[..., 0, None] + half * np.cos(h) - side * inset * np.sin(h)
    cy = X[..., 1, None] + half * np.sin(h) + side * inset * np.cos(h)
    centre = np.stack([cx, cy], -1)  # (..., M, 2 sides, 2)
    phase = (X[..., None, :] - centre) / rho
    active = set(config.constraints)
    A = np.array(np.meshgrid(*[[0, 1]] * M, indexing="ij")).reshape(M, -1).T  # (2^M, M)
    i, j = _pairs(M)
    worst = []
    if "range" in families and active & {"range_low", "range_high"}:
        dc = _norm(centre - estimate)
        m = dc - (rho + config.R_l + buffer) if "range_low" in active else None
        if "range_high" in active:
            hi = (config.R_h - buffer - rho) - dc
            m = hi if m is None else _rmin(m, hi)
        per = np.stack([m[..., np.arange(M), a] for a in A], -2)  # (..., 2^M, M)
        worst.append(per)
    if "pair" in families and active & {"comm", "collision"} and M > 1:
        out = []
        for a in A:
            ci, cj = centre[..., i, a[i], :], centre[..., j, a[j], :]
            pi, pj = phase[..., i, a[i], :], phase[..., j, a[j], :]
            D = ci - cj
            same = a[i] == a[j]
            dlen, dphase = _norm(D), _norm(pi - pj)
            s_sum = pi + pj
            n = np.stack([-s_sum[..., 1], s_sum[..., 0]], -1)
            n_len = _norm(n)
            deg = np.real(n_len) < 1e-9
            n = np.where(deg[..., None], pi, n / np.where(deg, 1.0, n_len)[..., None])
            along = -(D[..., 0] * n[..., 0] + D[..., 1] * n[..., 1])
            s_star = np.where(np.real(along) > 2 * rho, 2 * rho, np.where(np.real(along) < -2 * rho, -2 * rho, along))
            lo = np.where(same, _rabs(dlen - rho * dphase), _norm(D + s_star[..., None] * n))
            hi_opp = _norm(D + 2 * rho * n)
            hi_opp = np.where(np.real(hi_opp) > np.real(_norm(D - 2 * rho * n)), hi_opp, _norm(D - 2 * rho * n))
            hi = np.where(same, dlen + rho * dphase, hi_opp)
            m = lo - config.c_l if "collision" in active else None
            if "comm" in active:
                m = (config.c_h - hi) if m is None else _rmin(m, config.c_h - hi)
            out.append(m)
        worst.append(np.stack(out, -2))  # (..., 2^M, P)
    if not worst:
        return np.full(X.shape[:-2], np.inf)
    per = np.concatenate(worst, -1)
    k = np.argmin(np.real(per), -1)
    row = np.take_along_axis(per, k[..., None], -1)[..., 0]  # (..., 2^M)
    k = np.argmax(np.real(row), -1)
    return np.take_along_axis(row, k[..., None], -1)[..., 0]


def barrier_G(delta, state, config, buffer=None):
    """Eq (58) without the walls: ln f over the horizon + gamma * (-sum ln g) over the active margins of the
    next waypoints (range margins less ``buffer (M,)``); +inf where infeasible. Complex-step safe."""
    W = horizon_waypoints(delta, state, config)
    log_f = log_objective(W, state, config)
    g = margins(W[..., 0, :, :], state.estimate, config)
    if buffer is not None:
        g = {**g, "range_high": g["range_high"] - buffer, "range_low": g["range_low"] - buffer}
    parts = [g[name] for name in config.constraints]
    if not parts:
        return log_f
    m = np.concatenate(parts, -1)
    ok = np.all(np.real(m) > 0, -1) & np.isfinite(np.real(log_f))
    G = log_f - config.gamma * np.log(np.where(np.real(m) > 0, m, 1.0)).sum(-1)
    return np.where(ok, G, np.inf)
