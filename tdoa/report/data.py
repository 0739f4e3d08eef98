"""Saved study results as the report sees them: discovery, tolerant loading, the study registry.

The report reads ``RESULTS/<study>/results.parquet``, ``config.json`` and ``manifest.json``
(written by :func:`tdoa.io.save_results`) and nothing else; it never simulates. A study
whose folder is missing, or whose files cannot be read or lack the columns the report
needs, is recorded as not run (with the reason) instead of failing the build.

Several seeds of a study: ``RESULTS/<study>/`` holds the primary run (any seed, usually 0)
and ``RESULTS/seeds/<seed>/<study>/`` one more run each, e.g. written by
``tdoa study distance_rule --seed 1 --out results/seeds/1``. They become the primary's
:attr:`StudyData.replicas`; the §5 claims judge every seed and report a verdict that
changes between seeds as such. Figures show the primary run only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["STUDIES", "StudySpec", "StudyData", "load_study", "load_studies", "scenarios_of", "settings_of"]


@dataclass(frozen=True)
class StudySpec:
    """One study of the suite: where it sits in the paper and what its frame must hold."""

    name: str
    section: str
    title: str
    required: tuple[str, ...]


_MC = ("policy", "M", "run", "step", "t", "x_true", "y_true", "err")

#: Every study the report knows, in report order.
STUDIES: dict[str, StudySpec] = {
    s.name: s
    for s in (
        StudySpec("static_geometry", "§3, Figs 1–2", "Optimal static geometry", ("panel", "layout", "x", "y", "value")),
        StudySpec("angle_rule", "§5.1, Fig 4", "Angle rule (constant noise, turn limit only)", _MC),
        StudySpec("distance_rule", "§5.2, Fig 5", "Distance rule + angle rule (all constraints)", _MC),
        StudySpec("swarm_size", "§5.3, Fig 6", "Number of UAVs M = 3, 4, 5", _MC),
        StudySpec("dynamic_emitter", "§5.4, Fig 7", "Constant-velocity emitter", _MC),
        StudySpec(
            "estimator_efficiency",
            "§3.2 (estimators)",
            "Single-snapshot estimator efficiency",
            ("geometry", "sigma0", "estimator", "rmse", "crlb_rmse"),
        ),
    )
}


@dataclass(frozen=True, eq=False)
class StudyData:
    """A study's saved results, or why they are not available (``df is None``)."""

    spec: StudySpec
    folder: Path
    df: pd.DataFrame | None = None
    config: dict[str, Any] = field(default_factory=dict)
    manifest: dict[str, Any] = field(default_factory=dict)
    reason: str | None = None  # why the study counts as not run
    replicas: tuple[StudyData, ...] = ()  # the same study at other seeds (RESULTS/seeds/<seed>/<study>/)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def ok(self) -> bool:
        return self.df is not None

    @property
    def seed(self) -> int | str:
        """The root seed of the run (the manifest's, else the ``seeds/<seed>`` folder name, else "?")."""
        value = self.manifest.get("seed")
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        parent = self.folder.parent
        return parent.name if parent.parent.name == "seeds" else "?"

    @property
    def scenarios(self) -> dict[str, dict[str, Any]]:
        return scenarios_of(self.config)

    @property
    def runs(self) -> int | None:
        """Monte Carlo runs per policy (distinct ``run`` ids), or the manifest's count."""
        if self.df is not None and "run" in self.df.columns:
            return int(self.df["run"].nunique())
        value = self.manifest.get("runs")
        return int(value) if isinstance(value, int) else None

    def scenario_value(self, *keys: str, default: Any = None) -> Any:
        """A nested value (e.g. ``"planner", "R_l"``) from the first scenario that has it."""
        for scen in self.scenarios.values():
            node: Any = scen
            for k in keys:
                node = node.get(k) if isinstance(node, dict) else None
            if node is not None:
                return node
        return default


def scenarios_of(config: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``label -> scenario dict`` from a ``config.json``.

    The current format is ``{"study", "scenarios": {label: scenario}, "policies"}``; an older
    bare scenario dict (the output of :func:`tdoa.scenario.scenario_to_dict`: it has
    ``noise`` and ``planner``) counts as one scenario labelled ``"default"``. A study without
    scenarios (static_geometry, estimator_efficiency) gives ``{}``: see :func:`settings_of`.
    """
    if not isinstance(config, dict) or not config:
        return {}
    scen = config.get("scenarios")
    if isinstance(scen, dict):
        return {str(k): v for k, v in scen.items() if isinstance(v, dict)}
    if "planner" in config and "noise" in config:
        return {"default": config}
    return {}


def settings_of(config: dict[str, Any]) -> dict[str, Any]:
    """The study-level settings of a ``config.json``: everything but the scenarios and the policy table."""
    if not isinstance(config, dict) or scenarios_of(config).get("default") is config:
        return {}
    return {k: v for k, v in config.items() if k not in ("scenarios", "policies", "study")}


def _read_json(path: Path) -> tuple[dict[str, Any], str | None]:
    if not path.is_file():
        return {}, f"{path.name} missing"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return {}, f"{path.name} unreadable ({exc})"
    return (data, None) if isinstance(data, dict) else ({}, f"{path.name} is not a JSON object")


def load_study(results_dir: str | Path, name: str) -> StudyData:
    """Load ``results_dir/name``; never raises for missing or malformed files."""
    spec = STUDIES.get(name) or StudySpec(name, "", name, ())
    folder = Path(results_dir) / name
    parquet = folder / "results.parquet"
    config, _ = _read_json(folder / "config.json")
    manifest, _ = _read_json(folder / "manifest.json")
    if not parquet.is_file():
        why = "no results folder" if not folder.is_dir() else "results.parquet missing"
        return StudyData(spec, folder, None, config, manifest, why)
    try:
        df = pd.read_parquet(parquet)
    except Exception as exc:  # any reader failure makes the study "not run", not a crashed report
        return StudyData(spec, folder, None, config, manifest, f"results.parquet unreadable ({type(exc).__name__})")
    missing = [c for c in spec.required if c not in df.columns]
    if missing:
        return StudyData(spec, folder, None, config, manifest, f"results.parquet lacks columns {missing}")
    if df.empty:
        return StudyData(spec, folder, None, config, manifest, "results.parquet has no rows")
    return StudyData(spec, folder, df, config, manifest, None)


def load_studies(results_dir: str | Path) -> dict[str, StudyData]:
    """Every registered study (missing ones included, as not run), in report order.

    Extra seeds under ``results_dir/seeds/<seed>/<study>/`` that loaded are attached to the
    primary as :attr:`StudyData.replicas` (ordered by seed); a seed folder without the study is skipped.
    """
    root = Path(results_dir)
    seed_dirs = sorted((p for p in (root / "seeds").glob("*") if p.is_dir()), key=lambda p: (len(p.name), p.name))
    out = {}
    for name in STUDIES:
        primary = load_study(root, name)
        extra = tuple(sd for d in seed_dirs if (d / name).is_dir() for sd in [load_study(d, name)] if sd.ok)
        out[name] = replace(primary, replicas=extra) if extra and primary.ok else primary
    return out
