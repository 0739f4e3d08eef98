"""Sweep configuration: the sweepable keys, the base scenarios, :class:`SweepSpec`, TOML loading and validation.

A sweep's TOML file (``studies/sweeps/example.toml``)::

    name = "example"            # label: the ``study`` column and the default folder name
    study = "table1"            # base scenario: a key of BASES
    policies = ["planned", "straight"]
    runs = 2                    # Monte Carlo runs per point and policy
    seed = 0
    steps = 30                  # episode length (default: the base's 150)

    [grid]                      # cartesian product, first key slowest ...
    M = [3, 4, 5]
    noise.sigma0 = [1.0, 10.0]

    # [[points]]                # ... or explicit points (keys may differ between points)
    # M = 3
    # [fixed]                   # overrides for every point (not result columns)
    # planner.u_max_deg = 20.0  # every PlannerConfig field is a key: planner.horizon, planner.orbit, ...
    # gate = 9.21               # and the closed loop's settings: estimator, acquire, init_covariance, gate, ...

:func:`validate_sweep` checks everything before any work and reports every problem, one
line each (under 200 characters), naming the key as written, the value and the allowed range
(:class:`SweepConfigError`); an unknown key gets the nearest valid one (:func:`did_you_mean`).
A sweep is counted before any point is built: more than :data:`MAX_POINTS` points or
:data:`MAX_EPISODES` episodes is refused.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
import re
import tomllib
import typing
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .noise import ConstantNoise, DistanceDependentNoise
from .planner import CONSTRAINTS, STRATEGIES, PlannerConfig
from .scenario import ACQUIRE, ESTIMATORS, INIT_COVARIANCES, Scenario, paper_scenario, scenario_problems

__all__ = [
    "BASES",
    "KEYS",
    "MAX_EPISODES",
    "MAX_POINTS",
    "POLICIES",
    "SCENARIO_KEYS",
    "Key",
    "SweepSpec",
    "SweepConfigError",
    "validate_sweep",
    "sweep_problems",
    "spec_from_dict",
    "load_sweep_toml",
    "point_scenario",
    "did_you_mean",
    "json_value",
]

#: Policy names a sweep may use (:func:`tdoa.simulate.make_policy`).
POLICIES = ("planned", "straight", "grid")


def _angle_rule(M: int) -> Scenario:
    base = paper_scenario(M, noise=ConstantNoise(10.0))
    return dataclasses.replace(base, planner=dataclasses.replace(PlannerConfig(), constraints=()))


#: Base scenarios: name -> (what it is, builder of the M-UAV scenario).
BASES = {
    "table1": ("§5.2, Table 1: distance-dependent noise, all constraints, static emitter", paper_scenario),
    "table1_cv": ("§5.4: Table 1 with the constant-velocity emitter", lambda M: paper_scenario(M, emitter="cv")),
    "angle_rule": ("§5.1: constant noise sigma = 10 m, turn-rate limit only", _angle_rule),
}


@dataclass(frozen=True)
class Key:
    """One sweepable setting: its type, unit, allowed range and meaning."""

    kind: type  # int, float, bool, str, or list (a list of names from ``choices``)
    unit: str = ""
    low: float | None = None  # inclusive unless low_open
    high: float | None = None
    low_open: bool = False
    choices: tuple = ()
    doc: str = ""
    optional: bool = False  # the string "none" stands for None (TOML has no null)

    def allowed(self, name: str) -> str:
        """The allowed range as text, e.g. ``0 < planner.u_max_deg <= 180 [deg]``."""
        unit = f" [{self.unit}]" if self.unit else ""
        if self.kind is list:
            return f"a list of distinct names from {list(self.choices)}"
        if self.choices:
            return f"one of {list(self.choices)}"
        kind = {int: "integer", float: "finite number", bool: "true or false", str: "string"}[self.kind]
        lo = "" if self.low is None else f"{self.low:g} {'<' if self.low_open else '<='} "
        hi = "" if self.high is None else f" <= {self.high:g}"
        return f"{kind} {lo}{name}{hi}{unit}" if (lo or hi) else f"{kind} {name}{unit}"

    def check(self, value: Any) -> str | None:
        """The problem with ``value``, or None."""
        if self.kind is bool:
            return None if isinstance(value, bool) else "not true/false"
        if self.kind is list:
            if not (isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)):
                return "not a list of names"
            return None if set(value) <= set(self.choices) and len(set(value)) == len(value) else "not allowed names"
        if self.kind is str:
            if not isinstance(value, str):
                return "not a string"
            return None if value in self.choices or not self.choices else "not an allowed choice"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return "not a number"
        if self.kind is int and not isinstance(value, int):
            return "not an integer"
        if not math.isfinite(value):
            return "not finite"
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return "out of range"
        if self.high is not None and value > self.high:
            return "out of range"
        return None


#: Ranges, choices, units and meanings of the PlannerConfig fields as ``planner.<field>`` keys
#: (``u_max`` as ``planner.u_max_deg``). A field missing here is still a key (:func:`_planner_keys`),
#: checked for its type here and for its range by PlannerConfig itself.
_PLANNER_LIMITS: dict[str, dict[str, Any]] = {
    "v0": dict(unit="m/s", low=0, low_open=True, doc="flight speed"),
    "T": dict(unit="s", low=0, low_open=True, doc="waypoint interval (the EKF's dt follows it)"),
    "strategy": dict(choices=STRATEGIES, doc="the planner make_planner builds (trajectory: this suite's default)"),
    "u_max_deg": dict(unit="deg", low=0, high=180, low_open=True, doc="turn limit per step, eq (52)"),
    "R_h": dict(unit="m", low=0, low_open=True, doc="maximum UAV-emitter distance, eq (53)"),
    "R_l": dict(unit="m", low=0, low_open=True, doc="minimum UAV-emitter distance, eq (54)"),
    "c_h": dict(unit="m", low=0, low_open=True, doc="communication range, eq (55)"),
    "c_l": dict(unit="m", low=0, low_open=True, doc="minimum UAV-UAV separation, eq (56)"),
    "gamma": dict(low=0, doc="log-barrier weight, eq (58)"),
    "crlb_steps": dict(low=0, doc="objective 'posterior': tr J^-1 up to this step, eq (51)"),
    "variance_term": dict(doc="objective with J1 + J2 (true) or J1 only"),
    "turn_handling": dict(choices=("bounds", "clip"), doc="turn limit as bounds, or the paper's clip"),
    "constraints": dict(choices=CONSTRAINTS, doc="which of eq (53)-(56) enter the barrier"),
    "viability": dict(doc="escape-turn wall: the next waypoint must leave a way to stay in [R_l, R_h]"),
    "grid_levels": dict(low=2, doc="heading changes per UAV in the initial grid search"),
    "max_iter": dict(low=0, doc="L-BFGS-B refinement iterations (0: off)"),
    "refine_levels": dict(low=0, doc="coordinate refinement levels (0: off, else >= 2)"),
    "refine_sweeps": dict(low=1, doc="coordinate refinement sweeps"),
    "horizon": dict(low=1, doc="steps over which a heading set is scored (paper: 1)"),
    "horizon_stride": dict(low=1, doc="horizon sampled every this many steps"),
    "horizon_max": dict(low=1, doc="extended horizon up to the steps to reach R_l (> horizon: on)"),
    "continuation": dict(choices=("orbit", "project"), doc="horizon path beyond the circle R_l"),
    "objective": dict(choices=("crlb", "posterior"), doc="tr (mean J)^-1, or the paper's posterior, eq (51)"),
    "orbit": dict(choices=("ccw", "cw", "none"), doc="co-rotation rule about the estimate ('none': off, the paper)"),
    "orbit_zone": dict(unit="m", low=0, doc="band outside R_l where the co-rotation rule applies (2 rho)"),
    "range_sigma": dict(low=0, doc="robust range margins in predicted std. devs. (0: off)"),
    "range_margin_cap": dict(unit="m", low=0, doc="upper bound of the robust range margin"),
    "transit": dict(choices=("fan", "none"), doc="far-field transit ('none': off; the base table1 flies the fan)"),
    "transit_angle": dict(
        unit="rad", low=0, high=float(np.pi / 2), low_open=True, doc="the fan's outer UAVs fly this far off the bearing"
    ),
    "transit_rtol": dict(low=0, high=1, low_open=True, doc="transit hand-over: range std. dev. / distance below this"),
}


def _planner_keys() -> dict[str, Key]:
    """One ``planner.<field>`` key per :class:`~tdoa.planner.PlannerConfig` field, its kind from the field's type."""
    hints = typing.get_type_hints(PlannerConfig)
    keys = {}
    for f in dataclasses.fields(PlannerConfig):
        hint, name = hints[f.name], "u_max_deg" if f.name == "u_max" else f.name
        args = typing.get_args(hint)
        if typing.get_origin(hint) is tuple:
            kind = list
        else:
            kind = next(a for a in args if a is not type(None)) if args else hint
        keys[f"planner.{name}"] = Key(kind, optional=type(None) in args, **_PLANNER_LIMITS.get(name, {}))
    return keys


