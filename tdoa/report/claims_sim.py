"""Claims of §5, measured from the saved Monte Carlo results (definitions in :mod:`tdoa.report.metrics`).

Verdict rules (stated in every row's definition):

- "planned beats straight": *holds* if the planned policy has both the lower late-window
  RMSE and the lower late-window median error, *differs* if only one of the two, *false* if neither.
- spread (§5.1): *holds* if the median S_1 of the planned runs falls from step 1 to the last
  step and ends below the straight-line runs', *false* if it does not fall, else *differs*.
- error drop (§5.1): k_drop = first step whose planned RMSE is ≤ 10% of the first tracked step's;
  *holds* if 5 ≤ k_drop ≤ 20 ("after the 10th time step"), else *differs*.
- orbit (§5.2): *holds* if UAV1 orbits in at least half of the planned runs with a median
  onset within 15 s of 63 s; *differs* if some UAV orbits otherwise; *false* if none does.
- swarm size (§5.3): *holds* if the late-window RMSE and its step-to-step std both fall
  strictly as M grows; *false* if the RMSE rises strictly; else *differs*.
- tracking (§5.4): *holds* if planned has the lower late RMSE and the lower std; *differs*
  if only one; *false* if neither.
- physical limit (issue 4): *holds* if the median tr CRLB at the truth at the last step of
  ``planned_horizon`` is at most 1.5 times that of a UAA on R_l, else *differs*.
"""

from __future__ import annotations

import functools

import numpy as np
import pandas as pd

from ..fim import crlb_trace
from ..geometry import uaa
from ..metrics import (
    ORBIT_BAND,
    ORBIT_SWEEP_DEG,
    ORBIT_WINDOW,
    late_stats,
    orbit_onsets,
    rmse_per_step,
    spread_index,
    uav_columns,
)
from ..scenario import scenario_from_dict
from .data import StudyData
from .fmt import num
from .model import Claim

__all__ = ["simulation_claims"]


def _guarded(fn):
    """An exception while measuring becomes a "not run" row naming the error (the build goes on)."""

    @functools.wraps(fn)
    def wrapper(*args, **kw) -> Claim:
        try:
            return fn(*args, **kw)
        except Exception as exc:
            where = next((a for a in args if isinstance(a, str) and a.startswith("§")), fn.__name__)
            why = f"measurement failed: {type(exc).__name__}: {exc}"
            return Claim(fn.__name__.strip("_").upper(), where, "(see the figure)", why, "not run")

    return wrapper


_LATE = "late window = steps k > K/2; RMSE = sqrt(mean over runs and late steps of err²)"


def _size(sd: StudyData) -> str:
    K = int(sd.df["step"].max())
    smoke = " [smoke results]" if sd.manifest.get("smoke") else ""
    return f"{sd.runs} runs × {K} steps{smoke}"


def _not_run(key, where, statement, sd: StudyData, links, definition="") -> Claim:
    return Claim(key, where, statement, f"{sd.name} not run ({sd.reason}).", "not run", links, None, definition)


def _pair(df: pd.DataFrame, a: str, b: str, by=("policy",)) -> tuple[pd.Series, pd.Series] | None:
    st = late_stats(df[df["policy"].isin([a, b])], by)
    if not ((st["policy"] == a).any() and (st["policy"] == b).any()):
        return None
    return st[st["policy"] == a].iloc[0], st[st["policy"] == b].iloc[0]


@_guarded
def _beats(key, where, statement, sd: StudyData, links, a="planned", b="straight", *, stability=False) -> Claim:
    rule = (
        "holds if planned has the lower late RMSE and the lower std of the per-step RMSE"
        if stability
        else "holds if planned has both the lower late RMSE and the lower late median error"
    )
    definition = f"{_LATE}; {rule}; one of the two: differs; neither: false."
    if not sd.ok:
        return _not_run(key, where, statement, sd, links, definition)
    pair = _pair(sd.df, a, b)
    if pair is None:
        return Claim(key, where, statement, f"policies {a!r} and {b!r} not both in the results.", "not run", links)
    pa, pb = pair
    second = "rmse_std_late" if stability else "median_late"
    wins = [pa["rmse_late"] < pb["rmse_late"], pa[second] < pb[second]]
    verdict = "holds" if all(wins) else "differs" if any(wins) else "false"
    measured = (
        f"Late RMSE {a} {num(pa['rmse_late'])} m vs {b} {num(pb['rmse_late'])} m; median error "
        f"{num(pa['median_late'])} m vs {num(pb['median_late'])} m; std of per-step RMSE {num(pa['rmse_std_late'])} m "
        f"vs {num(pb['rmse_std_late'])} m; lost tracks (final error > 10× median) {pa['lost']}/{pa['runs']} vs "
        f"{pb['lost']}/{pb['runs']} ({_size(sd)})."
    )
    return Claim(key, where, statement, measured, verdict, links, sd.runs, definition)


