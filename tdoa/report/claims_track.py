"""§5.2 rows on the default method's filter: consistent while it acquires, and never losing the track.

Both read the Monte Carlo frame of ``distance_rule`` (policy ``suite``): the position NEES of the
filter, ``(x - x_hat)^T P^-1 (x - x_hat)`` per step (chi-square with 2 dof for a consistent
filter), and the error against the filter's own covariance ``P_{k|k}`` (``P_trace``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import scipy.stats

from .bootstrap import bootstrap, median_of
from .claims_rules import RULES, guarded_claim, not_run_claim, size_text
from .data import StudyData
from .fmt import num
from .model import Claim

__all__ = ["ACQUIRE_STEPS", "LOST_ERROR", "LOST_STEPS", "NEES_BAND", "consistency_claim", "lost_track_claim",
           "longest_run"]  # fmt: skip

#: The acquisition window of the NEES row (steps 2-30: the far field, where the filter starts).
ACQUIRE_STEPS = (2, 30)
#: chi-square(2) 95% band of one NEES value.
NEES_BAND = (float(scipy.stats.chi2.ppf(0.025, 2)), float(scipy.stats.chi2.ppf(0.975, 2)))
#: Issue 13's lost track: error above LOST_ERROR [m] for more than LOST_STEPS consecutive steps after step 30.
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


def _suite(sd: StudyData) -> pd.DataFrame:
    return sd.df[sd.df["policy"] == "suite"].sort_values(["run", "step"])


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
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    g = _suite(sd)
    if g.empty or "nees" not in g.columns:
        return Claim(key, where, statement, "no suite NEES in the results.", "not run", links, None, rule)
    w = g[(g["step"] >= a) & (g["step"] <= b)]
    per_run = w.groupby("run")["nees"].median().fillna(np.inf).to_numpy(dtype=float)
    iv = bootstrap(median_of, per_run)
    if lo < iv.lo and iv.hi < hi:
        verdict = "holds"
    elif iv.hi < lo or iv.lo > hi:
        verdict = "differs"
    else:
        verdict = "inconclusive"
    measured = (f"median over runs of each run's median NEES over steps {a}–{b}: {num(iv.value)} "
                f"[{num(iv.lo)}, {num(iv.hi)}] ({size_text(sd)}).")  # fmt: skip
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))


@guarded_claim
def lost_track_claim(sd: StudyData) -> Claim:
    key, where = "TRACK_LOST", "§5.2, lost tracks (this suite)"
    statement = (
        f"The default method never loses the track: after step {LOST_AFTER} no run's error exceeds "
        f"{LOST_ERROR:g} m for more than {LOST_STEPS} consecutive steps."
    )
    links = (("error", "#distance_rule_rmse"), ("NEES", "#distance_rule_consistency"))
    rule = RULES["lost"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    g = _suite(sd)
    if g.empty or "P_trace" not in g.columns:
        return Claim(key, where, statement, "no suite filter covariance in the results.", "not run", links, None, rule)
    late = g[g["step"] > LOST_AFTER]
    literal = consistent = 0
    for _, r in late.groupby("run"):
        err = r["err"].to_numpy(dtype=float)
        err = np.where(np.isfinite(err), err, np.inf)
        sd_p = np.sqrt(np.maximum(r["P_trace"].to_numpy(dtype=float), 0.0))
        literal += longest_run(err > LOST_ERROR) > LOST_STEPS
        consistent += longest_run(err > np.maximum(LOST_ERROR, LOST_SIGMAS * np.nan_to_num(sd_p, nan=0.0))) > LOST_STEPS
    runs = int(late["run"].nunique())
    at = late[late["step"] == LOST_AFTER + 10]
    sd_at = float(np.sqrt(at["P_trace"].median())) if not at.empty else float("nan")
    verdict = "holds" if literal == 0 else "differs"
    measured = (
        f"{literal} of {runs} runs above {LOST_ERROR:g} m for more than {LOST_STEPS} steps; against the filter's own "
        f"covariance (error beyond max({LOST_ERROR:g} m, {LOST_SIGMAS:g} √tr P)) {consistent} of {runs}. The filter's "
        f"median √tr P at step {LOST_AFTER + 10} is {num(sd_at)} m ({size_text(sd)})."
    )
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))