#: The sweepable keys (TOML ``[grid]``, ``[[points]]`` and ``[fixed]``): every PlannerConfig field among them.
KEYS: dict[str, Key] = {
    "M": Key(int, "", 3, 8, doc="number of UAVs (initial_positions has start layouts for 3..8)"),
    "start_distance": Key(
        float, "m", 0, None, True, doc="emitter to start-layout centroid; the layout moves along that line (11094 m)"
    ),
    "noise.sigma0": Key(float, "m", 0, None, True, doc="range std. dev. at r <= r0 (constant noise: sigma)"),
    "noise.snr0_db": Key(float, "dB", doc="SNR0 at fixed a (eq 5-6), so sigma0 = sqrt(a/SNR0) moves with it"),
    "noise.r0": Key(float, "m", 0, None, True, doc="noise knee r0 of eq (6)"),
    **_planner_keys(),
    "estimator": Key(str, choices=ESTIMATORS, doc="source of the per-step fix"),
    "acquire": Key(str, choices=ACQUIRE, doc="the fix while acquiring: global ML search, or as the estimator"),
    "init_covariance": Key(str, choices=INIT_COVARIANCES, doc="the track's initial covariance (init_std: 'fixed')"),
    # the closed loop's own settings (Scenario fields of the same names)
    "sdp_reweight": Key(int, "", 0, None, doc="extra SDP solves with Sigma at the latest fix"),
    "gate": Key(float, "", 0, None, True, doc="chi-square gate (2 dof) of a fix against the track (13.82: 99.9%)"),
    "max_fix_range": Key(float, "m", 0, None, True, doc="a fix farther than this from the swarm centroid is not used"),
    "reinit_after": Key(int, "", 1, None, doc="consecutive untaken usable fixes that restart the track"),
    "init_std": Key(float, "m", 0, None, True, doc="std. dev. per axis of the track's initial covariance"),
    "ambiguous_fixes": Key(str, choices=("track", "drop"), doc="use a two-root (M = 3) fix once a track exists"),
    "emitter_accel_std": Key(float, "m/s^2", 0, None, doc="emitter's white-noise acceleration (0: the paper)"),
}