def _median_spread(df: pd.DataFrame, policy: str, order: int) -> np.ndarray:
    runs = [spread_index(r, order) for _, r in df[df["policy"] == policy].groupby("run")]
    return np.nanmedian(np.vstack(runs), axis=0) if runs else np.array([np.nan])


@_guarded
def _spread(sd: StudyData) -> Claim:
    key, where = "S51_SPREAD", "§5.1, Fig 4a–b"
    statement = "With constant noise the UAVs fly away from each other, spreading the bearings θ_i (angle rule)."
    links = (("Fig 4a, c", "#angle_rule_paths"), ("Fig 4b", "#angle_rule_bearings"))
    definition = (
        "S_n(k) = |Σ_i exp(j n θ_i(k))|/M, θ_i the bearing of the true emitter seen from UAV i, median over runs; "
        "holds if planned S_1 falls from step 1 to step K and ends below straight's; no fall: false; else differs."
    )
    if not sd.ok:
        return _not_run(key, where, statement, sd, links, definition)
    pols = set(sd.df["policy"])
    if "planned" not in pols or not uav_columns(sd.df):
        return Claim(key, where, statement, "no planned runs with UAV positions.", "not run", links, None, definition)
    s1, s2 = _median_spread(sd.df, "planned", 1), _median_spread(sd.df, "planned", 2)
    text = f"Median S_1 planned {s1[0]:.3f} → {s1[-1]:.3f}, S_2 {s2[0]:.3f} → {s2[-1]:.3f}"
    falls = s1[-1] < s1[0]
    below = True
    if "straight" in pols:
        t1 = _median_spread(sd.df, "straight", 1)
        text += f"; straight S_1 {t1[0]:.3f} → {t1[-1]:.3f}"
        below = s1[-1] < t1[-1]
    verdict = "holds" if falls and below else "false" if not falls else "differs"
    return Claim(key, where, statement, f"{text} ({_size(sd)}).", verdict, links, sd.runs, definition)


@_guarded
def _drop(sd: StudyData) -> Claim:
    key, where = "S51_DROP", "§5.1, Fig 4d"
    statement = "After the 10th time step the localization error drops sharply."
    links = (("Fig 4d", "#angle_rule_rmse"),)
    definition = (
        "k_drop = first step whose planned RMSE ≤ 10% of the RMSE at the first step with a track; "
        "holds if 5 ≤ k_drop ≤ 20."
    )
    if not sd.ok:
        return _not_run(key, where, statement, sd, links, definition)
    rm = rmse_per_step(sd.df[sd.df["policy"] == "planned"]).dropna(subset=["rmse"])
    if rm.empty:
        return Claim(key, where, statement, "no planned runs with a track.", "not run", links, None, definition)
    first = float(rm["rmse"].iloc[0])
    hit = rm[rm["rmse"] <= 0.1 * first]
    if hit.empty:
        measured = f"planned RMSE {num(first)} m at step {int(rm['step'].iloc[0])} never falls to 10% of it"
        return Claim(key, where, statement, f"{measured} ({_size(sd)}).", "differs", links, sd.runs, definition)
    k = int(hit["step"].iloc[0])
    measured = f"k_drop = {k} (RMSE {num(first)} m → {num(hit['rmse'].iloc[0])} m)"
    verdict = "holds" if 5 <= k <= 20 else "differs"
    return Claim(key, where, statement, f"{measured} ({_size(sd)}).", verdict, links, sd.runs, definition)


