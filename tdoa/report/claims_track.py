"""§5.2 rows on the default method's filter: consistent while it acquires, never losing the track, at its bound.

They read the Monte Carlo frame of ``distance_rule`` (policy ``suite``): the position NEES of the
filter, ``(x - x_hat)^T P^-1 (x - x_hat)`` per step (chi-square with 2 dof for a consistent
filter), the error against the filter's own covariance ``P_{k|k}`` (``P_trace``), and against the
track bound ``crlb_trace_track`` (:mod:`tdoa.track_bound`: what any estimator using every snapshot
so far could reach). The lost-track row also counts what an estimator at the track bound would do
under the same rule, with errors drawn by :func:`tdoa.track_bound.efficient_track_errors` on the
run's own geometry; the bound row (also for §5.4) compares the filter's RMSE with the bound.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..consistency import chi2_band
from ..fim import fim
from ..metrics import uav_columns
from ..track_bound import TrackModel, efficient_track_errors
from .bootstrap import bootstrap, combine, interval_verdict, median_of
from .claims_rules import (
    BOUND_RATIO,
    BOUND_WINDOWS,
    ORACLE_DRAWS,
    ORACLE_SEED,
    RULES,
    guarded_claim,
    not_run_claim,
    size_text,
)
from .data import StudyData
from .fmt import num
from .limits import policy_scenario
from .model import Claim

__all__ = ["ACQUIRE_STEPS", "LOST_ERROR", "LOST_STEPS", "NEES_BAND", "bound_claim", "consistency_claim",
           "is_lost", "longest_run", "lost_track_claim", "oracle_lost"]  # fmt: skip

#: The acquisition window of the NEES row (steps 2-30: the far field, where the filter starts).
ACQUIRE_STEPS = (2, 30)
#: chi-square(2) 95% band of one NEES value.
NEES_BAND = chi2_band(2, 0.95)
#: The lost-track rule: error above LOST_ERROR [m] for more than LOST_STEPS consecutive steps after step 30.
LOST_ERROR, LOST_STEPS, LOST_AFTER = 200.0, 10, 30
#: The consistent variant counts an error beyond max(LOST_ERROR, LOST_SIGMAS sqrt(tr P_k|k)).
LOST_SIGMAS = 3.0


def longest_run(flags: np.ndarray) -> int:
    """Length of the longest block of consecutive True values in ``flags`` (1-D bool)."""
    best = cur = 0
    for f in flags.tolist():
        cur = cur + 1 if f else 0
        best = max(best, cur)
    return best


def is_lost(err: np.ndarray, sigma: np.ndarray | float = 0.0) -> bool:
    """The lost-track rule for one run's errors [m] after step :data:`LOST_AFTER`: a block of more than
    :data:`LOST_STEPS` consecutive steps beyond max(:data:`LOST_ERROR`, :data:`LOST_SIGMAS` ``sigma``); ``sigma``
    0 is the literal rule, else a standard deviation per step [m] (the filter's, or the track bound's)."""
    return longest_run(err > np.maximum(LOST_ERROR, LOST_SIGMAS * np.asarray(sigma, dtype=float))) > LOST_STEPS


def _suite(sd: StudyData, key: str, where: str, statement: str, links, rule: str, column: str):
    """``(suite rows sorted by run and step, None)``, or ``(None, the "not run" row)`` when the study did not run or
    its frame has no suite rows with ``column``."""
    if not sd.ok:
        return None, not_run_claim(key, where, statement, sd, links, rule)
    g = sd.df[sd.df["policy"] == "suite"]
    if g.empty or column not in g.columns:
        return None, Claim(key, where, statement, f"no suite {column} in the results.", "not run", links, None, rule)
    return g.sort_values(["run", "step"]), None


@guarded_claim
def consistency_claim(sd: StudyData) -> Claim:
    key, where = "TRACK_NEES", "§5.2, filter consistency (this suite)"
    lo, hi = NEES_BAND
    a, b = ACQUIRE_STEPS
    statement = (
        f"The default method's filter is consistent while it acquires: the median NEES over steps {a}–{b} lies in "
        f"the χ²₂ 95% band [{lo:.2f}, {hi:.2f}]."
    )
    links = (("NEES", "#distance_rule_consistency"), ("test", "tests/test_closed_loop.py"))
    rule = RULES["nees"]
    g, missing = _suite(sd, key, where, statement, links, rule, "nees")
    if missing is not None:
        return missing
    w = g[(g["step"] >= a) & (g["step"] <= b)]
    iv = bootstrap(median_of, w.groupby("run")["nees"].median().fillna(np.inf).to_numpy(dtype=float))
    verdict = combine([interval_verdict(iv, lo, claimed="above"), interval_verdict(iv, hi, claimed="below")])
    measured = f"median over runs of each run's median NEES over steps {a}–{b}: {iv.text()} ({size_text(sd)})."
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))


def _geometry(r: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """``(sensors (n, M, 2), truth (n, 2))`` [m] of one run's rows, in step order."""
    S = np.stack([r[[x, y]].to_numpy(dtype=float) for x, y, _ in uav_columns(r)], axis=1)
    return S, r[["x_true", "y_true"]].to_numpy(dtype=float)