#: The keys that set a :class:`~tdoa.scenario.Scenario` field of the same name.
SCENARIO_KEYS = ("estimator", "acquire", "init_covariance", "sdp_reweight", "gate", "max_fix_range",
                 "reinit_after", "init_std", "ambiguous_fixes", "emitter_accel_std")  # fmt: skip

_TOP = ("name", "study", "policies", "runs", "seed", "steps", "grid", "points", "fixed")

#: Most parameter points in one sweep: each point's scenario is built and checked before any work.
MAX_POINTS = 10_000
#: Most episodes (points x policies x runs) in one sweep.
MAX_EPISODES = 1_000_000


def did_you_mean(name: str, candidates: Sequence[str]) -> str | None:
    """The candidate nearest to ``name``, or None: the one with the same last dotted part
    (``sigma0`` -> ``noise.sigma0``), else the one that extends it (``planner.u_max`` ->
    ``planner.u_max_deg``), else the closest by :func:`difflib.get_close_matches` over whole
    names, then over last parts."""
    tail = name.rsplit(".", 1)[-1]
    same = [c for c in candidates if c.rsplit(".", 1)[-1] == tail]
    if len(same) == 1:
        return same[0]
    longer = [c for c in candidates if c.startswith(name) or c.rsplit(".", 1)[-1].startswith(tail)]
    if len(longer) == 1:  # planner.u_max -> planner.u_max_deg, reinit -> reinit_after
        return longer[0]
    close = difflib.get_close_matches(name, candidates, n=1, cutoff=0.6)
    if close:
        return close[0]
    tails = {c.rsplit(".", 1)[-1]: c for c in candidates}
    close = difflib.get_close_matches(tail, list(tails), n=1, cutoff=0.7)
    return tails[close[0]] if close else None


