"""Claims of §5, measured from the saved Monte Carlo results, each with a 95% bootstrap interval over runs.

Every row reduces each run to one number (definitions in :mod:`tdoa.metrics` and
:mod:`.claims_rules`), takes a median over runs, and decides by
:func:`tdoa.report.bootstrap.interval_verdict`: *holds* if the 95% interval clears the
rule's threshold on the claimed side, *differs* if it clears it on the other side,
*inconclusive* if it straddles it. The rule text of each row (:data:`RULES`) is shown next
to it. Errors are compared by medians, not RMSE: a handful of lost tracks (errors of
kilometres) decides an RMSE over 50 runs, so the RMSE is reported for reference but does
not decide. When a study has results for several seeds (:func:`tdoa.report.data.load_studies`),
each seed is judged alone and a verdict that changes between seeds becomes "inconclusive
across seeds".
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pandas as pd

from ..metrics import ORBIT_WINDOW, late_stats, orbit_onsets, spread_index, uav_columns
from .bootstrap import bootstrap, combine, interval_verdict, median_diff, median_of, median_ratio
from .claims_limits import formation_claim, limit_claim, moving_limit_claim, safety_claim, swarm_limit_claim
from .claims_rules import (
    DROP_RANGE,
    LATE_WINDOW,
    LIMIT_MARGIN,
    ORBIT_T,
    RULES,
    TRACK_WINDOW,
    common_runs,
    guarded_claim,
    late_std,
    not_run_claim,
    size_text,
    window_medians,
)
from .claims_track import bound_claim, consistency_claim, lost_track_claim
from .data import StudyData
from .fmt import num
from .limits import uaa_limit
from .model import Claim

__all__ = [
    "LATE_WINDOW",
    "LIMIT_MARGIN",
    "RULES",
    "TRACK_WINDOW",
    "simulation_claims",
    "uaa_limit",
    "window_medians",
]


def _context(sd: StudyData, a: str, b: str) -> str:
    st = late_stats(sd.df[sd.df["policy"].isin([a, b])], ("policy",)).set_index("policy")
    pa, pb = st.loc[a], st.loc[b]
    return (
        f"For reference, late-window RMSE {a} {num(pa['rmse_late'])} m vs {b} {num(pb['rmse_late'])} m; lost tracks "
        f"(final error > 10× median) {int(pa['lost'])}/{int(pa['runs'])} vs {int(pb['lost'])}/{int(pb['runs'])} "
        f"({size_text(sd)})."
    )


@guarded_claim
def _beats(sd: StudyData, key, where, statement, links, a="planned", b="straight", *, stability=False) -> Claim:
    rule = RULES["track" if stability else "beats"].replace("(planned) / median over runs (straight)",
                                                            f"({a}) / median over runs ({b})")  # fmt: skip
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    runs = common_runs(sd.df, a, b)
    if runs.size == 0:
        return Claim(key, where, statement, f"policies {a!r} and {b!r} not both in the results.", "not run", links,
                     None, rule)  # fmt: skip
    after = LATE_WINDOW if stability else TRACK_WINDOW
    err = bootstrap(median_ratio, *(window_medians(sd.df, p, runs, after=after) for p in (a, b)))
    verdicts = [interval_verdict(err, 1.0)]
    measured = f"{'late' if stability else 'tracking'}-window median error ratio {a}/{b} = {err.text()}"
    if stability:
        jit = bootstrap(median_ratio, late_std(sd.df, a, runs), late_std(sd.df, b, runs))
        verdicts.append(interval_verdict(jit, 1.0))
        measured += f", late error std ratio = {jit.text()}"
    return Claim(key, where, statement, f"{measured}. {_context(sd, a, b)}", combine(verdicts), links, sd.runs, rule,
                 (sd.seed,))  # fmt: skip


def _s1(df: pd.DataFrame, policy: str) -> pd.DataFrame:
    """Per run: S_1 at the first and the last step."""
    rows = [(r, s[0], s[-1]) for r, g in df[df["policy"] == policy].groupby("run") for s in [spread_index(g, 1)]]
    return pd.DataFrame(rows, columns=["run", "first", "last"]).set_index("run")


@guarded_claim
def _spread(sd: StudyData) -> Claim:
    key, where = "S51_SPREAD", "§5.1, Fig 4a–b"
    statement = "With constant noise the UAVs fly away from each other, spreading the bearings θ_i (angle rule)."
    links = (("Fig 4a, c", "#angle_rule_paths"), ("Fig 4b", "#angle_rule_bearings"))
    rule = RULES["spread"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    pols = set(sd.df["policy"])
    if not {"planned", "straight"} <= pols or not uav_columns(sd.df):
        return Claim(key, where, statement, "no planned and straight runs with UAV positions.", "not run", links,
                     None, rule)  # fmt: skip
    p, s = _s1(sd.df, "planned"), _s1(sd.df, "straight")
    runs = p.index.intersection(s.index)
    fall = bootstrap(median_of, (p["last"] - p["first"]).to_numpy())
    gap = bootstrap(median_diff, p.loc[runs, "last"].to_numpy(), s.loc[runs, "last"].to_numpy())
    verdict = combine([interval_verdict(fall, 0.0), interval_verdict(gap, 0.0)])
    measured = (
        f"median S_1(K) − S_1(1), planned = {fall.text()}; median S_1(K) planned − straight = {gap.text()}. "
        f"Median S_1 planned {np.median(p['first']):.3f} → {np.median(p['last']):.3f}, straight "
        f"{np.median(s['first']):.3f} → {np.median(s['last']):.3f} ({size_text(sd)})."
    )
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))


def _k_drop(E: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """k_drop of per-step median curves: E (..., runs, steps) -> (...,) step (inf: never drops)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN steps (no run tracked yet) give NaN
        curve = np.nanmedian(E, axis=-2)
    first_idx = np.argmax(np.isfinite(curve), axis=-1)
    first = np.take_along_axis(curve, first_idx[..., None], -1)
    hit = (curve <= 0.1 * first) & (np.arange(curve.shape[-1]) > first_idx[..., None])
    k = np.where(hit.any(-1), steps[np.argmax(hit, axis=-1)], np.inf)
    return k.astype(float)


