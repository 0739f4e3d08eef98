"""The "Numerical faults" table: per Monte Carlo study and policy, the fault counts over all runs and steps.

Each episode (one ``(policy, M, run)`` of a study's ``results.parquet``) is counted by
:func:`tdoa.sweep.fault_counts`, the same function that fills a sweep's ``faults.parquet``;
the table sums those counts per policy and counts the runs with any numerical fault. Finished
sweeps under ``results/sweeps/<name>/`` add their rows from ``faults.parquet``.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..sweep import FAULT_COLUMNS, FAULT_KINDS, fault_counts
from .data import StudyData
from .model import Table

__all__ = ["FAULT_STUDIES", "FAULT_NOTES", "fault_table", "policy_faults", "sweep_faults"]

#: Studies whose results are closed-loop episodes with per-step status columns, in report order.
FAULT_STUDIES = ("angle_rule", "distance_rule", "swarm_size", "dynamic_emitter")

_EPISODE = ("policy", "M", "run")
_NEEDED = ("fix_status", "ekf_status", "plan_status", "crlb_trace", "err")
_KINDS = tuple(FAULT_COLUMNS[1:])  # every kind, n_faults last
_HEAD = ("study", "policy", "runs", "runs with a fault", "steps", *_KINDS)


def policy_faults(df: pd.DataFrame) -> pd.DataFrame:
    """Fault counts per policy (rows, in order of appearance) summed over its episodes.

    Columns: ``runs`` (episodes, one per policy, M and run), ``runs_with_fault`` (episodes
    with ``n_faults > 0``), ``n_steps`` and one column per kind of :data:`tdoa.sweep.FAULT_KINDS`.
    """
    keys, counts = zip(*((key, fault_counts(g)) for key, g in df.groupby(list(_EPISODE), sort=False)), strict=True)
    per_episode = pd.DataFrame(list(counts), index=pd.MultiIndex.from_tuples(keys, names=_EPISODE))
    by_policy = per_episode.groupby(level=0, sort=False)
    out = by_policy[list(FAULT_COLUMNS)].sum()
    out.insert(0, "runs_with_fault", by_policy["n_faults"].agg(lambda s: int((s > 0).sum())))
    out.insert(0, "runs", by_policy.size())
    return out.loc[pd.unique(df["policy"])]


def sweep_faults(results_dir: str | Path) -> dict[str, pd.DataFrame | str]:
    """``results_dir/sweeps/<name>/faults.parquet`` of each finished sweep (or why it cannot be read), by name."""
    out: dict[str, pd.DataFrame | str] = {}
    for path in sorted(Path(results_dir).glob("sweeps/*/faults.parquet")):
        try:
            out[path.parent.name] = pd.read_parquet(path)
        except Exception as exc:  # a damaged file is reported, not a crashed report
            out[path.parent.name] = f"faults.parquet unreadable ({type(exc).__name__})"
    return out


def _sweep_rows(name: str, faults: pd.DataFrame | str, blank: tuple[str, ...]) -> list[tuple[object, ...]]:
    """A sweep's rows from its faults.parquet (already one row of :func:`fault_counts` per episode)."""
    label = f"sweep {name}"
    if isinstance(faults, str) or not {"policy", "status", *FAULT_COLUMNS} <= set(faults.columns):
        return [(label, f"not available: {faults if isinstance(faults, str) else 'faults.parquet lacks columns'}",
                 *blank)]  # fmt: skip
    rows = []
    for policy, g in faults.groupby("policy", sort=False):
        hit = int(((g["n_faults"] > 0) | (g["status"] != "ok")).sum())
        rows.append((label, policy, len(g), hit, int(g["n_steps"].sum()), *(int(g[k].sum()) for k in _KINDS)))
    return rows


def fault_table(studies: dict[str, StudyData], sweeps: dict[str, pd.DataFrame | str] | None = None) -> Table:
    """The report's table: one row per (study, policy), a study not run (or without status columns) one row;
    then one row per (sweep, policy) of ``sweeps`` (:func:`sweep_faults`)."""
    rows: list[tuple[object, ...]] = []
    blank = ("",) * (len(_HEAD) - 2)
    for name in FAULT_STUDIES:
        sd = studies.get(name)
        if sd is None or not sd.ok:
            rows.append((name, f"not run ({sd.reason if sd is not None else 'not loaded'})", *blank))
            continue
        lacking = [c for c in _NEEDED if c not in sd.df.columns]
        if lacking:
            rows.append((name, f"not available: the results lack {lacking}", *blank))
            continue
        table = policy_faults(sd.df)
        for policy, r in table.iterrows():
            rows.append((name, policy, int(r["runs"]), int(r["runs_with_fault"]), int(r["n_steps"]),
                         *(int(r[k]) for k in _KINDS)))  # fmt: skip
    for name, faults in (sweeps or {}).items():
        rows += _sweep_rows(name, faults, blank)
    caption = (
        "Steps with each fault, summed over all runs and steps of a policy (tdoa.sweep.fault_counts per episode); "
        "a run is one episode (policy, M, run; in a sweep also its point); a sweep's episode that raised counts as "
        "a run with a fault (faults.parquet status failed)."
    )
    return Table(_HEAD, tuple(rows), caption)


#: The explanations shown under the table: (kind, what it counts).
FAULT_NOTES = tuple(FAULT_KINDS.items())