def _short(value: Any, width: int = 48) -> str:
    """``repr(value)`` cut to ``width`` characters (a message stays one short line)."""
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _unknown(where: str, key: str, candidates: Sequence[str], allowed: str) -> str:
    group = [c for c in candidates if c.startswith(f"{key}.")]
    if group:  # ``planner = ...``: the name of a group of keys
        return f"{where}{key}: a group of keys, not a key; allowed: {key}.<name>, e.g. {', '.join(group[:3])}"
    guess = did_you_mean(key, candidates)
    hint = f"did you mean {guess}? " if guess else ""
    return f"{where}{key}: unknown key; {hint}allowed: {allowed}"


class SweepConfigError(ValueError):
    """Bad sweep input; ``problems`` holds one line per problem (each names key, value, allowed range)."""

    def __init__(self, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


def _items(value: Any) -> Any:
    return tuple(value.items()) if isinstance(value, Mapping) else value


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: base scenario, policies, Monte Carlo size, and the parameter points.

    Attributes
    ----------
    name : str
        Label (the ``study`` column; default folder name). Letters, digits, ``_ . -``.
    study : str
        Base scenario, a key of :data:`BASES`.
    policies : tuple of str
        Policy names (``planned``, ``straight``, ``grid``).
    n_runs, seed : int
        Monte Carlo runs per (point, policy) and the root seed (TOML ``runs``, ``seed``).
    n_steps : int or None
        Episode length (TOML ``steps``); None keeps the base's 150.
    grid : tuple of (key, values)
        Cartesian product, first key slowest (a dict is accepted).
    points : tuple of tuple of (key, value)
        Explicit points instead of a grid (dicts accepted).
    fixed : tuple of (key, value)
        Overrides applied to every point (not columns of the result).
    """

    name: str = "sweep"
    study: str = "table1"
    policies: tuple[str, ...] = ("planned", "straight")
    n_runs: int = 2
    seed: int = 0
    n_steps: int | None = None
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    points: tuple[tuple[tuple[str, Any], ...], ...] = ()
    fixed: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.policies, list):
            object.__setattr__(self, "policies", tuple(self.policies))
        grid = _items(self.grid)
        if isinstance(grid, (tuple, list)):
            grid = tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in grid)
        object.__setattr__(self, "grid", grid)
        points = self.points
        if isinstance(points, (tuple, list)):
            points = tuple(_items(p) for p in points)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "fixed", _items(self.fixed))

    @property
    def swept_keys(self) -> list[str]:
        """The keys that vary across points (the result's parameter columns, ``M`` aside)."""
        if self.grid:
            return [k for k, _ in self.grid]
        return list(dict.fromkeys(k for p in self.points for k, _ in p))

    @property
    def n_points(self) -> int:
        """The number of parameter points, counted without building them (product of the grid's lengths)."""
        if self.grid:
            return math.prod(len(v) for _, v in self.grid)
        return len(self.points) if self.points else 1

    def iter_overrides(self) -> Iterator[dict[str, Any]]:
        """The swept overrides of each point, in point order, one at a time (one empty point without grid or points)."""
        if self.grid:
            keys = [k for k, _ in self.grid]
            return (dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in self.grid)))
        if self.points:
            return (dict(p) for p in self.points)
        return iter([{}])

    def overrides(self) -> list[dict[str, Any]]:
        """:meth:`iter_overrides` as a list (for a sweep that passed :func:`validate_sweep`: at most MAX_POINTS)."""
        return list(self.iter_overrides())

    def to_dict(self) -> dict[str, Any]:
        """The spec in the TOML's shape (values coerced to their key's type): ``sweep.json``'s ``spec``."""
        return {
            "name": self.name,
            "study": self.study,
            "policies": list(self.policies),
            "runs": self.n_runs,
            "seed": self.seed,
            "steps": self.n_steps,
            "grid": {k: [json_value(k, x) for x in v] for k, v in self.grid},
            "points": [{k: json_value(k, x) for k, x in p} for p in self.points],
            "fixed": {k: json_value(k, x) for k, x in self.fixed},
        }


