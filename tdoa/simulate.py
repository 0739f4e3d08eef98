"""Closed-loop simulation (paper §4 Steps 1-5, Figure 3) and the Monte Carlo runner. No I/O, no rerun.

One step k of :func:`run_episode` (1-based, as in the paper):

1. the emitter is at ``x_t(k)`` (static, or eq 60-61), the UAVs at ``x_i(k)``;
2. one TDOA snapshot ``z(k)`` is drawn (eq 2-4, reference ``scenario.ref``);
3. the fix is computed (SDP by default) and the tracker (:mod:`tdoa.tracker`) gates it and
   updates the EKF (eq 38-42), starting the track at the first usable fix; a step whose fix
   is unusable is a prediction only;
4. the policy picks the headings ``u(k)`` from the EKF estimate (and, with the constant-velocity
   filter, its velocity) and the predicted covariance ``P_{k+1|k}`` (eq 51-59);
5. the UAVs fly to ``x_i(k+1)`` (eq 50).

Everything at step k is recorded: margins are those of the planned waypoints
``x(k+1)`` against ``x_hat(k)`` (eq 53-56 as the planner sees them); the filter's consistency
as the position NEES ``(x_hat - x_t)^T P^-1 (x_hat - x_t)`` after the update and the fix's NIS
against the prediction (both chi-square with 2 dof when the filter's covariance is honest).

A study runs ~10^5 steps, so the loop avoids repeated work without changing what it computes:
the arrays it builds itself (waypoints from eq 50, its own TDOA draw, the EKF's states) are
checked by construction, so it calls the validated-input entry points of the estimators and the
filter (``sdp_fix``, ``closed_form_fix``, ``predict_state``, ``update_state``, ``draw_tdoa``),
which the public functions call after their checks; the prediction ``P_{k+1|k}`` made for the
planner at step k is the filter's prediction at step k+1; the three bounds come from the scalar
FIM kernel and both sets of margins from one batched call.
"""

from __future__ import annotations

import collections
import copy
import math
import sys
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ._validate import as_integer
from .consistency import nees
from .dynamics import emitter_trajectory, step_uavs, wrap_angle
from .estimators import closed_form, ml, sdp
from .estimators.result import EstimateResult, Status, chi2_999
from .executors import ProcessExecutor
from .fim import fim_points, fim_terms, inverse_2x2
from .geometry import centroid_aperture
from .keepout import WINDOW, update_keep_out
from .measurement import draw_tdoa
from .planner import GridPlanner, PlanningState, Policy, StraightLinePolicy, make_planner, margins
from .scenario import Scenario
from .track_bound import scenario_track_bound
from .tracker import USABLE_FIX, USABLE_STATUS, Tracker, TrackStep, track_step

__all__ = ["Episode", "run_episode", "episode_frame", "run_monte_carlo", "make_policy", "COLUMNS", "USABLE_FIX"]


@dataclass(frozen=True, eq=False)
class Episode:
    """Stacked per-step arrays of one closed-loop run (n = n_steps, M UAVs)."""

    t: np.ndarray  # (n,) time [s] at step k
    truth: np.ndarray  # (n, 2) emitter position
    uav: np.ndarray  # (n, M, 2) UAV waypoints x_i(k)
    headings: np.ndarray  # (n, M) headings u_i(k) flown to x_i(k+1)
    fix: np.ndarray  # (n, 2) the estimator's fix (NaN where it failed without a fallback)
    fix_status: np.ndarray  # (n,) str
    ekf_mean: np.ndarray  # (n, 2) EKF position estimate x_hat(k) after the update
    ekf_cov: np.ndarray  # (n, 2, 2) its covariance
    ekf_velocity: np.ndarray  # (n, 2) velocity estimate [m/s] of the constant-velocity filter (NaN: static, no track)
    ekf_status: np.ndarray  # (n,) str
    nees: np.ndarray  # (n,) position NEES (x_hat - x_t)^T P^-1 (x_hat - x_t) after the update (NaN: no track)
    nis: np.ndarray  # (n,) NIS of the step's fix against the prediction (NaN: none formed, tdoa.tracker)
    crlb_true: np.ndarray  # (n,) tr CRLB (J1+J2) at the truth for x_i(k)
    crlb_true_j1: np.ndarray  # (n,) tr CRLB, J1 only, at the truth
    crlb_est: np.ndarray  # (n,) tr CRLB at the estimate
    fim_eig: np.ndarray  # (n, 2) eigenvalues (ascending) of J at the truth
    margins: np.ndarray  # (n, 4) smallest g1..g4 [m] of x(k+1) against x_hat(k)
    margins_true: np.ndarray  # (n, 2) smallest g1, g2 [m] of x(k+1) against the true x_t(k+1)
    turn: np.ndarray  # (n,) largest |u_i(k) - u_i(k-1)| [rad]
    plan_status: np.ndarray  # (n,) str
    log_objective: np.ndarray  # (n,) ln f of eq (51) at the chosen headings
    t_estimate: np.ndarray  # (n,) wall time of fix + EKF [s]
    t_plan: np.ndarray  # (n,) wall time of the policy [s]


