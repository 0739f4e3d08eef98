"""§5 rows that compare the default method ("suite") with the physical limits of :mod:`tdoa.report.limits`.

The UAA-on-R_l bound (how low tr CRLB can go) at the last step for M = 4 and for every swarm
size, and the formation-time bound (how soon it can get there). Each row reduces a run to one
number, takes the median over runs and decides on its 95% bootstrap interval
(:mod:`tdoa.report.bootstrap`); the rule texts are in :data:`tdoa.report.claims_rules.RULES`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .bootstrap import bootstrap, combine, interval_verdict, median_of
from .claims_rules import (
    FORMATION_MARGIN,
    FORMATION_SLACK,
    LIMIT_MARGIN,
    RULES,
    SWARM_LIMIT_MARGIN,
    guarded_claim,
    not_run_claim,
    size_text,
)
from .data import StudyData
from .fmt import num
from .limits import formation_step, uaa_limit
from .model import Claim

__all__ = [
    "SAFETY_STUDIES",
    "first_reach",
    "formation_claim",
    "limit_claim",
    "moving_limit_claim",
    "safety_claim",
    "swarm_limit_claim",
]

#: The closed-loop studies whose every suite run the safety row counts (with their extra seeds).
SAFETY_STUDIES = ("distance_rule", "swarm_size", "dynamic_emitter")
#: A turn counts as above u_max beyond this relative tolerance (the planner clips headings to u_max exactly).
TURN_RTOL = 1e-9


def first_reach(df: pd.DataFrame, level: float) -> np.ndarray:
    """Per run (sorted ids) the first step with ``crlb_trace <= level``; K + 1 (K the last step) if none."""
    K = int(df["step"].max())
    hit = df[df["crlb_trace"] <= level].groupby("run")["step"].min()
    return hit.reindex(sorted(set(df["run"]))).fillna(K + 1).to_numpy(dtype=float)


def _limit_row(sd: StudyData, key: str, where: str, statement: str, links) -> Claim:
    """The UAA-on-R_l row of one study: the suite's median tr CRLB at step K against LIMIT_MARGIN × the bound."""
    rule = RULES["limit"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    last = sd.df[sd.df["step"] == sd.df["step"].max()]
    if "suite" not in set(last["policy"]):
        return Claim(key, where, statement, "no suite policy in the results.", "not run", links, None, rule)
    bound = uaa_limit(sd)
    per_run = last[last["policy"] == "suite"].groupby("run")["crlb_trace"].first().to_numpy(float)
    iv = bootstrap(median_of, per_run)
    verdict = interval_verdict(iv, LIMIT_MARGIN * bound)
    med = last.groupby("policy", sort=False)["crlb_trace"].median()
    others = "; ".join(f"{p} {num(v)} m²" for p, v in med.items() if p != "suite")
    measured = (
        f"median tr CRLB of suite at step K = {iv.text(unit='m²')} against {LIMIT_MARGIN:g} × UAA bound "
        f"{num(bound)} m² = {num(LIMIT_MARGIN * bound)} m². Other policies' medians: {others} ({size_text(sd)})."
    )
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))


@guarded_claim
def limit_claim(sd: StudyData) -> Claim:
    statement = (
        "The planned swarm ends close to the best feasible configuration: after K steps the median tr CRLB "
        f"at the true emitter is within {LIMIT_MARGIN:g}× that of a UAA on R_l."
    )
    links = (("ranges", "#distance_rule_ranges"), ("test", "tests/test_paper_claims.py"))
    return _limit_row(sd, "LIMIT_UAA", "§3 Theorem 3 + §5.2 (this suite)", statement, links)


@guarded_claim
def moving_limit_claim(sd: StudyData) -> Claim:
    """§5.4: the same bound around the moving emitter (the CRLB depends only on the geometry relative to it)."""
    statement = (
        "With the moving emitter the default method also ends close to the best configuration: after K steps "
        f"the median tr CRLB at the true emitter is within {LIMIT_MARGIN:g}× that of a UAA on R_l about it."
    )
    links = (("tr CRLB", "#dynamic_emitter_bounds"), ("Fig 7a", "#dynamic_emitter_paths"))
    return _limit_row(sd, "S54_LIMIT", "§5.4 + Theorem 3 (this suite)", statement, links)