def json_value(key: str, value: Any) -> Any:
    """``value`` in its key's JSON-stable form: floats as float, name lists as list."""
    spec = KEYS.get(key)
    if spec is not None and spec.kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if spec is not None and spec.kind is list and isinstance(value, tuple):
        return list(value)
    return value


def _flatten(table: Any, prefix: str = "") -> Any:
    """TOML tables nest dotted keys (``noise.sigma0 = ...``); flatten them back to dotted names."""
    if not isinstance(table, Mapping):
        return table
    out = {}
    for k, v in table.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def spec_from_dict(data: Mapping[str, Any], *, name: str = "sweep") -> SweepSpec:
    """A validated :class:`SweepSpec` from TOML-shaped data (``runs``, ``seed``, ``steps``, ``[grid]``, ...)."""
    allowed = f"one of {', '.join(_TOP)}"
    problems = []
    for k in data:
        if k in _TOP:
            continue
        if k in KEYS or any(key.startswith(f"{k}.") for key in KEYS):  # M = 3, or noise.sigma0 = 1 (nests as noise)
            problems.append(f"{k}: a sweep key at the top level; allowed: under [grid], [[points]] or [fixed]")
        else:
            problems.append(_unknown("", k, _TOP, allowed))
    for table in ("grid", "fixed"):
        if table in data and not isinstance(data[table], Mapping):
            problems.append(f"{table} = {_short(data[table])}: not a table; allowed: a table of key = value(s)")
    points = data.get("points", [])
    if not (isinstance(points, list) and all(isinstance(p, Mapping) for p in points)):
        problems.append(f"points = {_short(points)}: not an array of tables; allowed: [[points]] of key = value")
        points = []
    if problems:
        raise SweepConfigError(problems)
    spec = SweepSpec(
        name=data.get("name", name),
        study=data.get("study", "table1"),
        policies=data.get("policies", ("planned", "straight")),
        n_runs=data.get("runs", 2),
        seed=data.get("seed", 0),
        n_steps=data.get("steps"),
        grid=_flatten(data.get("grid", {})),
        points=tuple(_flatten(p) for p in points),
        fixed=_flatten(data.get("fixed", {})),
    )
    return validate_sweep(spec)