def oracle_lost(g: pd.DataFrame, scenario, *, n_draws: int = ORACLE_DRAWS, seed: int = ORACLE_SEED) -> np.ndarray:
    """Per run (sorted ids) the share of ``n_draws`` error records of an estimator at the track bound that the
    lost-track rule counts lost.

    The records are drawn on the run's own geometry (its UAV and emitter positions, the scenario's noise and true
    motion) by :func:`tdoa.track_bound.efficient_track_errors`, run r from ``default_rng([seed, r])``, so a run's
    draws do not depend on the other runs.
    """
    model = TrackModel.of(scenario)
    out = []
    for run, r in g.groupby("run", sort=True):
        r = r.sort_values("step")
        S, E = _geometry(r)
        e = efficient_track_errors(fim(S, E, scenario.noise), model, rng=np.random.default_rng([seed, int(run)]),
                                   n_draws=n_draws)  # fmt: skip
        err = np.hypot(e[..., 0], e[..., 1])
        err = np.where(np.isnan(err), np.inf, err)[:, r["step"].to_numpy() > LOST_AFTER]
        out.append(np.mean([is_lost(d) for d in err]))
    return np.array(out, dtype=float)


def _lost_counts(late: pd.DataFrame) -> tuple[int, int, int]:
    """Runs lost after :data:`LOST_AFTER` (rows of one policy): by the literal rule, against the filter's own
    covariance, and against the track bound (0 without a ``crlb_trace_track`` column)."""
    literal = consistent = physical = 0
    for _, r in late.groupby("run"):
        err = r["err"].to_numpy(dtype=float)
        err = np.where(np.isfinite(err), err, np.inf)
        sd_p = np.sqrt(np.nan_to_num(r["P_trace"].to_numpy(dtype=float), nan=0.0).clip(min=0.0))  # no track: 0
        literal += is_lost(err)
        consistent += is_lost(err, sd_p)
        if "crlb_trace_track" in r:
            physical += is_lost(err, np.sqrt(r["crlb_trace_track"].to_numpy(dtype=float)))
    return literal, consistent, physical


def _no_fan_text(sd: StudyData) -> str:
    """The lost-track counts of the ``no_fan`` arm (the default method without its far-field transit), if it ran,
    as a clause of the row's first sentence (the one the across-seeds row keeps for every seed)."""
    g = sd.df[sd.df["policy"] == "no_fan"]
    if g.empty or "P_trace" not in g.columns:
        return ""
    g = g.sort_values(["run", "step"])
    literal, _, _ = _lost_counts(g[g["step"] > LOST_AFTER])
    oracle = bootstrap(_expected_count, oracle_lost(g, policy_scenario(sd, "no_fan")))
    return (
        f"; without the far-field fan transit (the no_fan arm: PlannerConfig(transit=None), the trajectory planner "
        f"from the first step) the method loses {literal} of {int(g['run'].nunique())} runs by the literal rule, "
        f"where an estimator at the track bound on those paths would lose {oracle.text()}"
    )


def _expected_count(share: np.ndarray, axis: int = -1) -> np.ndarray:
    return share.sum(axis=axis)