def make_policy(policy: str | Policy, scenario: Scenario) -> Policy:
    """A policy object from a name and the scenario's planner config.

    'planned' is the planner ``scenario.planner.strategy`` selects (:func:`~tdoa.planner.make_planner`: the
    trajectory planner by default, the paper's barrier planner in ``PlannerConfig.paper()``); 'straight' the
    straight-line baseline; 'grid' the exhaustive grid reference.
    """
    if not isinstance(policy, str):
        return policy
    table = {
        "planned": make_planner,
        "straight": StraightLinePolicy,
        "grid": GridPlanner,
    }
    if policy not in table:
        raise ValueError(f"policy must be one of {sorted(table)} or a Policy object; got {policy!r}")
    return table[policy](scenario.planner)


def _fix(scenario: Scenario, z: np.ndarray, sensors: np.ndarray, tracker: Tracker) -> EstimateResult:
    """The step's fix (result object with position, covariance, status).

    While the tracker is acquiring (no track yet, or its latest fix was not taken, except for M = 3
    with ``ambiguous_fixes="track"``, whose track takes the root nearest its prediction) and
    ``scenario.acquire == "global_ml"``, the global ML search (``ml_fix(start="global")``);
    otherwise ``scenario.estimator``: ``"ml"`` refines the likelihood from the filter's
    prediction ``x_{k|k-1}`` (no SDP), and searches globally when that local optimum does not fit
    the data (:func:`_fits`), the others as :class:`~tdoa.scenario.Scenario` says, hinted
    by the latest estimate. ``z`` and ``sensors`` come from the loop itself (finite float arrays
    of the right shapes), so the estimators' validated-input entry points are called. Their
    residual and threshold checks are off (``checks=False``): the loop gates fixes itself
    (innovation gate, ``max_fix_range``) and starts a track from the likelihood's own spread.
    """
    noise, ref = scenario.noise, scenario.ref
    ambiguous = scenario.ambiguous_fixes == "track"
    # M = 3 (ambiguous fixes taken): a track refines from its prediction even after a gated fix; the global search
    # would choose between the two roots by 1/2 log det Sigma alone, and a restart would follow its choice.
    acquiring = tracker.track is None or (tracker.rejected > 0 and not (ambiguous and sensors.shape[0] == 3))
    if (acquiring and scenario.acquire == "global_ml") or (scenario.estimator == "ml" and tracker.prediction is None):
        return ml.ml_fix(z, sensors, noise, ref, start="global", checks=False)
    if scenario.estimator == "ml":
        x0 = np.array(tracker.prediction.position, dtype=float)
        res = ml.ml_fix(z, sensors, noise, ref, x0, start="local", checks=False)
        if _fits(res, sensors, scenario.max_fix_range, ambiguous):
            return res
        return ml.ml_fix(z, sensors, noise, ref, x0, start="global", checks=False)
    hint = tracker.estimate
    if scenario.estimator == "closed_form":
        return closed_form.closed_form_fix(z, sensors, noise, ref, hint, checks=False)
    res = sdp.sdp_fix(z, sensors, noise, ref, hint, reweight=scenario.sdp_reweight, checks=False)
    if scenario.estimator == "sdp+ml" and res.ok:
        res = ml.ml_fix(z, sensors, noise, ref, res.position, start="local", checks=False)
    return res