def load_sweep_toml(path: str | Path, **overrides: Any) -> SweepSpec:
    """Read and validate a sweep config (tomllib); ``overrides`` (``runs=``, ``seed=``, ``steps=``) win."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SweepConfigError([f"config = {str(path)!r}: no such file; allowed: a readable TOML file"]) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, IsADirectoryError) as exc:
        msg = " ".join(str(exc).split())[:80]
        shown = str(path) if len(str(path)) <= 40 else f".../{path.name}"
        raise SweepConfigError([f"config = {shown!r}: not valid TOML ({msg}); allowed: a TOML file"]) from None
    flags = {k: v for k, v in overrides.items() if v is not None}
    data.update(flags)
    try:
        return spec_from_dict(data, name=path.stem)
    except SweepConfigError as exc:  # a value from a flag is named as the user wrote it: --runs, not runs
        raise SweepConfigError([_flag_named(line, flags) for line in exc.problems]) from None


def _flag_named(line: str, flags: Mapping[str, Any]) -> str:
    for k in flags:
        if line.startswith(f"{k} = "):
            return f"--{k}{line[len(k) :]}".replace(f"integer {k} >=", f"integer --{k} >=")
    return line


def _top_problems(spec: SweepSpec) -> list[str]:
    out = []

    def integer(label: str, value: Any, low: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            out.append(f"{label} = {value!r}: not an integer >= {low}; allowed: integer {label} >= {low}")

    if not (isinstance(spec.name, str) and re.fullmatch(r"[A-Za-z0-9_.-]+", spec.name)):
        out.append(f"name = {spec.name!r}: not a plain name; allowed: letters, digits, '_', '.', '-'")
    if spec.study not in BASES:
        guess = did_you_mean(spec.study, list(BASES)) if isinstance(spec.study, str) else None
        hint = f"did you mean {guess}? " if guess else ""
        out.append(f"study = {_short(spec.study)}: unknown base scenario; {hint}allowed: one of {list(BASES)}")
    pol = spec.policies
    if not (isinstance(pol, tuple) and pol and all(isinstance(p, str) for p in pol)):
        shown = _short(list(pol) if isinstance(pol, tuple) else pol)
        out.append(f"policies = {shown}: not a non-empty list of names; allowed: a list from {list(POLICIES)}")
    else:
        bad = [p for p in pol if p not in POLICIES]
        if bad or len(set(pol)) != len(pol):
            guess = did_you_mean(bad[0], POLICIES) if bad else None
            why = (f"unknown {bad}" + (f" (did you mean {guess}?)" if guess else "")) if bad else "duplicate names"
            out.append(f"policies = {list(pol)!r}: {why}; allowed: distinct names from {list(POLICIES)}")
    integer("runs", spec.n_runs, 1)
    integer("seed", spec.seed, 0)
    if spec.n_steps is not None:
        integer("steps", spec.n_steps, 1)
    return out


def _value_problems(where: str, key: str, values: Sequence[Any]) -> list[str]:
    if key not in KEYS:
        return [_unknown(where, key, list(KEYS), "a sweep key (tdoa sweep --help lists them)")]
    spec, out = KEYS[key], []
    for v in values:
        problem = spec.check(v)
        if problem:
            out.append(f"{where}{key} = {_short(v)}: {problem}; allowed: {spec.allowed(key)}")
    return out


#: PlannerConfig speaks of ``u_max`` in degrees in its messages; the sweep key is ``planner.u_max_deg``.
_U_MAX_DEG = re.compile(r"planner\.u_max (=|>=|<=) (\S+) deg")
_TURN = re.compile(
    r"(planner\.u_max_deg = \S+) with .*?: the tightest turn has radius (\S+) m > (planner\.R_h = \S+ m), "
    r"so no UAV can stay within R_h \((.*?)\); allowed: .*?, i\.e\. (.*)"
)


_START_WORST = re.compile(r" m \(the (closest|farthest|widest) start (range|pair)\)")


def _as_written(line: str) -> str:
    """A scenario problem in the sweep's terms: ``planner.u_max_deg`` as the key is written, the
    turn-radius explanation cut to its numbers (one short line)."""
    line = _U_MAX_DEG.sub(r"planner.u_max_deg \1 \2", line)
    line = _START_WORST.sub(" m", line)  # the line already names the UAV(s) and the distance
    m = _TURN.fullmatch(line)
    if m:
        line = f"{m[1]}: tightest turn radius {m[2]} m > {m[3]} ({m[4]}); allowed: {m[5]}"
    return line


def _point_problems(spec: SweepSpec, ov: dict[str, Any]) -> list[str]:
    """Combination rules and :func:`tdoa.scenario.scenario_problems` for one point's overrides."""
    base_noise = BASES[spec.study][1](4).noise  # M does not change the noise or the planner
    if isinstance(base_noise, ConstantNoise):
        bad = [k for k in ("noise.snr0_db", "noise.r0") if k in ov]
        if bad:
            return [
                f"{bad[0]} = {ov[bad[0]]!r}: study {spec.study!r} has constant noise; "
                "allowed: only noise.sigma0 with constant noise"
            ]
    if "noise.sigma0" in ov and "noise.snr0_db" in ov:
        return [
            f"noise.snr0_db = {ov['noise.snr0_db']!r} with noise.sigma0 = {ov['noise.sigma0']!r}: at fixed sigma0 "
            "SNR0 has no effect (eq 6: sigma^2 = sigma0^2 max(1, r/r0)^2); allowed: one of the two keys"
        ]
    base = BASES[spec.study][1](4).planner
    for lo, hi, eq in (("R_l", "R_h", "54 vs 53"), ("c_l", "c_h", "56 vs 55")):
        a, b = ov.get(f"planner.{lo}", getattr(base, lo)), ov.get(f"planner.{hi}", getattr(base, hi))
        if not a < b:
            return [
                f"planner.{lo} = {a!r} with planner.{hi} = {b!r}: not below it (eq {eq}); "
                f"allowed: planner.{lo} < planner.{hi}"
            ]
    try:
        sc = point_scenario(spec, ov)
    except ValueError as exc:
        msg = " ".join(str(exc).split())
        m = re.fullmatch(r"PlannerConfig\.(\w+) must be (.+); got (.+)", msg)
        if m and f"planner.{m[1]}" in KEYS:  # a range PlannerConfig checks itself (e.g. refine_levels 0 or >= 2)
            return [f"planner.{m[1]} = {m[3]}: rejected by PlannerConfig; allowed: {m[2]}"]
        return [_as_written(msg[:160])]
    return [_as_written(line) for line in scenario_problems(sc)]