@guarded_claim
def lost_track_claim(sd: StudyData) -> Claim:
    key, where = "TRACK_LOST", "§5.2, lost tracks (this suite)"
    statement = (
        f"The default method never loses the track: after step {LOST_AFTER} no run's error exceeds "
        f"{LOST_ERROR:g} m for more than {LOST_STEPS} consecutive steps."
    )
    links = (("error", "#distance_rule_rmse"), ("NEES", "#distance_rule_consistency"))
    rule = RULES["lost"]
    g, missing = _suite(sd, key, where, statement, links, rule, "P_trace")
    if missing is not None:
        return missing
    late = g[g["step"] > LOST_AFTER]
    literal, consistent, physical = _lost_counts(late)
    runs = int(late["run"].nunique())
    at = late[late["step"] == LOST_AFTER + 10]
    sd_at = float(np.sqrt(at["P_trace"].median())) if not at.empty else float("nan")
    verdict = "holds" if literal == 0 else "differs"
    oracle = bootstrap(_expected_count, oracle_lost(g, policy_scenario(sd, "suite")))
    if "crlb_trace_track" in g:
        first = g[g["step"].isin([LOST_AFTER + 1, LOST_AFTER + 21])].groupby("step")["crlb_trace_track"].median()
        bound = (
            f" against the track bound (error beyond max({LOST_ERROR:g} m, {LOST_SIGMAS:g} √tr B_k)) {physical} of "
            f"{runs}; the median √tr B_k at steps {LOST_AFTER + 1} / {LOST_AFTER + 21} is "
            f"{' / '.join(num(np.sqrt(v)) for v in first.to_numpy())} m"
        )
    else:
        bound = " against the track bound not counted (the frame has no crlb_trace_track column)"
    measured = (
        f"{literal} of {runs} runs above {LOST_ERROR:g} m for more than {LOST_STEPS} steps; an estimator at the "
        f"track bound (any estimator fusing every snapshot so far) would count "
        f"{oracle.text()} runs lost by the same rule ({ORACLE_DRAWS} error records per run on the run's own "
        f"geometry, seed {ORACLE_SEED}){_no_fan_text(sd)}. Against the filter's own covariance (error beyond "
        f"max({LOST_ERROR:g} m, {LOST_SIGMAS:g} √tr P)) {consistent} of {runs};{bound}. The filter's median √tr P "
        f"at step {LOST_AFTER + 10} is {num(sd_at)} m ({size_text(sd)})."
    )
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))


def _rmse_ratio(sse: np.ndarray, bsum: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.sqrt(sse.sum(axis=axis) / bsum.sum(axis=axis))


@guarded_claim
def bound_claim(sd: StudyData, key: str = "TRACK_BOUND", where: str = "§5.2, filter against the track bound (this "
                "suite)") -> Claim:  # fmt: skip
    """The default method's filter RMSE over runs against √(mean track bound), per window of :data:`BOUND_WINDOWS`."""
    spans = ", ".join(f"{a}–{b}" for a, b in BOUND_WINDOWS)
    statement = (
        f"The default method's filter reaches the track bound from the far field: over runs its RMSE is within "
        f"{BOUND_RATIO:g}× √(mean tr B_k), the bound of any estimator fusing every snapshot so far, in steps {spans}."
    )
    links = (("error", f"#{sd.name}_rmse"), ("test", "tests/test_track_bound.py"))
    g, missing = _suite(sd, key, where, statement, links, RULES["bound"], "crlb_trace_track")
    if missing is not None:
        return missing
    K = int(g["step"].max())
    parts, verdicts = [], []
    for a, b in BOUND_WINDOWS:
        b = min(b, K)
        if a > b:
            continue
        w = g[(g["step"] >= a) & (g["step"] <= b)]
        err = w["err"].to_numpy(dtype=float)
        sse = pd.Series(np.where(np.isnan(err), np.inf, err) ** 2, index=w.index).groupby(w["run"]).sum()
        bsum = w.groupby("run")["crlb_trace_track"].sum().reindex(sse.index)
        iv = bootstrap(_rmse_ratio, sse.to_numpy(), bsum.to_numpy())
        verdicts.append(interval_verdict(iv, BOUND_RATIO, claimed="below"))
        n = len(w)
        parts.append(f"steps {a}–{b}: {iv.text()} (RMSE {num(np.sqrt(sse.sum() / n))} m, "
                     f"√ mean bound {num(np.sqrt(bsum.sum() / n))} m)")  # fmt: skip
    measured = f"RMSE over runs / √(mean tr B_k), {'; '.join(parts)} ({size_text(sd)})."
    return Claim(key, where, statement, measured, combine(verdicts), links, sd.runs, RULES["bound"], (sd.seed,))