@_guarded
def _orbit(sd: StudyData) -> Claim:
    key, where = "S52_ORBIT", "§5.2, Fig 5a"
    statement = "UAV1 flies towards the emitter and starts to rotate around it (lower limit R_l) at about t = 63 s."
    links = (("Fig 5a", "#distance_rule_paths"), ("ranges", "#distance_rule_ranges"))
    definition = (
        f"orbit onset of UAV i = first t from which, for {ORBIT_WINDOW} consecutive steps, its true range stays in "
        f"[{ORBIT_BAND[0]}, {ORBIT_BAND[1]}]·R_l and its bearing sweeps ≥ {ORBIT_SWEEP_DEG:g}°; holds if UAV1 "
        "orbits in ≥ half the planned runs with median onset within 15 s of 63 s; some UAV orbits: differs; "
        "none: false."
    )
    if not sd.ok:
        return _not_run(key, where, statement, sd, links, definition)
    df = sd.df[sd.df["policy"] == "planned"]
    t_end = float(df["t"].max()) if len(df) else 0.0
    if t_end < 63.0 + ORBIT_WINDOW:
        measured = f"episodes end at t = {t_end:g} s, too short to test an onset near 63 s ({_size(sd)})."
        return Claim(key, where, statement, measured, "not run", links, sd.runs, definition)
    R_l = float(sd.scenario_value("planner", "R_l", default=1000.0))
    on = orbit_onsets(df, R_l)
    if on.empty:
        return Claim(key, where, statement, "no UAV positions in the results.", "not run", links, None, definition)
    runs = on["run"].nunique()
    u1 = on[on["uav"] == 0]["onset_t"]
    frac = float(np.isfinite(u1).mean())
    med = float(np.nanmedian(u1)) if np.isfinite(u1).any() else np.nan
    first = on.dropna(subset=["onset_t"]).sort_values("onset_t").groupby("run").first()["uav"]
    q = np.nanpercentile(u1, [25, 75]) if np.isfinite(u1).any() else (np.nan, np.nan)
    measured = (
        f"UAV1 orbits in {int(np.isfinite(u1).sum())}/{runs} planned runs, median onset t = {num(med)} s "
        f"(IQR {num(q[0])}–{num(q[1])} s); first UAV to orbit: "
        + (
            ", ".join(
                f"UAV{int(u) + 1} in {c} run{'s' * (c != 1)}" for u, c in first.value_counts().sort_index().items()
            )
            or "none"
        )
        + f"; any UAV orbits in {first.size}/{runs} runs ({_size(sd)})."
    )
    if frac >= 0.5 and abs(med - 63.0) <= 15.0:
        verdict = "holds"
    else:
        verdict = "differs" if first.size else "false"
    return Claim(key, where, statement, measured, verdict, links, sd.runs, definition)


@_guarded
def _ablation(sd: StudyData) -> Claim:
    key, where = "ABL_J2", "§4 eq (51), ablation (this suite)"
    statement = (
        "Planning on the distance-dependent FIM J1 + J2 (the paper's objective) localises better than on J1 alone."
    )
    links = (("ablation", "#distance_rule_ablation"),)
    definition = f"{_LATE}; holds if planned (J1 + J2) has the lower late RMSE than planned_j1; else differs."
    if not sd.ok:
        return _not_run(key, where, statement, sd, links, definition)
    pair = _pair(sd.df, "planned", "planned_j1")
    if pair is None:
        return Claim(key, where, statement, "no planned_j1 policy in the results.", "not run", links, None, definition)
    pa, pb = pair
    last = sd.df[sd.df["step"] == sd.df["step"].max()]
    crlb = {p: float(np.nanmedian(last.loc[last["policy"] == p, "crlb_trace"])) for p in ("planned", "planned_j1")}
    measured = (
        f"Late RMSE J1+J2 {num(pa['rmse_late'])} m vs J1-only {num(pb['rmse_late'])} m; median error "
        f"{num(pa['median_late'])} vs {num(pb['median_late'])} m; median tr CRLB (J1+J2, truth) at step K "
        f"{num(crlb['planned'])} vs {num(crlb['planned_j1'])} m² ({_size(sd)})."
    )
    verdict = "holds" if pa["rmse_late"] < pb["rmse_late"] else "differs"
    return Claim(key, where, statement, measured, verdict, links, sd.runs, definition)