def _size_problems(spec: SweepSpec) -> list[str]:
    """The sweep's size against :data:`MAX_POINTS` and :data:`MAX_EPISODES`, counted, never built."""
    n = spec.n_points
    if n > MAX_POINTS:
        shape = " x ".join(str(len(v)) for _, v in spec.grid) if spec.grid else "points"
        what = f"grid: {n:,} points ({shape})" if spec.grid else f"points: {n:,} points"
        what = what if len(what) <= 90 else f"grid: {n:,} points"
        return [f"{what}; allowed: at most {MAX_POINTS:,} points per sweep (split it into several sweeps)"]
    runs, policies = spec.n_runs, spec.policies
    if isinstance(runs, int) and not isinstance(runs, bool) and runs > 0 and isinstance(policies, tuple):
        episodes = n * len(policies) * runs
        if episodes > MAX_EPISODES:
            return [
                f"runs = {runs}: {n:,} points x {len(policies)} policies x {runs:,} runs = {episodes:,} episodes; "
                f"allowed: at most {MAX_EPISODES:,} episodes per sweep"
            ]
    return []


def sweep_problems(spec: SweepSpec) -> list[str]:
    """Everything wrong with ``spec``, one line each (empty when it can run)."""
    out = _top_problems(spec)
    grid, points, fixed = spec.grid, spec.points, spec.fixed
    shape_ok = isinstance(grid, tuple) and isinstance(points, tuple) and isinstance(fixed, tuple)
    if not shape_ok:
        out.append("grid, points, fixed: not tables; allowed: [grid] key = [values], [[points]], [fixed] key = value")
        return out
    for key, values in grid:
        if not isinstance(values, tuple):
            out.append(f"grid.{key} = {values!r}: not a list; allowed: a list of values, e.g. {key} = [a, b]")
            shape_ok = False
    if grid and points:
        out.append("grid and points: both given; allowed: a [grid] table or [[points]] entries, not both")
        shape_ok = False
    if shape_ok:
        out += _size_problems(spec)
        for key, values in grid:
            if not values:
                out.append(f"grid.{key} = []: no values; allowed: a non-empty list")
            elif len({repr(json_value(key, v)) for v in values}) != len(values):
                out.append(f"grid.{key} = {_short(list(values))}: duplicate values; allowed: distinct values")
            out += _value_problems("grid.", key, values)
    for i, p in enumerate(points):
        if not p:
            out.append(f"points[{i}] = {{}}: empty point; allowed: at least one key = value")
        for key, value in p:
            out += _value_problems(f"points[{i}].", key, [value])
    for key, value in fixed:
        out += _value_problems("fixed.", key, [value])
        if shape_ok and key in spec.swept_keys:
            out.append(f"fixed.{key} = {_short(value)}: also swept; allowed: a key in either fixed or the grid/points")
    if out or spec.study not in BASES:
        return out
    seen = 0
    for i, ov in enumerate(spec.iter_overrides()):
        for line in _point_problems(spec, {**dict(fixed), **ov}):
            seen += 1
            if seen <= 10:
                named = [k for k in ov if line.startswith(f"{k} = ")]
                label = ", ".join(f"{k}={_short(v, 16)}" for k, v in ov.items() if k not in named)
                label = label if len(label) <= 40 else label[:37] + "..."
                out.append(f"point {i}{f' ({label})' if label else ''}: {line}")
    if seen > 10:
        out.append(f"... and {seen - 10} more point problems of the same kinds")
    return out