def _fits(res: EstimateResult, sensors: np.ndarray, max_range: float, ambiguous: bool) -> bool:
    """A usable fix within ``max_range`` [m] of the sensors' centroid whose weighted residual ``e^T Sigma^-1 e``
    (chi-square, M - 2 dof, at the emitter) is below its 99.9% point: else the local optimum is not the one the
    data point to (a refinement from a wrong prediction can run off beyond the tracker's range, where the
    noise level lets it fit, and the tracker would then never see a usable fix). M = 3 fits exactly, and with
    ``ambiguous`` (the tracker takes AMBIGUOUS fixes) its local fix, the root nearest the prediction, is the one
    the track wants: a global search would return the likelier root, which ``1/2 log det Sigma`` decides."""
    usable = res.status in USABLE_STATUS or (ambiguous and res.status is Status.AMBIGUOUS)
    fx, fy = res.position.tolist()
    if not (usable and math.isfinite(fx) and math.isfinite(fy)):
        return False
    (cx, cy), _ = centroid_aperture(sensors)
    if math.hypot(fx - cx, fy - cy) > max_range:
        return False
    M = sensors.shape[0]
    if M < 4:
        return True
    return res.residual <= chi2_999(M - 2)


def _bounds(sensors: np.ndarray, x_true: np.ndarray, estimate: np.ndarray | None, noise):
    """(tr CRLB J1+J2 at the truth, tr CRLB J1 at the truth, tr CRLB at the estimate, (J11, J12, J22) at the truth).

    A sensor on the point gives an infinite bound and a NaN J (the model is singular there).
    """
    pts = sensors.tolist()
    try:
        j11, j12, j22, j2 = fim_terms(pts, *x_true.tolist(), noise, True)
    except ValueError:
        crlb_true = crlb_j1 = math.inf
        J = (math.nan, math.nan, math.nan)
    else:
        i11, _, i22 = inverse_2x2(j11, j12, j22)
        crlb_j1 = i11 + i22
        if j2 is not None:
            j11, j12, j22 = j11 + j2[0], j12 + j2[1], j22 + j2[2]
        i11, _, i22 = inverse_2x2(j11, j12, j22)
        crlb_true, J = i11 + i22, (j11, j12, j22)
    crlb_est = math.nan
    if estimate is not None:
        try:
            i11, _, i22 = inverse_2x2(*fim_points(pts, *estimate.tolist(), noise, True))
            crlb_est = i11 + i22
        except ValueError:
            crlb_est = math.inf
    return crlb_true, crlb_j1, crlb_est, J


@dataclass(frozen=True, eq=False)
class _Plan:
    headings: np.ndarray  # (M,) u(k)
    status: str
    log_objective: float


def _plan(
    policy: Policy, k: int, X: np.ndarray, H: np.ndarray, tracker: Tracker, scenario: Scenario, keep: np.ndarray
) -> _Plan:
    """The policy role (§4 Step 4): headings u(k) from the tracker's estimate and ``P_{k+1|k}``.

    With a constant-velocity track (§5.4) the policy also gets the track's velocity estimate, so a
    planner that looks beyond the next waypoint moves the emitter along it; ``keep (K, 2)`` are the
    keep-out hypotheses of :mod:`~tdoa.keepout` (None when there are none).
    """
    if tracker.estimate is None:  # nothing to plan against yet: hold the headings
        return _Plan(H.copy(), "no_estimate", np.nan)
    P_pred = None if tracker.prediction is None else tracker.prediction.position_covariance
    track = tracker.track
    cv = track is not None and track.x.shape[0] == 4
    velocity = track.x[1::2] if cv else None  # [vx, vy] of eq (60)
    velocity_cov = track.P[1::2, 1::2] if cv else None
    state = PlanningState(
        k=k,
        positions=X,
        headings=H,
        estimate=tracker.estimate,
        P_pred=P_pred,
        noise=scenario.noise,
        velocity=velocity,
        velocity_covariance=velocity_cov,
        keep_out=keep if keep.shape[0] else None,
    )
    plan = policy.plan(state)
    return _Plan(plan.headings, plan.status.code, plan.log_objective)


