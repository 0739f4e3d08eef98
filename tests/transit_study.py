"""Measurements behind docs/planner.md's far-field transit section (not collected by pytest).

``python -m tests.transit_study bound``: the best fan path found with the emitter known. Each UAV turns at u_max
from the Table 1 start onto a constant heading and holds it; the four headings minimise the mean log tr of the
track bound over steps 31-50 (Nelder-Mead from 40 random starts, pair limits and R_l kept by a penalty over the
60 steps the path is flown). Prints sqrt tr B at steps 31 / 41 / 51 and the share of 4000 error records of an
estimator at that bound that issue 13's literal rule counts lost within steps 31-60 (two draw seeds).

``python -m tests.transit_study arms RUNS SEEDS [ARMS [CASE]]``: the default method with and without the fan, and
the fan's angle and hand-over varied, RUNS closed-loop runs per arm at each seed of SEEDS (comma-separated; run r
of seed s draws from ``default_rng([s, r])``, every arm the same). ARMS: comma-separated ``no_fan`` (no transit:
the trajectory planner from the first step), ``ANGLE_DEG/RTOL`` (the default method for a static emitter is
40/0.03) or ``ANGLE_DEG/RTOL/SLACK`` (:class:`ArrivalFan`, measured and not taken; default: no_fan, 40/0.03,
50/0.03, 60/0.03, 40/0.02); CASE: ``M4`` (default), ``M3``, ``M5``
(``paper_scenario(M)``) or ``cv`` (the moving emitter of §5.4). Prints per arm and seed the runs lost by the
literal rule and the expected count of an estimator at the track bound on the same paths (20 error records per
run, as the report draws them), the filter's RMSE over steps 36-46, medians over runs of the first step with
tr CRLB <= 1.2x the UAA limit (400/M m^2), tr CRLB at step 150, the error over steps 31-150 and the NEES over
steps 2-30, sqrt tr B at steps 31 / 41 / 51, and the steps inside R_l.

``python -m tests.transit_study globalml RUNS SEED [ARMS [CASE]]``: whether the filter's far-field error is its own or
the data's. Each run is flown as in ``arms``, keeping every snapshot; at steps 36 / 41 / 46 the global maximum of the
summed likelihood of all snapshots so far (``tests.test_accumulated.summed_likelihood_optimum``: a polar grid to
``max_fix_range`` about the swarm's centroid, then BFGS) is compared with the filter's estimate. Prints per arm
and step the RMSE of both and sqrt(mean tr B), and the largest and median amount by which the summed -log likelihood
at the filter's estimate exceeds the global maximum's.
"""

from __future__ import annotations

import math
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd
from scipy.optimize import minimize

from tdoa.dynamics import step_uavs, wrap_angle
from tdoa.estimators.likelihood import accumulated_nll
from tdoa.fim import fim
from tdoa.planner import FanTransit, TrajectoryPlanner, formation_time, margins
from tdoa.report.claims_track import LOST_AFTER, is_lost
from tdoa.scenario import paper_scenario, replace_planner
from tdoa.simulate import run_episode
from tdoa.track_bound import TrackModel, efficient_track_errors, scenario_track_bound

from .test_accumulated import episode_with_snapshots, summed_likelihood_optimum

SC = paper_scenario()
STEPS = (31, 41, 51)


def fan_path(headings: np.ndarray, n: int) -> np.ndarray:
    """UAV waypoints (n, M, 2): from the start, each UAV turns at u_max onto ``headings[i]`` and holds it."""
    cfg = SC.planner
    X, H = np.array(SC.start_positions, dtype=float), np.full(SC.M, SC.heading_start)
    out = []
    for _ in range(n):
        out.append(X.copy())
        H = H + np.clip(wrap_angle(headings - H), -cfg.u_max, cfg.u_max)
        X = X + cfg.step_length * np.stack([np.cos(H), np.sin(H)], axis=-1)
    return np.array(out)


def _penalty(P: np.ndarray) -> float:
    g = margins(P, np.zeros(2), SC.planner)
    return float(sum(np.sum(np.minimum(g[k], 0.0) ** 2) for k in ("range_low", "comm", "collision")))


def _objective(headings: np.ndarray) -> float:
    P = fan_path(headings, 60)
    b = scenario_track_bound(SC, P, np.zeros((60, 2)))
    return float(np.mean(np.log(b[30:50])) + 1e-3 * _penalty(P))


