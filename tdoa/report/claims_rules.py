"""The rules of the §5 claims (thresholds, windows, the rule texts) and the per-run reductions they share.

Used by :mod:`tdoa.report.claims_sim`; ``docs/math.md`` (§9) says how the report decides.
"""

from __future__ import annotations

import functools

import numpy as np
import pandas as pd

from ..metrics import ORBIT_BAND, ORBIT_SWEEP_DEG, ORBIT_WINDOW
from .data import StudyData
from .model import Claim

__all__ = [
    "DROP_RANGE",
    "FORMATION_MARGIN",
    "FORMATION_SLACK",
    "LATE_WINDOW",
    "LIMIT_MARGIN",
    "BOUND_RATIO",
    "BOUND_WINDOWS",
    "ORACLE_DRAWS",
    "ORACLE_SEED",
    "ORBIT_T",
    "RULES",
    "SWARM_LIMIT_MARGIN",
    "TRACK_WINDOW",
    "common_runs",
    "guarded_claim",
    "late_std",
    "not_run_claim",
    "size_text",
    "window_medians",
]

#: The physical-limit row holds if the median tr CRLB of the default method at the last step is at most
#: this multiple of the UAA-on-R_l bound (100 m² for the Table 1 noise, M = 4).
LIMIT_MARGIN = 1.1
#: The formation row: a run "reaches the limit" at the first step with tr CRLB <= FORMATION_MARGIN x the UAA bound;
#: it holds if the median such step is at most FORMATION_SLACK steps after the formation-time bound (the issue's aim).
FORMATION_MARGIN = 1.2
FORMATION_SLACK = 20
#: The swarm-size limit row: the default method's median tr CRLB at step K within this multiple of the UAA bound, per M.
SWARM_LIMIT_MARGIN = 1.1
DROP_RANGE = (5, 20)  # "after the 10th time step": the step of the sharp drop, accepted range
ORBIT_T = (48.0, 78.0)  # "at about t = 63 s": ±15 s

#: The track-bound row: step windows (inclusive, cut at K; the bound falls ~1000x over steps 31-150, so a window
#: spans at most a factor ~30 of it and its sums are not decided by its first steps alone) and the ratio
#: RMSE / √(mean track bound) below which a filter counts as at the bound. 1.2 in RMSE is 1.44 in MSE, and the 95%
#: interval of an RMSE over 50 runs is about ±10%, so a smaller margin could not be told from 1 while a filter
#: 1.5× off is clearly not at it.
BOUND_WINDOWS = ((31, 50), (51, 70), (71, 100), (101, 150))
BOUND_RATIO = 1.2
#: The lost-track row's estimator at the track bound: error records per run and the root seed of their draws.
ORACLE_DRAWS, ORACLE_SEED = 20, 13

