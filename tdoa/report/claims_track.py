"""§5.2 rows on the default method's filter: consistent while it acquires, and never losing the track.

Both read the Monte Carlo frame of ``distance_rule`` (policy ``suite``): the position NEES of the
filter, ``(x - x_hat)^T P^-1 (x - x_hat)`` per step (chi-square with 2 dof for a consistent
filter), and the error against the filter's own covariance ``P_{k|k}`` (``P_trace``).
"""

from __future__ import annotations

import numpy as np

from ..consistency import chi2_band
from .bootstrap import bootstrap, combine, interval_verdict, median_of
from .claims_rules import RULES, guarded_claim, not_run_claim, size_text
from .data import StudyData
from .fmt import num
from .model import Claim

__all__ = ["ACQUIRE_STEPS", "LOST_ERROR", "LOST_STEPS", "NEES_BAND", "consistency_claim", "lost_track_claim",
           "longest_run"]  # fmt: skip

#: The acquisition window of the NEES row (steps 2-30: the far field, where the filter starts).
ACQUIRE_STEPS = (2, 30)
#: chi-square(2) 95% band of one NEES value.
NEES_BAND = chi2_band(2, 0.95)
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
    literal = consistent = 0
    for _, r in late.groupby("run"):
        err = r["err"].to_numpy(dtype=float)
        err = np.where(np.isfinite(err), err, np.inf)
        sd_p = np.sqrt(np.nan_to_num(r["P_trace"].to_numpy(dtype=float), nan=0.0).clip(min=0.0))  # no track: 0
        literal += longest_run(err > LOST_ERROR) > LOST_STEPS
        consistent += longest_run(err > np.maximum(LOST_ERROR, LOST_SIGMAS * sd_p)) > LOST_STEPS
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
