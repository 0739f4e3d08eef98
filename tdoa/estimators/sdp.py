r"""SDP relaxation of TDOA maximum likelihood, solved with Clarabel (paper §3.2; Lui & So 2009 style).

With the ranges ``r`` as extra unknowns, the weighted least-squares cost of eq (3),
``(z - T r)^T Sigma^-1 (z - T r) = tr(Q r r^T) - 2 q^T r + C`` with ``Q = T^T Sigma^-1 T``,
``q = T^T Sigma^-1 z``, ``C = z^T Sigma^-1 z``, is minimised subject to ``r_i^2 = |x - s_i|^2``.
Lifting ``y = (x, r)`` to ``W = [[Y, y], [y^T, 1]]`` and dropping ``rank W = 1`` gives::

    minimise    tr(Q Y_rr) - 2 q^T r + C W_nn + prox (tr Y_xx - 2 x0^T x + |x0|^2 W_nn)
    subject to  W PSD,  W_nn = 1,  r >= 0,
                Y_rr[i, i]  = tr Y_xx - 2 s_i^T x + |s_i|^2                 (r_i^2 = |x - s_i|^2)
                Y_rr[i, j] >= tr Y_xx - (s_i + s_j)^T x + s_i^T s_j,  i < j    (Cauchy-Schwarz)

in coordinates centred on the sensors' centroid and divided by their RMS radius, weights
normalised to mean 1. ``Sigma`` is evaluated at the closed-form fix (else equal weights), then
``reweight`` more times at the latest estimate. Choices (their measurements: docs/performance.md,
"Design measurements"):

* ``C W_nn`` makes the optimal value a chi-square near 0 instead of ``-C``; Clarabel's gap
  test is relative, so this makes the relaxation's ``x`` far more accurate.
* The optimal face is unbounded: ``W + c v v^T``, ``v = (a, 1, 0)``, ``|a| = 1`` (an emitter at
  infinity in direction ``a``) keeps every constraint and the objective, and unbounded, solves end
  AlmostSolved or InsufficientProgress. The proximal term ``prox E|x - x0|^2`` around the current
  guess ``x0`` (``prox = 1e-2``) bounds it. It pulls toward a consistent estimate rather than toward
  the centroid, and the rounding removes the pull.
* The relaxation is not tight for M <= 4 (M = 3 does not even identify ``x``; at M = 4 the raw
  ``x`` is well above the CRLB), and an interior point stops at its tolerance. So
  ``polish_steps=True`` (default) rounds the relaxation's ``x`` to rank one by Gauss-Newton on
  the same weighted cost (:func:`tdoa.estimators.rounding.polish`), kept only if it converges within
  half the range of its start; otherwise (the far field, where the TDOA-only cost is flat in
  range) the relaxation's ``x`` is returned, and where J1 is singular ILL_CONDITIONED. For M = 3
  the exact roots come from the closed form, and two of them make the result AMBIGUOUS.

* Reweighting (``resolve="auto"``, the default). A round with ``Sigma`` re-evaluated at the
  last rounded fix need not solve the relaxation again when that rounding converged: the new
  relaxation's optimum lies where the last one's did, to the solver's tolerance, and its rounding
  converges to the local minimum of the re-weighted cost next to the last fix. So such a round
  re-runs only the rounding, from the last fix; a round solves again when the last rounding did
  not converge (the far field, where the relaxation's own ``x`` is returned) or the re-rounding
  does not converge. Where it applies the fix equals the re-solve's (``resolve="always"``) to the
  rounding's tolerance, with fewer solves per call. The one solve is not weighted at
  ``hint`` (the tracker's previous estimate) instead: that moves nearly every fix, for no gain in RMSE.

The problem is built once per M (cached) with cvxpy Parameters (``problem.is_dpp()`` holds:
``|s_i|^2``, ``s_i + s_j``, ``s_i^T s_j`` and ``prox x0`` are their own parameters). cvxpy's
DPP re-solve costs several times a Clarabel solve, so by default the cone data are taken from cvxpy
once per M: the map from parameter values to Clarabel's ``(q, A, b)`` is affine, and is read off
``problem.get_problem_data(cp.CLARABEL)`` by probing each parameter entry. A re-solve is then one
matrix-vector product and a Clarabel solve. The variable is an explicit vector ``w`` with
``W = reshape(B w)``, so Clarabel's ``x`` maps back through a fixed index. Building a
``clarabel.DefaultSolver`` (equilibration, symbolic factorisation of the KKT system) is a sizeable
part of a solve, so each thread keeps one solver per settings and updates its data in
place (``DefaultSolver.update``, which needs presolve and chordal decomposition off; neither
finds anything to do in this problem). Clarabel then reuses the equilibration of the data the
solver was built with; building it on a fixed reference problem (:meth:`~tdoa.estimators.sdp_model.SdpModel.canonical`)
rather than on the first problem a thread meets keeps every result independent of what was solved
before, so Monte Carlo frames stay identical for any executor. Where that equilibration does not
suit a problem (a rare InsufficientProgress) the problem is solved again by a solver built on its own
data. ``backend="cvxpy"`` runs the same problem through ``problem.solve`` instead.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

import numpy as np

from .._validate import as_flag, as_integer, as_real
from ..noise import NoiseModel
from .closed_form import closed_form_solution
from .collinear import line_solution
from .problem import COINCIDENT, MAX_RANGE, Problem, as_hint, make_problem, pick, trusted_problem, weights_at
from .result import EstimateResult, Solution, Status, build_result
from .rounding import polish
from .sdp_model import SOLVER_DEFAULTS, SdpModel, check_solver_options, sdp_model  # noqa: F401 (re-exported: the relaxation's model)

__all__ = ["localize_sdp", "sdp_fix", "solve_sdp"]


def localize_sdp(
    z: object,
    sensors: object,
    noise: NoiseModel,
    *,
    ref: int = 0,
    reweight: int = 1,
    resolve: str = "auto",
    polish_steps: bool = True,
    prox: float = 1e-2,
    hint: object = None,
    backend: str = "clarabel",
    solver_options: Mapping[str, object] | None = None,
    min_aperture: float = 1.0,
    max_range: float = MAX_RANGE,
    throw: bool = False,
) -> EstimateResult:
    """Emitter fix from one TDOA snapshot by the SDP relaxation of weighted-LS ML (eq 3; §3.2).

    Parameters
    ----------
    z : array (M-1,)
        Range differences ``r_i - r_ref`` [m], sensors ``i != ref`` in increasing order (eq 1).
    sensors : array (M, 2)
        Sensor positions [m], M >= 3.
    noise : NoiseModel
        Gives ``Sigma(x)`` (eq 3, 6) for the weights and the CRLB.
    ref : int
        Reference sensor of ``z``.
    reweight : int
        Extra rounds with ``Sigma`` re-evaluated at the latest estimate (>= 0).
    resolve : {"auto", "always"}
        How a reweighting round is done: ``"always"`` solves the relaxation again (then rounds);
        ``"auto"`` (default) re-runs only the rounding from the latest estimate when the previous
        round's rounding converged, and solves again otherwise or if that re-rounding fails
        (module docstring). Without ``polish_steps`` every round is a solve.
    polish_steps : bool
        Finish each solve with the rank-one Gauss-Newton rounding (module docstring).
    prox : float
        Weight of the proximal term ``prox E|x - x0|^2`` around the current guess ``x0`` (weights
        normalised to mean 1, scaled coordinates), >= 0 (module docstring).
    hint : array (2,), optional
        Picks among AMBIGUOUS candidates (M = 3 with two exact roots, or collinear sensors).
    backend : {"clarabel", "cvxpy"}
        Direct Clarabel call on the cached cone data, or ``cvxpy.Problem.solve``.
    solver_options : mapping, optional
        Clarabel settings over :data:`SOLVER_DEFAULTS`, e.g. ``{"tol_gap_rel": 1e-10}``.
    min_aperture : float
        Sensors all within this distance [m] of each other are ILL_CONDITIONED.
    max_range : float
        Largest emitter range [m] from the sensors' centroid the threshold test considers (default R_h =
        30 km): a known smaller range lets a fix that only a farther emitter could rival be OK.
    throw : bool
        Raise :class:`EstimationError` instead of returning a non-OK status.

    Returns
    -------
    EstimateResult
        ``estimator="sdp"``, ``bound="J1"`` (``covariance`` is ``J1^-1`` at the fix); ``iterations`` sums
        Clarabel's interior-point iterations. On a failed
        solve the position is the closed-form fix if it has one (``detail`` says so), else NaN.
    """
    t0 = time.perf_counter()
    p = make_problem(z, sensors, noise, ref, min_aperture, max_range)
    h = as_hint(hint)
    reweight = as_integer(reweight, "reweight", 0, what="an integer >= 0 (extra rounds)")
    if resolve not in ("auto", "always"):
        raise ValueError(f"resolve must be 'auto' or 'always'; got {resolve!r}")
    prox = as_real(prox, "prox", low=0.0, what="a finite number >= 0")
    if backend not in ("clarabel", "cvxpy"):
        raise ValueError(f"backend must be 'clarabel' or 'cvxpy'; got {backend!r}")
    check_solver_options(solver_options)
    polish_steps, throw = as_flag(polish_steps, "polish_steps"), as_flag(throw, "throw")
    knobs = {"reweight": reweight, "resolve": resolve, "polish_steps": polish_steps, "prox": prox,
             "backend": backend, "solver_options": solver_options}  # fmt: skip
    return build_result("sdp", p, solve_sdp(p, h, **knobs), t0, throw=throw)


def sdp_fix(
    z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, hint: np.ndarray | None = None, *,
    reweight: int = 1, throw: bool = False, checks: bool = True,
) -> EstimateResult:  # fmt: skip
    """:func:`localize_sdp` on inputs known to be valid (the closed loop's), other knobs at their defaults.

    ``checks=False`` skips the residual and threshold checks of :func:`~tdoa.estimators.result.build_result`.
    """
    t0 = time.perf_counter()
    p = trusted_problem(z, sensors, noise, ref)
    return build_result("sdp", p, solve_sdp(p, hint, reweight=reweight), t0, throw=throw, checks=checks)


def solve_sdp(
    p: Problem,
    h: np.ndarray | None,
    *,
    reweight: int = 1,
    resolve: str = "auto",
    polish_steps: bool = True,
    prox: float = 1e-2,
    backend: str = "clarabel",
    solver_options: Mapping[str, object] | None = None,
) -> Solution:
    """The SDP fix of ``p`` (module docstring), before scoring; the knobs as in :func:`localize_sdp`.

    A solve that met only Clarabel's reduced tolerances (INACCURATE) is kept OK when its rank-one
    rounding converged: the rounded point is a verified stationary point of the weighted cost, so
    the relaxation's accuracy no longer matters (``detail`` says so).
    """
    if p.kind == "coincident":
        return Solution(None, Status.ILL_CONDITIONED, detail=COINCIDENT)
    if p.kind == "collinear":  # the relaxation is symmetric about the line: its solution sits on it
        pos, status, cands, detail = line_solution(p.z, p.sensors, p.noise, p.ref, h)
        return Solution(pos, status, candidates=cands, detail="collinear sensors: closed-form line solution; " + detail)
    s, noise, ref, zz = p.sensors, p.noise, p.ref, p.z
    M = s.shape[0]
    model = sdp_model(M)
    settings = {**SOLVER_DEFAULTS, **dict(solver_options or {})}
    centre = s.mean(axis=0)
    L = math.sqrt(float(((s - centre) ** 2).sum(axis=1).mean()))
    geometry, zt = model.geometry((s - centre) / L), zz / L
    pts, zl = p.pts, p.zl
    guess, _, _, cf_candidates, _, _ = closed_form_solution(zl, pts, noise, ref, h)
    if guess is not None:
        guess = np.array(guess, dtype=np.float64)
        if not np.isfinite(guess).all():
            guess = None
    if cf_candidates is None:
        cf_candidates = np.empty((0, 2)) if guess is None else guess[None, :]
    best, status, detail, iters, steps, rounding, rerounded = None, Status.OK, "", 0, 0, "converged", 0
    for k in range(reweight + 1):
        w = np.ones(M) if guess is None else np.array(weights_at(pts, noise, *guess.tolist()))
        w /= w.mean()  # O(1) objective: Clarabel's tolerances are then scale-free
        if k > 0 and resolve == "auto" and polish_steps and rounding == "converged":
            # The re-weighted relaxation's optimum lies where the last one's did (to the solver's
            # tolerance) and its rounding converges to the local minimum of the re-weighted cost
            # next to the last rounded fix: go there directly (module docstring).
            x, y, n_gn, outcome = polish(zl, pts, ref, w, *guess.tolist())
            steps += n_gn
            if outcome == "converged":
                best = guess = np.array([x, y])
                rerounded += 1
                continue
        x0 = np.zeros(2) if guess is None else (guess - centre) / L
        params = model.parameters(w, zt, ref, geometry, prox, x0)
        xs, st_k, det_k, it = model.solve(params, settings, backend)
        iters += it
        if xs is None or not np.isfinite(xs).all():
            status, detail = st_k, f"round {k}: {det_k}"
            break
        x, y = (centre + L * xs).tolist()
        if polish_steps:
            x, y, n_gn, rounding = polish(zl, pts, ref, w, x, y)
            steps += n_gn
        best = guess = np.array([x, y])
        if st_k is Status.INACCURATE and polish_steps and rounding == "converged":
            det_k = f"{det_k} (reduced tolerances; the rounding converged: verified)"
        elif st_k is not Status.OK:
            status, detail = st_k, f"round {k}: {det_k}"
            break
    if best is None:
        best = guess  # the closed-form fix, or None
        detail += "; position is the closed-form fix" if best is not None else "; no fallback position"
    elif status is not Status.OK:
        detail += f"; position from round {k - 1}" if xs is None else ""
    else:
        detail = det_k
        if polish_steps:
            detail += f"; {steps} rounding steps: {rounding}"
        if rerounded:
            detail += f"; {rerounded} reweighting round(s) by rounding only"
        if rounding == "singular":
            status = Status.ILL_CONDITIONED
    cands = None
    if M == 3 and status in (Status.OK, Status.ILL_CONDITIONED) and len(cf_candidates):
        # M = 3: the exact roots are the zero-cost rank-one points; round to the nearest one
        cands = np.array(cf_candidates, dtype=np.float64).reshape(-1, 2)
        near = pick(cands, best)
        best = cands[pick(cands, h, default=near) if len(cands) == 2 else near]
        status = Status.AMBIGUOUS if len(cands) == 2 and status is Status.OK else status
    return Solution(best, status, iters, cands, detail=detail)