#: The columns that identify an episode's outcome in the safety count: two studies that fly the same cell (the same
#: scenario, seed and run) record equal values, and the safety row counts that episode once.
_EPISODE_COLUMNS = ("step", "x_true", "y_true", "err", "margin_g2_true", "margin_g4", "max_turn")


def _episodes(g: pd.DataFrame) -> dict[bytes, pd.DataFrame]:
    """One policy's rows of a frame by episode (``M``, ``run``), keyed by the bytes of its outcome columns."""
    out = {}
    for _, ep in g.groupby(["M", "run"], sort=True):
        ep = ep.sort_values("step")
        out[ep[list(_EPISODE_COLUMNS)].to_numpy(dtype=float).tobytes()] = ep
    return out


@guarded_claim
def safety_claim(studies: dict[str, StudyData]) -> Claim:
    """Every closed-loop run of the default method, every study and seed: constraint violations against the truth.

    Counted, not estimated: a step inside R_l of the true emitter (``margin_g2_true < 0``), a UAV pair
    closer than c_l (``margin_g4 < 0``; the pair limits do not depend on the emitter, so the planned margin
    is the true one) and a turn above u_max (``max_turn``). The paper's planner is counted for reference. An
    episode that two studies both fly (``swarm_size``'s M = 4 cell is ``distance_rule``'s seed 0) is counted once.
    """
    key, where = "SAFETY", "§4 eq (52)–(56) (this suite)"
    statement = (
        "The default method keeps every constraint against the true emitter: no step inside R_l, no UAV pair "
        "closer than c_l and no turn above u_max, in any run of any closed-loop study."
    )
    rule = RULES["safety"]
    # per policy: steps inside R_l, episodes with one, pair steps, turns, steps counted, episodes counted
    counts: dict[str, list[int]] = {p: [0] * 6 for p in ("suite", "no_fan", "planned")}
    episodes: dict[str, set[bytes]] = {p: set() for p in counts}
    seen, no_fan_seen, seeds, runs = [], [], set(), []
    for name in SAFETY_STUDIES:
        sd0 = studies.get(name)
        if sd0 is None:
            continue
        for sd in (sd0, *sd0.replicas):
            if not sd.ok or not {"margin_g2_true", "margin_g4", "max_turn"} <= set(sd.df.columns):
                continue
            u_max = float(sd.scenario_value("planner", "u_max", default=np.inf))
            for policy, c in counts.items():
                g = sd.df[sd.df["policy"] == policy]
                if g.empty:
                    continue
                for digest, ep in _episodes(g).items():
                    if digest in episodes[policy]:
                        continue
                    episodes[policy].add(digest)
                    inside = int((ep["margin_g2_true"] < 0).sum())
                    c[0] += inside
                    c[1] += inside > 0
                    c[2] += int((ep["margin_g4"] < 0).sum())
                    c[3] += int((ep["max_turn"] > u_max * (1.0 + TURN_RTOL)).sum())
                    c[4] += len(ep)
                    c[5] += 1
                if policy == "no_fan":
                    no_fan_seen.append(f"{name} seed {sd.seed}")
                if policy == "suite":
                    seen.append(f"{name} seed {sd.seed}")
                    runs.append(g["run"].nunique())
                    seeds.add(sd.seed)
    if not seen:
        return Claim(key, where, statement, "no closed-loop study with a suite policy.", "not run", (), None, rule)
    s, f, p = counts["suite"], counts["no_fan"], counts["planned"]
    verdict = "holds" if s[0] == 0 and s[2] == 0 and s[3] == 0 else "differs"
    no_fan = (
        f" Without the far-field fan transit (the no_fan arm, reported only; {', '.join(no_fan_seen)}): {f[0]} "
        f"steps inside R_l (in {f[1]} runs), {f[2]} pair steps, {f[3]} turns, over {f[4]} steps of {f[5]} runs."
        if no_fan_seen
        else ""
    )
    measured = (
        f"suite: {s[0]} steps inside R_l of the true emitter (in {s[1]} runs), {s[2]} UAV-pair steps closer than "
        f"c_l, {s[3]} turns above u_max, over {s[4]} steps of {s[5]} distinct runs.{no_fan} The paper's planner "
        f"(reported only): {p[0]} steps inside R_l (in {p[1]} runs), {p[2]} pair steps, {p[3]} turns, over {p[4]} "
        f"steps of {p[5]} runs. Studies: {', '.join(seen)}; a run two studies both fly is counted once."
    )
    return Claim(key, where, statement, measured, verdict, (("test", "tests/test_closed_loop.py"),), min(runs), rule,
                 tuple(sorted(s for s in seeds if isinstance(s, int))))  # fmt: skip