def _record(
    k: int,
    X: np.ndarray,
    H: np.ndarray,
    X_next: np.ndarray,
    x_true: np.ndarray,
    x_true_next: np.ndarray,
    fix: EstimateResult,
    step: TrackStep,
    plan: _Plan,
    scenario: Scenario,
    times: tuple[float, float],
) -> dict:
    """The recorder role: everything :class:`Episode` keeps of step k, as one row (a dict of its fields)."""
    tracker, cfg = step.tracker, scenario.planner
    estimate, track = tracker.estimate, tracker.track
    est_for_margins = x_true * np.nan if estimate is None else estimate
    # margins of x(k+1) against x_hat(k) and against the true x_t(k+1), in one batched call
    g = margins(np.stack([X_next, X_next]), np.stack([est_for_margins, x_true_next])[:, None, :], cfg)
    crlb_true, crlb_j1, crlb_est, J = _bounds(X, x_true, estimate, scenario.noise)
    q = math.nan if track is None else nees(estimate - x_true, track.position_covariance)
    tr, det = J[0] + J[2], J[0] * J[2] - J[1] ** 2
    disc = math.sqrt(max(0.25 * tr * tr - det, 0.0))
    return {
        "t": (k - 1) * cfg.T,
        "truth": x_true,
        "uav": X,
        "headings": plan.headings,
        "fix": np.asarray(fix.position, dtype=float),
        "fix_status": fix.status.code,
        "ekf_mean": estimate if track is not None else np.full(2, np.nan),
        "ekf_cov": track.position_covariance if track is not None else np.full((2, 2), np.nan),
        "ekf_velocity": track.x[1::2] if track is not None and track.x.shape[0] == 4 else np.full(2, np.nan),
        "ekf_status": step.status,
        "nees": q,
        "nis": step.nis,
        "crlb_true": crlb_true,
        "crlb_true_j1": crlb_j1,
        "crlb_est": crlb_est,
        "fim_eig": (0.5 * tr - disc, 0.5 * tr + disc),
        "margins": [g["range_high"][0].min(), g["range_low"][0].min(), g["comm"][0].min(), g["collision"][0].min()],
        "margins_true": [g["range_high"][1].min(), g["range_low"][1].min()],
        "turn": float(np.abs(wrap_angle(plan.headings - H)).max()),
        "plan_status": plan.status,
        "log_objective": plan.log_objective,
        "t_estimate": times[0],
        "t_plan": times[1],
    }