#: Windows as fractions of the episode length K: the tracking window (k > K/5: after the first fix and the
#: filter's start-up, including the approach, where the paths differ most) for "localises better" claims;
#: the late window (k > K/2, the steady state) for "lower and stable" claims.
TRACK_WINDOW = 0.2
LATE_WINDOW = 0.5
_TRACK = "per run: median of err over the tracking window k > K/5 (a run with no track there counts as +∞)"
_LATE = "per run: median of err over the late window k > K/2 (a run with no track there counts as +∞)"
RULES = {
    "beats": f"{_TRACK}; ratio = median over runs (planned) / median over runs (straight), paired bootstrap over "
    "run ids (common random numbers). holds if the 95% CI of the ratio is below 1; differs if above 1; else "
    "inconclusive. Late RMSE and lost tracks are shown, not decided on (lost tracks dominate an RMSE).",
    "spread": "S_1(k) = |Σ_i exp(jθ_i(k))|/M per run (θ_i the bearing of the true emitter from UAV i). holds if the "
    "95% CIs of median(S_1(K) − S_1(1)) (planned) and of median S_1(K) planned − median S_1(K) straight (paired) "
    "are both below 0; differs if either is above 0; else inconclusive.",
    "drop": "per step the median over planned runs of err; k_drop = first step where it is ≤ 10% of its value at "
    f"the first step with a track; CI by resampling runs. holds if the 95% CI of k_drop lies in "
    f"[{DROP_RANGE[0]}, {DROP_RANGE[1]}]; differs if it lies wholly outside; else inconclusive.",
    "orbit": f"orbit onset of a UAV = first t from which, for {ORBIT_WINDOW} consecutive steps, its true range stays "
    f"in [{ORBIT_BAND[0]}, {ORBIT_BAND[1]}]·R_l and its bearing sweeps ≥ {ORBIT_SWEEP_DEG:g}°. holds if the 95% CI "
    "of the share of planned runs in which UAV1 orbits lies above 0.5 and that of UAV1's median onset inside "
    f"[{ORBIT_T[0]:g}, {ORBIT_T[1]:g}] s; false if no UAV orbits in any run; differs if a CI lies wholly on the "
    "wrong side; else inconclusive.",
    "ablation": f"{_TRACK}; ratio = median over runs (planned, J1 + J2 objective) / median (planned_j1, J1 "
    "objective), paired bootstrap. holds if the 95% CI is below 1; differs if above 1; else inconclusive.",
    "limit": "per run: tr CRLB (J1 + J2, at the true emitter) at the last step K of suite (this suite's "
    "default method); bound = tr CRLB of a UAA of M on R_l with the study's noise model. holds if the 95% CI of the "
    f"median over runs is ≤ {LIMIT_MARGIN:g} × bound; differs if its lower end is above; else inconclusive.",
    "formation": "per run: k* = first step at which tr CRLB (J1 + J2, at the true emitter) of suite is ≤ "
    f"{FORMATION_MARGIN:g} × the UAA-on-R_l bound (a run that never reaches it counts as k* = K + 1); k_f = 1 + "
    "formation_time(start positions, start headings, emitter, planner).steps, the first step at which a UAA on R_l "
    "can exist. holds if the 95% CI of median(k*) − k_f is ≤ "
    f"{FORMATION_SLACK} steps; differs if its lower end is above {FORMATION_SLACK}; else inconclusive.",
    "swarm_limit": "per run and M: tr CRLB (J1 + J2, at the true emitter) at the last step K of suite; bound(M) = "
    "tr CRLB of a UAA of M on R_l with the study's noise model (≈ 400/M m² for Table 1's). holds if for every M the "
    f"95% CI of the median over runs is ≤ {SWARM_LIMIT_MARGIN:g} × bound(M); differs if one lower end is above; "
    "else inconclusive.",
    "safety": "counted over every step of every run of the suite policy in distance_rule (all seeds), swarm_size "
    "and dynamic_emitter: steps inside R_l of the true emitter (g2 against the truth < 0), UAV-pair steps closer "
    "than c_l (g4 < 0) and turns above u_max. holds if all three counts are 0; differs otherwise (a count, no "
    "interval). A run that two studies both fly (the same scenario, seed and run: swarm_size's M = 4 cell is "
    "distance_rule's seed 0) is counted once. The paper's planner is counted for reference only.",
    "nees": "per run of suite: the median over steps 2–30 of the position NEES (x − x̂)ᵀ P⁻¹ (x − x̂) with the filter's "
    "P_k|k; then the median over runs with its 95% bootstrap interval. holds if the interval lies inside the χ²₂ "
    "95% band of one NEES value [0.05, 7.38]; differs if it lies wholly outside; else inconclusive.",
    "lost": "per run of suite: the longest block of consecutive steps after step 30 with err > 200 m (the "
    "lost track: a block longer than 10 steps). holds if no run has one; differs otherwise (a count, no interval). "
    "Also counted, not decided on: blocks with err > max(200 m, 3 √tr P_k|k), the filter's own 3 σ; blocks with "
    "err > max(200 m, 3 √tr B_k), B_k the track bound; and the expected count of an estimator at the track bound "
    f"under the literal rule ({ORACLE_DRAWS} error records per run drawn on the run's geometry with the information "
    f"filter of the linear Gaussian model of the same information, seeds [{ORACLE_SEED}, run]), with a 95% bootstrap "
    "interval over runs: if it is well above 0 the literal target is beyond what any unbiased estimator can do on "
    "those paths (the Cramér–Rao sense; the far-field maximum-likelihood estimate of every snapshot stays above the "
    "bound, and the batch posterior's best estimates of the rule lose as many runs, docs/filter.md). The default "
    "method's far-field fan transit is a path that holds more than the trajectory planner's own (the no_fan arm, "
    "counted the same way, is reported beside it).",
    "bound": f"per run of suite and window of steps ({', '.join(f'{a}–{b}' for a, b in BOUND_WINDOWS)}, cut at K): "
    "the sums over the window of err² and tr B_k, "
    "B_k the track bound at the truth (frame column crlb_trace_track: the CRB on the position from snapshots 1..k "
    f"under the true emitter motion, no prior); ratio = √(Σ err² / Σ tr B_k) over runs, bootstrap over runs. holds if "
    f"every window's 95% CI is below {BOUND_RATIO:g}; differs if one is wholly above; else inconclusive. A run "
    "without a track in a window counts as err = +∞.",
    "swarm": f"{_LATE}; stability per run = std over the late window of err. For consecutive M: ratios "
    "median(M + 1)/median(M) of both, bootstrap within each M. holds if every 95% CI is below 1; differs if one "
    "is above 1; else inconclusive.",
    "track": f"{_LATE}; stability per run = std of err over the late window. Paired ratios planned/straight of "
    "both medians. holds if both 95% CIs are below 1; differs if either is above 1; else inconclusive.",
}