def lost_share(P: np.ndarray, seed: int, draws: int = 4000) -> float:
    """Share of ``draws`` error records at the track bound along ``P`` (static emitter at the origin) lost after
    step 30 (within ``P``'s steps)."""
    J = fim(P, np.zeros((P.shape[0], 2)), SC.noise)
    e = efficient_track_errors(J, TrackModel.of(SC), rng=np.random.default_rng(seed), n_draws=draws)
    err = np.hypot(e[..., 0], e[..., 1])
    err = np.where(np.isnan(err), np.inf, err)[:, LOST_AFTER:]
    return float(np.mean([is_lost(d) for d in err]))


def bound() -> None:
    bearing = math.atan2(-SC.start_positions[:, 1].mean(), -SC.start_positions[:, 0].mean())
    rng = np.random.default_rng(0)
    best = None
    for _ in range(40):
        r = minimize(_objective, bearing + rng.uniform(-1.5, 1.5, SC.M), method="Nelder-Mead",
                     options={"maxiter": 2000, "xatol": 1e-4, "fatol": 1e-6})  # fmt: skip
        best = r if best is None or r.fun < best.fun else best
    P = fan_path(best.x, 60)  # held beyond step 60 the headings would take the UAVs through R_l
    b = scenario_track_bound(SC, P, np.zeros((60, 2)))
    print("headings off the bearing [deg]:", np.round(np.rad2deg(wrap_angle(best.x - bearing)), 1))
    print("sqrt tr B at steps", STEPS, ":", [round(math.sqrt(b[k - 1])) for k in STEPS], "m; penalty", _penalty(P))
    print("lost share at the bound, steps 31-60 (4000 records, seeds 0, 1):", lost_share(P, 0), lost_share(P, 1))


def _arm(name: str, case: str):
    M, emitter = (4, "cv") if case == "cv" else (int(case[1:]), "static")
    sc = paper_scenario(M, emitter=emitter)
    if name == "no_fan":  # the trajectory planner from the first step (the default for a moving emitter)
        return replace_planner(sc, transit=None)
    angle, rtol = (float(v) for v in name.split("/")[:2])
    return replace_planner(sc, transit="fan", transit_angle=math.radians(angle), transit_rtol=rtol)


class ArrivalFan:
    """A variant measured and not taken (docs/planner.md): the fan (``fan``, a :class:`FanTransit`) also hands over
    once it has delayed the formation-time bound about the estimate by more than ``slack`` steps, against a shadow
    swarm that pursues the estimate (turning at u_max) from the first step."""

    name = "arrival_fan"

    def __init__(self, fan: FanTransit, slack: float):
        self.fan, self.slack, self._shadow = fan, slack, None

    def plan(self, state):
        if not self.fan.handed_over:
            cfg, est = self.fan.config, np.asarray(state.estimate, dtype=float)
            X, H = np.asarray(state.positions, dtype=float), np.asarray(state.headings, dtype=float)
            if self._shadow is None:
                self._shadow = (X.copy(), H.copy())
            else:
                Xs, Hs = self._shadow
                to = np.arctan2(est[1] - Xs[:, 1], est[0] - Xs[:, 0])
                Hs = wrap_angle(Hs + np.clip(wrap_angle(to - Hs), -cfg.u_max, cfg.u_max))
                self._shadow = (step_uavs(Xs, Hs, cfg.v0, cfg.T), Hs)
            Xs, Hs = self._shadow
            if formation_time(X, H, est, cfg).steps - formation_time(Xs, Hs, est, cfg).steps > self.slack:
                self.fan.handed_over = True
        return self.fan.plan(state)


def _policy(name: str, sc):
    """``"planned"``, or for an arm ``ANGLE/RTOL/SLACK`` the arrival-aware variant of the fan."""
    parts = name.split("/")
    return (
        ArrivalFan(FanTransit(sc.planner, TrajectoryPlanner(sc.planner)), float(parts[2]))
        if len(parts) == 3
        else "planned"
    )


def _one(job: tuple[str, str, int, int]) -> dict:
    name, case, seed, run = job
    sc = _arm(name, case)
    ep = run_episode(sc, _policy(name, sc), rng=np.random.default_rng([seed, run]))
    err = np.hypot(*(ep.ekf_mean - ep.truth).T)
    b = scenario_track_bound(sc, ep.uav, ep.truth)
    below = np.flatnonzero(ep.crlb_true <= 1.2 * 400.0 / sc.M)  # 1.2x the UAA limit on R_l = 1 km
    lost = is_lost(np.where(np.isfinite(err), err, np.inf)[LOST_AFTER:])
    # an estimator at the track bound on this path: 20 error records, as the report's oracle_lost draws them
    e = efficient_track_errors(fim(ep.uav, ep.truth, sc.noise), TrackModel.of(sc),
                               rng=np.random.default_rng([13, run]), n_draws=20)  # fmt: skip
    e = np.hypot(e[..., 0], e[..., 1])
    at_bound = float(np.mean([is_lost(d) for d in np.where(np.isnan(e), np.inf, e)[:, LOST_AFTER:]]))
    return {"arm": name, "seed": seed, "run": run, "lost": lost, "lost_at_bound": at_bound,
            "sse_36_46": float(np.sum(err[35:46] ** 2)),
            "first_1.2x": int(below[0]) + 1 if below.size else np.nan, "crlb_150": ep.crlb_true[-1],
            "err_31_150": float(np.median(err[LOST_AFTER:])), "nees_2_30": float(np.nanmedian(ep.nees[1:30])),
            **{f"b{k}": math.sqrt(b[k - 1]) for k in STEPS},
            "inside_R_l": int((margins(ep.uav, ep.truth, sc.planner)["range_low"] < 0).any(axis=-1).sum())}  # fmt: skip