def run_episode(scenario: Scenario, policy: str | Policy, *, rng: np.random.Generator) -> Episode:
    """Run one closed-loop episode; pure (all randomness from ``rng``, no I/O).

    Each step (module docstring) is one call per role: the fix, the tracker
    (:func:`tdoa.tracker.track_step`), the policy, the UAVs' move (eq 50) and the recorder.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator; got {rng!r}")
    policy = make_policy(policy, scenario)
    n, cfg = scenario.n_steps, scenario.planner
    # n + 1 states: the last step's waypoints x(n+1) are checked against the emitter at step n + 1
    truth = emitter_trajectory(
        np.array(scenario.emitter_start), n + 1, cfg.T, accel_std=scenario.emitter_accel_std, rng=rng
    )
    truth = truth[:, [0, 2]]
    X = scenario.start_positions
    H = np.full(scenario.M, scenario.heading_start)
    tracker = Tracker()
    keep = np.zeros((0, 2))  # keep-out hypotheses (tdoa.keepout)
    history = collections.deque(maxlen=WINDOW - 1)  # the snapshots before step k (z, sensors), for tdoa.keepout
    rows = []
    for k in range(1, n + 1):
        x_true = truth[k - 1]
        z = draw_tdoa(X, x_true, scenario.noise, scenario.ref, rng)
        t0 = time.perf_counter()
        fix = _fix(scenario, z, X, tracker)
        step = track_step(tracker, fix, z, X, scenario)
        track = step.tracker.track
        shift = cfg.T * track.x[1::2] if track is not None and track.x.shape[0] == 4 else None
        keep = update_keep_out(keep, fix, z, X, step.tracker, scenario, history, shift)
        history.append((z, X))
        t1 = time.perf_counter()
        plan = _plan(policy, k, X, H, step.tracker, scenario, keep)
        t2 = time.perf_counter()
        X_next = step_uavs(X, plan.headings, cfg.v0, cfg.T)
        x_true_next = truth[k]
        rows.append(_record(k, X, H, X_next, x_true, x_true_next, fix, step, plan, scenario, (t1 - t0, t2 - t1)))
        X, H, tracker = X_next, plan.headings, step.tracker
        track = tracker.track
        if keep.shape[0] and track is not None and track.x.shape[0] == 4:  # hypotheses move with the track
            keep = keep + cfg.T * track.x[1::2]
    return Episode(**{key: np.array([row[key] for row in rows]) for key in Episode.__dataclass_fields__})


#: Columns of the tidy Monte Carlo frame, in order (``{i}`` runs over the M UAVs).
COLUMNS = (
    "study policy M run step t x_true y_true x_hat y_hat err x_fix y_fix fix_err crlb_trace "
    "crlb_trace_j1 crlb_trace_est crlb_trace_track P_trace P_xx P_xy P_yy nees nis fim_eig_min fim_eig_max "
    "margin_g1 margin_g2 margin_g3 margin_g4 "
    "margin_g1_true margin_g2_true max_turn "
    "fix_status ekf_status plan_status log_objective t_estimate_s t_plan_s"
).split()


def episode_frame(ep: Episode, *, scenario: Scenario, study: str, policy: str, run: int) -> pd.DataFrame:
    """One row per step of an episode, columns :data:`COLUMNS` then ``x_uav{i}, y_uav{i}, heading_uav{i}``.

    ``crlb_trace_track`` is the trace of the track bound at the truth (:mod:`tdoa.track_bound`: all snapshots
    1..k of the episode, the scenario's noise and true emitter motion); ``crlb_trace`` is one snapshot's.
    """
    n, M = ep.uav.shape[:2]
    data = {
        "study": np.full(n, study),
        "policy": np.full(n, policy),
        "M": np.full(n, M),
        "run": np.full(n, run),
        "step": np.arange(1, n + 1),
        "t": ep.t,
        "x_true": ep.truth[:, 0],
        "y_true": ep.truth[:, 1],
        "x_hat": ep.ekf_mean[:, 0],
        "y_hat": ep.ekf_mean[:, 1],
        "err": np.hypot(*(ep.ekf_mean - ep.truth).T),
        "x_fix": ep.fix[:, 0],
        "y_fix": ep.fix[:, 1],
        "fix_err": np.hypot(*(ep.fix - ep.truth).T),
        "crlb_trace": ep.crlb_true,
        "crlb_trace_j1": ep.crlb_true_j1,
        "crlb_trace_est": ep.crlb_est,
        "crlb_trace_track": scenario_track_bound(scenario, ep.uav, ep.truth),
        "P_trace": np.trace(ep.ekf_cov, axis1=1, axis2=2),
        "P_xx": ep.ekf_cov[:, 0, 0],
        "P_xy": ep.ekf_cov[:, 0, 1],
        "P_yy": ep.ekf_cov[:, 1, 1],
        "nees": ep.nees,
        "nis": ep.nis,
        "fim_eig_min": ep.fim_eig[:, 0],
        "fim_eig_max": ep.fim_eig[:, 1],
        "margin_g1": ep.margins[:, 0],
        "margin_g2": ep.margins[:, 1],
        "margin_g3": ep.margins[:, 2],
        "margin_g4": ep.margins[:, 3],
        "margin_g1_true": ep.margins_true[:, 0],
        "margin_g2_true": ep.margins_true[:, 1],
        "max_turn": ep.turn,
        "fix_status": ep.fix_status,
        "ekf_status": ep.ekf_status,
        "plan_status": ep.plan_status,
        "log_objective": ep.log_objective,
        "t_estimate_s": ep.t_estimate,
        "t_plan_s": ep.t_plan,
    }
    for i in range(M):
        data[f"x_uav{i}"] = ep.uav[:, i, 0]
        data[f"y_uav{i}"] = ep.uav[:, i, 1]
        data[f"heading_uav{i}"] = ep.headings[:, i]
    return pd.DataFrame(data)


def _task(args) -> pd.DataFrame:
    scenario, policy, name, run, seed_seq, study = args
    # A policy may keep state between its steps (the trajectory planner's warm start): each episode of a
    # Monte Carlo plans with its own copy, so episodes that run at the same time (a thread pool) never
    # share one, and the result does not depend on the executor.
    ep = run_episode(scenario, copy.deepcopy(policy), rng=np.random.default_rng(seed_seq))
    return episode_frame(ep, scenario=scenario, study=study, policy=name, run=run)


def _progress(iterable: Iterable, total: int, enabled: bool, desc: str):
    if not (enabled and sys.stderr.isatty()):
        return iterable
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is a dependency
        return iterable
    return tqdm(iterable, total=total, desc=desc, unit="episode")


def run_monte_carlo(
    scenario: Scenario,
    policies: Sequence[str | Policy] = ("planned", "straight"),
    *,
    n_runs: int,
    seed: int,
    executor: Executor | str | None = None,
    progress: bool = True,
    study: str | None = None,
) -> pd.DataFrame:
    """Run ``n_runs`` episodes per policy; a tidy frame, one row per (policy, run, step).

    Run r of every policy uses the r-th child of ``SeedSequence(seed)`` (common random
    numbers across policies), so the frame is identical for any executor. ``executor``
    is ``None`` (local processes, one per core), ``"serial"``, or any
    ``concurrent.futures.Executor``. Columns: :data:`COLUMNS` plus per-UAV positions
    and headings.
    """
    n_runs = as_integer(n_runs, "n_runs", 1)
    seed = as_integer(seed, "seed", 0, what="a non-negative integer")
    if isinstance(policies, str) or not isinstance(policies, Sequence) or len(policies) == 0:
        raise ValueError(
            f"policies must be a non-empty sequence of policy names or Policy objects (e.g. ['planned']); "
            f"got {policies!r}"
        )
    if not (executor is None or executor == "serial" or callable(getattr(executor, "map", None))):
        raise ValueError(f"executor must be None, 'serial' or an executor with a map method; got {executor!r}")
    resolved = [make_policy(p, scenario) for p in policies]
    # A policy asked for by name keeps that name in the frame ("planned" is whichever planner the
    # scenario's configuration selects); a Policy object is named by its own ``name``.
    names = [p if isinstance(p, str) else p.name for p in policies]
    if len(set(names)) != len(names):
        raise ValueError(f"policies must have distinct names; got {names}")
    seeds = np.random.SeedSequence(int(seed)).spawn(n_runs)
    study = scenario.name if study is None else study
    pairs = list(zip(resolved, names, strict=True))
    tasks = [(scenario, p, name, r, seeds[r], study) for p, name in pairs for r in range(n_runs)]
    desc = f"{study}"
    if executor == "serial":
        frames = [_task(t) for t in _progress(tasks, len(tasks), progress, desc)]
    elif executor is None:  # local processes, one per core (orphan-safe workers, preloaded imports)
        with ProcessExecutor() as pool:
            frames = list(_progress(pool.map(_task, tasks), len(tasks), progress, desc))
    else:
        frames = list(_progress(executor.map(_task, tasks), len(tasks), progress, desc))
    df = pd.concat(frames, ignore_index=True)
    order = {name: i for i, name in enumerate(names)}
    df = df.sort_values(["policy", "run", "step"], key=lambda s: s.map(order) if s.name == "policy" else s)
    return df.reset_index(drop=True)