def guarded_claim(fn):
    """An exception while measuring becomes a "not run" row naming the error (the build goes on)."""

    @functools.wraps(fn)
    def wrapper(*args, **kw) -> Claim:
        try:
            return fn(*args, **kw)
        except Exception as exc:
            texts = [a for a in args if isinstance(a, str)]
            where = next((a for a in texts if a.startswith("§")), fn.__name__)
            key = texts[0] if texts and not texts[0].startswith("§") else fn.__name__.strip("_").upper()
            why = f"measurement failed: {type(exc).__name__}: {exc}"
            return Claim(key, where, "(see the figure)", why, "not run")

    return wrapper


def size_text(sd: StudyData) -> str:
    """``"<runs> runs × <K> steps, seed <s>"`` (and a smoke flag) for the end of a measured text."""
    K = int(sd.df["step"].max())
    smoke = " [smoke results]" if sd.manifest.get("smoke") else ""
    return f"{sd.runs} runs × {K} steps, seed {sd.seed}{smoke}"


def not_run_claim(key, where, statement, sd: StudyData, links, rule="") -> Claim:
    """The row of a study without results."""
    return Claim(key, where, statement, f"{sd.name} not run ({sd.reason}).", "not run", links, None, rule)


def _window(df: pd.DataFrame, after: float) -> pd.DataFrame:
    return df[df["step"] > after * int(df["step"].max())]


def window_medians(df: pd.DataFrame, policy: str, runs: np.ndarray | None = None, *, after: float = LATE_WINDOW):
    """Per run (in ``runs`` order, default sorted ids) the median of err over steps k > after·K; +∞ without a track.

    NaN for a run id absent from the policy's rows. Returns ndarray (n_runs,) [m].
    """
    sub = _window(df, after)
    sub = sub[sub["policy"] == policy]
    med = sub.groupby("run")["err"].median().reindex(sorted(set(sub["run"])) if runs is None else runs)
    has = sub.groupby("run").size().reindex(med.index)
    out = med.to_numpy(dtype=float, copy=True)
    out[np.isnan(out) & (has.to_numpy() > 0)] = np.inf
    return out


def late_std(df: pd.DataFrame, policy: str, runs: np.ndarray) -> np.ndarray:
    """Per run (``runs`` order) the standard deviation of err over the late window [m]."""
    late = _window(df, LATE_WINDOW)
    sub = late[late["policy"] == policy]
    return sub.groupby("run")["err"].std().reindex(runs).to_numpy(dtype=float)


def common_runs(df: pd.DataFrame, a: str, b: str) -> np.ndarray:
    """Sorted run ids present for both policies (the pairs of a paired comparison)."""
    return np.array(sorted(set(df.loc[df["policy"] == a, "run"]) & set(df.loc[df["policy"] == b, "run"])))