@guarded_claim
def formation_claim(sd: StudyData) -> Claim:
    key, where = "LIMIT_FORMATION", "§5.2, formation-time bound (this suite)"
    statement = (
        f"The default method reaches the limit soon after it is reachable: the median first step with tr CRLB ≤ "
        f"{FORMATION_MARGIN:g}× the UAA-on-R_l bound is at most {FORMATION_SLACK} steps after the formation-time "
        "bound."
    )
    links = (("tr CRLB", "#distance_rule_bounds"), ("ranges", "#distance_rule_ranges"))
    rule = RULES["formation"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    df = sd.df[sd.df["policy"] == "suite"]
    if df.empty:
        return Claim(key, where, statement, "no suite policy in the results.", "not run", links, None, rule)
    bound, k_f = uaa_limit(sd), formation_step(sd)
    k_star = first_reach(df, FORMATION_MARGIN * bound)
    iv = bootstrap(median_of, k_star - k_f)
    verdict = "holds" if iv.hi <= FORMATION_SLACK else "differs" if iv.lo > FORMATION_SLACK else "inconclusive"
    K = int(df["step"].max())
    never = int(np.sum(k_star > K))
    measured = (
        f"median k* − k_f = {iv.text(unit='steps')}, k_f = {k_f} (formation-time bound), median k* = "
        f"{num(np.median(k_star))} against {FORMATION_MARGIN:g} × UAA bound {num(bound)} m² = "
        f"{num(FORMATION_MARGIN * bound)} m²; {never} of {k_star.size} runs never reach it (counted as K + 1 = "
        f"{K + 1}) ({size_text(sd)})."
    )
    return Claim(key, where, statement, measured, verdict, links, sd.runs, rule, (sd.seed,))


@guarded_claim
def swarm_limit_claim(sd: StudyData) -> Claim:
    key, where = "S53_LIMIT", "§5.3 + Theorem 3 (this suite)"
    statement = (
        f"For every swarm size M the default method ends within {SWARM_LIMIT_MARGIN:g}× the tr CRLB of a UAA of M "
        "on R_l (≈ 400/M m² for Table 1's noise)."
    )
    links = (("Fig 6", "#swarm_size_rmse"),)
    rule = RULES["swarm_limit"]
    if not sd.ok:
        return not_run_claim(key, where, statement, sd, links, rule)
    df = sd.df[sd.df["policy"] == "suite"]
    if df.empty:
        return Claim(key, where, statement, "no suite policy in the results.", "not run", links, None, rule)
    parts, verdicts = [], []
    for M, g in df.groupby("M", sort=True):
        last = g[g["step"] == g["step"].max()]
        bound = uaa_limit(sd, "suite", int(M))
        iv = bootstrap(median_of, last.groupby("run")["crlb_trace"].first().to_numpy(float))
        verdicts.append(interval_verdict(iv, SWARM_LIMIT_MARGIN * bound))
        parts.append(
            f"M = {int(M)}: median tr CRLB at step K = {iv.text(unit='m²')} against {SWARM_LIMIT_MARGIN:g} × "
            f"{num(bound)} m² = {num(SWARM_LIMIT_MARGIN * bound)} m²"
        )
    return Claim(key, where, statement, "; ".join(parts) + f" ({size_text(sd)}).", combine(verdicts), links,
                 sd.runs, rule, (sd.seed,))  # fmt: skip