def arms(runs: int, seeds: list[int], names: list[str], case: str) -> None:
    jobs = [(a, case, s, r) for s in seeds for a in names for r in range(runs)]
    with ProcessPoolExecutor(2) as ex:
        df = pd.DataFrame(list(ex.map(_one, jobs, chunksize=4)))
    agg = {"lost": "sum", "lost_at_bound": "sum", "sse_36_46": "sum", "first_1.2x": "median", "crlb_150": "median",
           "err_31_150": "median", "nees_2_30": "median",
           **{f"b{k}": "median" for k in STEPS}, "inside_R_l": "sum"}  # fmt: skip
    out = df.groupby(["arm", "seed"], sort=False).agg(agg)
    out["sse_36_46"] = np.sqrt(out["sse_36_46"] / (11 * runs))  # the filter's RMSE over steps 36-46 and runs
    print(out.rename(columns={"sse_36_46": "rmse_36_46"}).round(2).to_string())


GLOBAL_STEPS = (36, 41, 46)


def _global(job: tuple[str, str, int, int]) -> list[dict]:
    name, case, seed, run = job
    sc = _arm(name, case)
    ep, Z, S = episode_with_snapshots(sc, np.random.default_rng([seed, run]))
    b = scenario_track_bound(sc, ep.uav, ep.truth)
    rows = []
    for k in GLOBAL_STEPS:
        best, l_best = summed_likelihood_optimum(Z[:k], S[:k], S[k - 1].mean(axis=0), sc.max_fix_range)
        l_filter = accumulated_nll(Z[:k], S[:k], sc.noise, sc.ref, ep.ekf_mean[k - 1])
        rows.append({"arm": name, "step": k, "run": run,
                     "err_global": math.hypot(*(best - ep.truth[k - 1])),
                     "err_filter": math.hypot(*(ep.ekf_mean[k - 1] - ep.truth[k - 1])), "tr_b": b[k - 1],
                     "nll_gap": l_filter - l_best})  # fmt: skip
    return rows


def global_ml(runs: int, seed: int, names: list[str], case: str) -> None:
    jobs = [(a, case, seed, r) for a in names for r in range(runs)]
    with ProcessPoolExecutor(2) as ex:
        df = pd.DataFrame([row for rows in ex.map(_global, jobs) for row in rows])
    rms = lambda v: math.sqrt(float(np.mean(np.square(v))))  # noqa: E731
    out = df.groupby(["arm", "step"], sort=False).agg(
        rmse_global=("err_global", rms), rmse_filter=("err_filter", rms),
        sqrt_mean_tr_b=("tr_b", lambda v: math.sqrt(float(np.mean(v)))),
        nll_gap_max=("nll_gap", "max"), nll_gap_median=("nll_gap", "median"))  # fmt: skip
    print(out.round(4).to_string())


if __name__ == "__main__":
    if sys.argv[1:2] == ["bound"]:
        bound()
    elif sys.argv[1:2] == ["arms"] and len(sys.argv) in (4, 5, 6):
        default = "no_fan,40/0.03,50/0.03,60/0.03,40/0.02"
        names = (sys.argv[4] if len(sys.argv) >= 5 else default).split(",")
        arms(
            int(sys.argv[2]),
            [int(s) for s in sys.argv[3].split(",")],
            names,
            sys.argv[5] if len(sys.argv) == 6 else "M4",
        )
    elif sys.argv[1:2] == ["globalml"] and len(sys.argv) in (4, 5, 6):
        global_ml(
            int(sys.argv[2]),
            int(sys.argv[3]),
            (sys.argv[4] if len(sys.argv) >= 5 else "no_fan,40/0.03").split(","),
            sys.argv[5] if len(sys.argv) == 6 else "M4",
        )
    else:
        sys.exit(__doc__)