def validate_sweep(spec: SweepSpec) -> SweepSpec:
    """Return ``spec`` if it can run; else :class:`SweepConfigError` with every problem, one line each.

    The rules: top-level types (``runs`` >= 1, ``seed`` >= 0, ``steps`` >= 1, known study and
    policies); every key in :data:`KEYS` with the type and range stated there (non-finite
    rejected; a planner value PlannerConfig itself refuses, e.g. ``refine_levels = 1``, too);
    grid lists non-empty and distinct; a key in ``fixed`` or the points, not both;
    ``noise.snr0_db``/``noise.r0`` only with distance-dependent noise and ``noise.snr0_db``
    not with ``noise.sigma0``; each point's scenario must construct (R_l < R_h, c_l < c_h)
    and pass :func:`tdoa.scenario.scenario_problems` (start within the active constraints,
    turn radius within R_h).
    """
    problems = sweep_problems(spec)
    if problems:
        raise SweepConfigError(problems)
    return spec


def point_scenario(spec: SweepSpec, overrides: Mapping[str, Any]) -> Scenario:
    """The scenario of one point: ``BASES[spec.study]`` for ``M``, then each override, then ``steps``."""
    ov = {k: json_value(k, v) for k, v in overrides.items()}
    sc = BASES[spec.study][1](ov.get("M", 4))
    noise = sc.noise
    if "noise.sigma0" in ov and isinstance(noise, ConstantNoise):
        noise = ConstantNoise(ov["noise.sigma0"])
    elif any(k.startswith("noise.") for k in ov):
        snr = ov.get("noise.snr0_db", noise.snr0_db)
        r0 = ov.get("noise.r0", noise.r0)
        a = ov["noise.sigma0"] ** 2 * 10.0 ** (snr / 10.0) if "noise.sigma0" in ov else noise.a
        noise = DistanceDependentNoise(a=a, snr0_db=snr, r0=r0)
    fields = {k.split(".", 1)[1]: _planner_value(k, v) for k, v in ov.items() if k.startswith("planner.")}
    if "u_max_deg" in fields:
        fields["u_max"] = float(np.deg2rad(fields.pop("u_max_deg")))
    if fields.keys() & {"v0", "T", "u_max"} and "orbit_zone" not in fields:
        if np.isclose(sc.planner.orbit_zone, 2.0 * sc.planner.turn_radius):  # the default 2 rho: follow the turn
            fields["orbit_zone"] = None
    planner = dataclasses.replace(sc.planner, **fields) if fields else sc.planner
    ekf = dataclasses.replace(sc.ekf, dt=planner.T) if "T" in fields else sc.ekf
    changes: dict[str, Any] = {"noise": noise, "planner": planner, "ekf": ekf}
    changes.update({k: ov[k] for k in SCENARIO_KEYS if k in ov})
    if spec.n_steps is not None:
        changes["n_steps"] = spec.n_steps
    if "start_distance" in ov:
        X = sc.start_positions
        e = np.array([sc.emitter_start[0], sc.emitter_start[2]])
        c = X.mean(axis=0) - e
        shift = (ov["start_distance"] / float(np.hypot(*c)) - 1.0) * c
        changes["uav_start"] = tuple(map(tuple, X + shift))
    return dataclasses.replace(sc, **changes)


def _planner_value(key: str, value: Any) -> Any:
    """A ``planner.*`` override as PlannerConfig takes it: name lists as tuples, ``"none"`` as None."""
    if KEYS[key].kind is list:
        return tuple(value)
    return None if KEYS[key].optional and value == "none" else value