@guarded_claim
def _drop(sd: StudyData) -> Claim:
    key, where = "S51_DROP", "§5.1, Fig 4d"
    statement = "After the 10th time step the localization error drops sharply."
    links = (("Fig 4d", "#angle_rule_rmse"),)
    rule = RULES["drop"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    df = sd.df[sd.df["policy"] == "planned"]
    if df.empty or not np.isfinite(df["err"]).any():
        return Claim(key, where, statement, "no planned runs with a track.", "not run", links, None, rule)
    E = df.pivot_table(index="run", columns="step", values="err", aggfunc="first", dropna=False)
    steps, M = E.columns.to_numpy(), E.to_numpy(dtype=float)
    k = float(_k_drop(M, steps))
    rng = np.random.default_rng(20250101)
    boot = _k_drop(M[rng.integers(0, M.shape[0], (1000, M.shape[0]))], steps)
    lo, hi = np.quantile(boot, [0.025, 0.975])
    a, b = DROP_RANGE
    verdict = "holds" if a <= lo and hi <= b else "differs" if hi < a or lo > b else "inconclusive"
    measured = f"k_drop = {num(k)} (95% CI {num(lo)}–{num(hi)}, {M.shape[0]} runs) ({size_text(sd)})."
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))


def _share(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(np.isfinite(x), axis=axis)


def _finite_median(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Median of the finite entries (the runs that orbit); +∞ for a resample in which none does."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(np.where(np.isfinite(x), x, np.nan), axis=axis)
    return np.where(np.isnan(med), np.inf, med)


@guarded_claim
def _orbit(sd: StudyData) -> Claim:
    key, where = "S52_ORBIT", "§5.2, Fig 5a"
    statement = "UAV1 flies towards the emitter and starts to rotate around it (lower limit R_l) at about t = 63 s."
    links = (("Fig 5a", "#distance_rule_paths"), ("ranges", "#distance_rule_ranges"))
    rule = RULES["orbit"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    df = sd.df[sd.df["policy"] == "planned"]
    t_end = float(df["t"].max()) if len(df) else 0.0
    if t_end < ORBIT_T[1] + ORBIT_WINDOW:
        measured = f"episodes end at t = {t_end:g} s, too short to test an onset near 63 s ({size_text(sd)})."
        return Claim(key, where, statement, measured, "not run", links, sd.runs, rule, (sd.seed,))
    R_l = float(sd.scenario_value("planner", "R_l", default=1000.0))
    on = orbit_onsets(df, R_l)
    if on.empty:
        return Claim(key, where, statement, "no UAV positions in the results.", "not run", links, None, rule)
    runs = on["run"].nunique()
    u1 = on[on["uav"] == 0].set_index("run")["onset_t"].to_numpy(dtype=float)
    u1 = np.where(np.isnan(u1), np.inf, u1)  # never orbits: +inf (counts against the share, not the median)
    share = bootstrap(_share, u1)
    onset = bootstrap(_finite_median, u1)
    first = on.dropna(subset=["onset_t"]).sort_values("onset_t").groupby("run").first()["uav"]
    if first.size == 0:
        verdict = "false"
    else:
        v_share = interval_verdict(share, 0.5, claimed="above")
        lo_t, hi_t = ORBIT_T
        in_window = lo_t <= onset.lo and onset.hi <= hi_t
        outside = onset.hi < lo_t or onset.lo > hi_t or not np.isfinite(onset.value)
        v_onset = "holds" if in_window else "differs" if outside else "inconclusive"
        verdict = combine([v_share, v_onset])
    firsts = ", ".join(f"UAV{int(u) + 1} in {c}" for u, c in first.value_counts().sort_index().items()) or "none"
    measured = (
        f"share of planned runs in which UAV1 orbits = {share.text()}; UAV1's median onset = {onset.text(unit='s')}. "
        f"First UAV to orbit: {firsts}; any UAV orbits in {first.size}/{runs} runs ({size_text(sd)})."
    )
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))


@guarded_claim
def _ablation(sd: StudyData) -> Claim:
    key, where = "ABL_J2", "§4 eq (51), ablation (this suite)"
    statement = (
        "Planning on the distance-dependent FIM J1 + J2 (the paper's objective) localises better than on J1 alone."
    )
    links = (("ablation", "#distance_rule_ablation"),)
    rule = RULES["ablation"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    runs = common_runs(sd.df, "planned", "planned_j1")
    if runs.size == 0:
        return Claim(key, where, statement, "no planned_j1 policy in the results.", "not run", links, None, rule)
    iv = bootstrap(
        median_ratio, *(window_medians(sd.df, p, runs, after=TRACK_WINDOW) for p in ("planned", "planned_j1"))
    )
    last = sd.df[sd.df["step"] == sd.df["step"].max()]
    crlb = {p: float(np.nanmedian(last.loc[last["policy"] == p, "crlb_trace"])) for p in ("planned", "planned_j1")}
    measured = (
        f"tracking-window median error ratio J1 + J2 / J1 objective = {iv.text()}. Median tr CRLB (J1 + J2, "
        f"truth) at step K {num(crlb['planned'])} vs {num(crlb['planned_j1'])} m². "
        + _context(sd, "planned", "planned_j1")
    )
    return Claim(key, where, statement, measured, interval_verdict(iv, 1.0), links, sd.runs, rule, (sd.seed,))


@guarded_claim
def _swarm(sd: StudyData) -> Claim:
    key, where = "S53_M", "§5.3, Fig 6"
    statement = "As M becomes larger, a lower and more stable RMSE is obtained (M = 3, 4, 5)."
    links = (("Fig 6", "#swarm_size_rmse"),)
    rule = RULES["swarm"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    df = sd.df[sd.df["policy"] == "planned"]
    Ms = sorted(int(m) for m in df["M"].unique())
    if len(Ms) < 2:
        return Claim(key, where, statement, "fewer than two swarm sizes.", "not run", links, None, rule)
    per = {m: df[df["M"] == m] for m in Ms}
    med = {m: window_medians(g, "planned") for m, g in per.items()}
    std = {m: late_std(g, "planned", np.array(sorted(set(g["run"])))) for m, g in per.items()}
    parts, verdicts = [], []
    for m0, m1 in itertools.pairwise(Ms):
        e = bootstrap(median_ratio, med[m1], med[m0], paired=False)
        s = bootstrap(median_ratio, std[m1], std[m0], paired=False)
        verdicts += [interval_verdict(e, 1.0), interval_verdict(s, 1.0)]
        parts.append(f"M = {m1}/{m0}: error ratio {e.text()}, std ratio {s.text()}")
    values = ", ".join(f"M = {m}: {num(np.median(med[m]))} m" for m in Ms)
    measured = "; ".join(parts) + f". Median late error {values} ({size_text(sd)})."
    return Claim(key, where, statement, measured, combine(verdicts), links, sd.runs, rule, (sd.seed,))


def _across_seeds(fn, sd: StudyData, *args, **kw) -> Claim:
    """``fn(sd, *args, **kw)`` on the study's primary results and on each extra seed (``sd.replicas``).

    One seed: its row. Several: every seed's verdict and decisive numbers are listed; equal verdicts
    stand, differing ones give "inconclusive across seeds" (seeds without results do not vote).
    """
    primary = fn(sd, *args, **kw)
    if not sd.replicas:
        return primary
    others = [fn(r, *args, **kw) for r in sd.replicas]
    votes = {c.verdict for c in (primary, *others) if c.verdict != "not run"}
    verdict = "not run" if not votes else votes.pop() if len(votes) == 1 else "inconclusive across seeds"
    first = [c.measured.split(". ")[0].rstrip(".") for c in others]
    per_seed = " ".join(f"Seed {r.seed}: {c.verdict}, {f}." for r, c, f in zip(sd.replicas, others, first, strict=True))
    seeds = (sd.seed, *(r.seed for r in sd.replicas))
    measured = f"Seed {sd.seed} ({primary.verdict}): {primary.measured} {per_seed}"
    return Claim(primary.key, primary.where, primary.statement, measured, verdict, primary.links, primary.runs,
                 primary.rule, seeds)  # fmt: skip


def simulation_claims(studies: dict[str, StudyData]) -> list[Claim]:
    """The §5 rows, in paper order."""
    ar, dr, dyn = studies["angle_rule"], studies["distance_rule"], studies["dynamic_emitter"]
    return [
        _across_seeds(_spread, ar),
        _across_seeds(_drop, ar),
        _across_seeds(
            _beats,
            ar,
            "S51_BEATS",
            "§5.1, Fig 4d",
            "The angle rule (CRLB planning) reduces the error; with straight-line paths it is large and uncertain.",
            (("Fig 4d", "#angle_rule_rmse"),),
        ),
        _across_seeds(_orbit, dr),
        _across_seeds(
            _beats,
            dr,
            "S52_BEATS",
            "§5.2, Fig 5c",
            "With all constraints, path optimisation localises much better than straight-line paths.",
            (("Fig 5c", "#distance_rule_rmse"),),
        ),
        _across_seeds(_ablation, dr),
        _across_seeds(limit_claim, dr),
        _across_seeds(formation_claim, dr),
        _across_seeds(consistency_claim, dr),
        _across_seeds(lost_track_claim, dr),
        _across_seeds(bound_claim, dr),
        _across_seeds(_swarm, studies["swarm_size"]),
        _across_seeds(swarm_limit_claim, studies["swarm_size"]),
        _across_seeds(
            _beats,
            dyn,
            "S54_TRACK",
            "§5.4, Fig 7b",
            "Moving emitter: the accuracy after path optimisation stays high and stable, unlike straight-line paths.",
            (("Fig 7a", "#dynamic_emitter_paths"), ("Fig 7b", "#dynamic_emitter_rmse")),
            stability=True,
        ),
        _across_seeds(moving_limit_claim, dyn),
        _across_seeds(bound_claim, dyn, "S54_TRACK_BOUND", "§5.4, filter against the track bound (this suite)"),
        _across_seeds(
            _beats,
            dyn,
            "S54_SUITE",
            "§5.4 (this suite)",
            "Moving emitter: this suite's default method localises better than the paper's planner.",
            (("Fig 7b", "#dynamic_emitter_rmse"), ("tr CRLB", "#dynamic_emitter_bounds")),
            "suite",
            "planned",
        ),
        safety_claim(studies),
    ]