@_guarded
def _limit(sd: StudyData) -> Claim:
    key, where = "LIMIT_UAA", "§3 Theorem 3 + §5.2 (this suite, issue 4)"
    statement = (
        "The planned swarm ends close to the best feasible configuration: after K steps the median tr CRLB "
        "at the true emitter is within 1.5× that of a UAA on R_l."
    )
    links = (("ranges", "#distance_rule_ranges"), ("test", "tests/test_closed_loop.py"))
    definition = (
        "median over runs of tr CRLB (J1 + J2, at the truth) at the last step, per policy, against the UAA bound "
        "tr CRLB(UAA of M on R_l) of the study's noise model; holds if planned_horizon (this suite's default "
        "method) is ≤ 1.5× the bound, else differs."
    )
    if not sd.ok:
        return _not_run(key, where, statement, sd, links, definition)
    # the bound of the scenario planned_horizon ran on (config.json's policy table), else the first one
    ran_on = (sd.config.get("policies") or {}).get("planned_horizon", {}).get("scenarios") or list(sd.scenarios)
    label = next((k for k in ran_on if isinstance(sd.scenarios.get(k, {}).get("noise"), dict)), None)
    last = sd.df[sd.df["step"] == sd.df["step"].max()]
    if label is None or "planned_horizon" not in set(last["policy"]):
        return Claim(key, where, statement, "no planned_horizon policy or no scenario.", "not run", links, None)
    scen = scenario_from_dict(sd.scenarios[label])
    bound = float(crlb_trace(uaa(scen.M, scen.planner.R_l), np.zeros(2), scen.noise))
    med = last.groupby("policy", sort=False)["crlb_trace"].median()
    within = last.groupby("policy", sort=False)["crlb_trace"].agg(lambda c: int((c <= 1.5 * bound).sum()))
    parts = [f"{p} {num(v)} m² ({within[p]}/{int((last['policy'] == p).sum())} runs ≤ 1.5×)" for p, v in med.items()]
    measured = f"UAA bound {num(bound)} m²; median at step K: " + "; ".join(parts) + f" ({_size(sd)})."
    verdict = "holds" if med["planned_horizon"] <= 1.5 * bound else "differs"
    return Claim(key, where, statement, measured, verdict, links, sd.runs, definition)


@_guarded
def _swarm(sd: StudyData) -> Claim:
    key, where = "S53_M", "§5.3, Fig 6"
    statement = "As M becomes larger, a lower and more stable RMSE is obtained (M = 3, 4, 5)."
    links = (("Fig 6", "#swarm_size_rmse"),)
    definition = f"{_LATE}, planned policy, per M; stability = std over late steps of the per-step RMSE; " + (
        "holds if both fall strictly with M; RMSE rising strictly: false; else differs."
    )
    if not sd.ok:
        return _not_run(key, where, statement, sd, links, definition)
    df = sd.df[sd.df["policy"] == "planned"]
    st = late_stats(df, ("M",)).sort_values("M")
    if len(st) < 2:
        return Claim(key, where, statement, "fewer than two swarm sizes.", "not run", links, None, definition)
    r, s = st["rmse_late"].to_numpy(), st["rmse_std_late"].to_numpy()
    parts = [f"M = {int(m)}: RMSE {num(a)} m, std {num(b)} m" for m, a, b in zip(st["M"], r, s, strict=True)]
    dec_r, dec_s = bool(np.all(np.diff(r) < 0)), bool(np.all(np.diff(s) < 0))
    verdict = "holds" if dec_r and dec_s else "false" if np.all(np.diff(r) > 0) else "differs"
    return Claim(key, where, statement, "; ".join(parts) + f" ({_size(sd)}).", verdict, links, sd.runs, definition)


def simulation_claims(studies: dict[str, StudyData]) -> list[Claim]:
    """The §5 rows, in paper order."""
    ar, dr = studies["angle_rule"], studies["distance_rule"]
    return [
        _spread(ar),
        _drop(ar),
        _beats(
            "S51_BEATS",
            "§5.1, Fig 4d",
            "The angle rule (CRLB planning) reduces the error; with straight-line paths it is large and uncertain.",
            ar,
            (("Fig 4d", "#angle_rule_rmse"),),
        ),
        _orbit(dr),
        _beats(
            "S52_BEATS",
            "§5.2, Fig 5c",
            "With all constraints, path optimisation localises much better than straight-line paths.",
            dr,
            (("Fig 5c", "#distance_rule_rmse"),),
        ),
        _ablation(dr),
        _limit(dr),
        _swarm(studies["swarm_size"]),
        _beats(
            "S54_TRACK",
            "§5.4, Fig 7b",
            "Moving emitter: the accuracy after path optimisation stays high and stable, unlike straight-line paths.",
            studies["dynamic_emitter"],
            (("Fig 7a", "#dynamic_emitter_paths"), ("Fig 7b", "#dynamic_emitter_rmse")),
            stability=True,
        ),
    ]
