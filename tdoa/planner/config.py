"""Planner configuration, by kind: platform and Table 1 limits, safety rules, objective, search, transit.

:class:`PlannerConfig` holds every setting as a flat field (the form saved with a scenario and swept
as ``planner.<field>``); its fields come in five kinds, each a small frozen part that validates its
own fields and is read as ``config.platform``, ``config.safety``, ``config.scoring``,
``config.search`` and ``config.transit_rule``. :meth:`PlannerConfig.paper` is the paper's planner (eq 49-59).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .._validate import as_flag, as_integer, as_real

__all__ = ["CONSTRAINTS", "STRATEGIES", "TRANSITS", "Platform", "Safety", "Scoring", "Search", "Transit",
           "PlannerConfig"]  # fmt: skip

#: Names of the barrier constraints of eq (53)-(56).
CONSTRAINTS = ("range_high", "range_low", "comm", "collision")

#: Names of the search strategies a configuration can select (:func:`~tdoa.planner.strategy.make_planner`).
STRATEGIES = ("trajectory", "barrier", "grid")

#: Far-field transit rules a configuration can select (None: the planner from the first step).
TRANSITS = (None, "fan")


def _positive(part: object, name: str) -> None:
    value = as_real(getattr(part, name), f"PlannerConfig.{name}", low=0.0, strict=True, what="a finite number > 0")
    object.__setattr__(part, name, value)


def _non_negative(part: object, name: str) -> None:
    value = as_real(getattr(part, name), f"PlannerConfig.{name}", low=0.0, what="a finite number >= 0")
    object.__setattr__(part, name, value)


def _integer(part: object, name: str, low: int, what: str | None = None) -> None:
    object.__setattr__(part, name, as_integer(getattr(part, name), f"PlannerConfig.{name}", low, what=what))


def _flag(part: object, name: str) -> None:
    object.__setattr__(part, name, as_flag(getattr(part, name), f"PlannerConfig.{name}"))


def _choice(part: object, name: str, choices: tuple) -> None:
    value = getattr(part, name)
    if value not in choices:
        names = [repr(c) for c in choices]
        shown = ", ".join(names[:-1]) + f" or {names[-1]}" if len(names) <= 3 else f"one of {choices}"
        raise ValueError(f"PlannerConfig.{name} must be {shown}; got {value!r}")


@dataclass(frozen=True)
class Platform:
    """The UAVs and the limits they fly within (Table 1; eq 50, 52-56).

    v0 [m/s] speed, T [s] waypoint interval, u_max [rad] turn limit per step (eq 52); R_h, R_l [m]
    the largest and smallest UAV-emitter distance (eq 53-54, to the emitter *estimate*); c_h, c_l [m]
    the communication range and the safe UAV-UAV separation (eq 55-56).
    """

    v0: float
    T: float
    u_max: float
    R_h: float
    R_l: float
    c_h: float
    c_l: float

    def __post_init__(self) -> None:
        for name in ("v0", "T", "u_max", "R_h", "R_l", "c_h", "c_l"):
            _positive(self, name)
        if not self.u_max <= np.pi:
            raise ValueError(f"PlannerConfig.u_max must be <= pi rad per step; got {self.u_max!r}")
        if not self.R_l < self.R_h:
            raise ValueError(f"PlannerConfig.R_l must be < R_h; got R_l = {self.R_l!r}, R_h = {self.R_h!r}")
        if not self.c_l < self.c_h:
            raise ValueError(f"PlannerConfig.c_l must be < c_h; got c_l = {self.c_l!r}, c_h = {self.c_h!r}")

    @property
    def step_length(self) -> float:
        """Distance flown per waypoint interval, v0 T [m]."""
        return self.v0 * self.T

    @property
    def turn_radius(self) -> float:
        """Circumradius of the polygon flown turning at u_max every step, v0 T / (2 sin(u_max / 2)) [m]."""
        return 0.5 * self.step_length / np.sin(0.5 * self.u_max)


@dataclass(frozen=True)
class Safety:
    """Which constraints bind the plan and how (eq 53-59, and this project's walls).

    constraints: the margins of eq (53)-(56) in the log barrier; gamma: its weight (eq 58, on ln f).
    viability: the next waypoints must leave every UAV an escape turn at u_max that keeps the margins
    forever (a one-step plan can otherwise enter a state no admissible heading leaves). orbit: the
    co-rotation rule ("ccw", "cw" or None): near R_l every UAV flies the same way round, so that UAVs
    on one circle keep their spacing instead of having to pass each other; it applies within
    orbit_zone [m] outside R_l (None: 2 rho, room for a half turn). range_sigma: the range margins
    widened by range_sigma standard deviations of the predicted estimate, at most range_margin_cap [m].
    """

    constraints: tuple[str, ...]
    gamma: float
    viability: bool
    orbit: str | None
    orbit_zone: float | None
    range_sigma: float
    range_margin_cap: float

    def __post_init__(self) -> None:
        _non_negative(self, "gamma")
        if isinstance(self.constraints, str) or not isinstance(self.constraints, (tuple, list, set, frozenset)):
            raise ValueError(
                f"PlannerConfig.constraints must be a tuple of names from {CONSTRAINTS}; got {self.constraints!r}"
            )
        _flag(self, "viability")
        constraints = tuple(self.constraints)
        unknown = [c for c in constraints if c not in CONSTRAINTS]
        if unknown:
            raise ValueError(f"PlannerConfig.constraints must be a subset of {CONSTRAINTS}; got unknown {unknown}")
        object.__setattr__(self, "constraints", tuple(c for c in CONSTRAINTS if c in constraints))
        _choice(self, "orbit", ("ccw", "cw", None))
        for name in ("orbit_zone", "range_sigma", "range_margin_cap"):
            if getattr(self, name) is not None:
                _non_negative(self, name)


@dataclass(frozen=True)
class Scoring:
    """What a candidate plan is scored by: eq (51) over the planning horizon.

    objective: "crlb", ``tr (mean_h J_h)^-1`` over the horizon, or "posterior", the paper's eq (51)
    (``tr J^-1`` up to step crlb_steps, then ``tr (P_pred^-1 + sum_h J_h)^-1``); variance_term: J1 + J2
    or J1 alone. horizon H >= 1 steps (the paper: 1), sampled every horizon_stride steps, extended
    (sampled every 3 strides) to the steps the farthest UAV needs to reach R_l when horizon_max > H;
    each UAV holds its new heading until R_l, then ``continuation`` "orbit" (along the circle) or
    "project" (waypoints pulled out onto it).
    """

    objective: str
    crlb_steps: int
    variance_term: bool
    horizon: int
    horizon_stride: int
    horizon_max: int
    continuation: str

    def __post_init__(self) -> None:
        _choice(self, "objective", ("crlb", "posterior"))
        _flag(self, "variance_term")
        _integer(self, "crlb_steps", 0)
        _integer(self, "horizon", 1)
        _integer(self, "horizon_stride", 1)
        _integer(self, "horizon_max", 1)
        _choice(self, "continuation", ("orbit", "project"))


@dataclass(frozen=True)
class Search:
    """How the planner searches the heading changes (:mod:`~tdoa.planner.search`).

    strategy: the planner :func:`~tdoa.planner.strategy.make_planner` builds (one of ``STRATEGIES``).
    turn_handling: "bounds", the turn limit of eq (52) as bounds of the search, or "clip", the paper's
    Step 4 (search freely, clip each change to +/- u_max). grid_levels: heading changes per UAV of the
    interior-point grid; refine_levels, refine_sweeps: the coordinate refinement's lattice (0: off) and
    sweeps; max_iter: iterations of a final L-BFGS-B polish (0: off).
    """

    strategy: str
    turn_handling: str
    grid_levels: int
    refine_levels: int
    refine_sweeps: int
    max_iter: int

    def __post_init__(self) -> None:
        _choice(self, "strategy", STRATEGIES)
        _choice(self, "turn_handling", ("bounds", "clip"))
        _integer(self, "grid_levels", 2)
        _integer(self, "refine_levels", 0, what="0 (off) or an integer >= 2")
        if self.refine_levels == 1:
            raise ValueError("PlannerConfig.refine_levels must be 0 (off) or an integer >= 2; got 1")
        _integer(self, "refine_sweeps", 1)
        _integer(self, "max_iter", 0)


@dataclass(frozen=True)
class Transit:
    """How the swarm crosses the far field before the planner takes over (:mod:`~tdoa.planner.transit`).

    transit: None (the planner from the first step) or "fan": while the range of the predicted estimate is
    unresolved, the two UAVs outermost across the estimated bearing fly transit_angle [rad] off it, outwards,
    and the others down it; transit_rtol: the hand-over, once the predicted standard deviation along the range
    falls below this fraction of the estimate's distance from the swarm's centroid.
    """

    transit: str | None
    transit_angle: float
    transit_rtol: float

    def __post_init__(self) -> None:
        _choice(self, "transit", TRANSITS)
        _positive(self, "transit_angle")
        if not self.transit_angle < np.pi / 2:
            raise ValueError(f"PlannerConfig.transit_angle must be < pi/2 rad (the fan flies towards the emitter); "
                             f"got {self.transit_angle!r}")  # fmt: skip
        _positive(self, "transit_rtol")
        if not self.transit_rtol < 1.0:
            raise ValueError(f"PlannerConfig.transit_rtol must be < 1; got {self.transit_rtol!r}")


#: The parts of a PlannerConfig, by attribute name.
PARTS = {"platform": Platform, "safety": Safety, "scoring": Scoring, "search": Search, "transit_rule": Transit}


@dataclass(frozen=True)
class PlannerConfig:
    """Every planner setting; defaults are Table 1 and this project's multi-step trajectory planner.

    ``strategy="trajectory"`` (the default) plans heading sequences to a UAA on R_l
    (:class:`~tdoa.planner.trajectory.TrajectoryPlanner`; the scoring and search fields below serve its
    one-step recovery); ``strategy="barrier"`` with the other defaults is the 20-step horizon barrier planner.

    The fields are those of :class:`Platform`, :class:`Safety`, :class:`Scoring`, :class:`Search` and
    :class:`Transit` (documented there), each validated by its part. :meth:`paper` is the paper's planner.
    """

    # platform and Table 1 limits
    v0: float = 150.0
    T: float = 1.0
    u_max: float = float(np.deg2rad(15.0))
    R_h: float = 30_000.0
    R_l: float = 1_000.0
    c_h: float = 15_000.0
    c_l: float = 200.0
    # safety
    constraints: tuple[str, ...] = field(default=CONSTRAINTS)
    gamma: float = 1e-8
    viability: bool = True
    orbit: str | None = "ccw"
    orbit_zone: float | None = None
    range_sigma: float = 3.0
    range_margin_cap: float = 100.0
    # scoring
    objective: str = "crlb"
    crlb_steps: int = 3
    variance_term: bool = True
    horizon: int = 20
    horizon_stride: int = 2
    horizon_max: int = 20
    continuation: str = "orbit"
    # search
    strategy: str = "trajectory"
    turn_handling: str = "bounds"
    grid_levels: int = 3
    refine_levels: int = 11
    refine_sweeps: int = 2
    max_iter: int = 0
    # far-field transit
    transit: str | None = None
    transit_angle: float = float(np.deg2rad(40.0))
    transit_rtol: float = 0.03

    def __post_init__(self) -> None:
        parts = {}
        for attr, cls in PARTS.items():  # each part validates (and normalises) its own fields
            part = cls(**{f.name: getattr(self, f.name) for f in dataclasses.fields(cls)})
            for f in dataclasses.fields(cls):
                object.__setattr__(self, f.name, getattr(part, f.name))
            parts[attr] = part
        if self.orbit_zone is None:
            object.__setattr__(self, "orbit_zone", 2.0 * parts["platform"].turn_radius)
            parts["safety"] = dataclasses.replace(parts["safety"], orbit_zone=self.orbit_zone)
        object.__setattr__(self, "_parts", parts)

    @classmethod
    def paper(cls, **overrides) -> PlannerConfig:
        """The paper's planner (eq 51-59): the one-step objective, ``tr J^-1`` then the posterior trace,
        no co-rotation rule, nominal range margins, the 3-level grid alone (this project's viability
        wall stays on)."""
        base = dict(strategy="barrier", horizon=1, objective="posterior", orbit=None, range_sigma=0.0, refine_levels=0)
        return cls(**{**base, **overrides})

    @property
    def platform(self) -> Platform:
        """The platform and Table 1 limits."""
        return self._parts["platform"]

    @property
    def safety(self) -> Safety:
        """The constraint settings."""
        return self._parts["safety"]

    @property
    def scoring(self) -> Scoring:
        """The objective settings."""
        return self._parts["scoring"]

    @property
    def search(self) -> Search:
        """The search settings."""
        return self._parts["search"]

    @property
    def transit_rule(self) -> Transit:
        """The far-field transit settings."""
        return self._parts["transit_rule"]

    @property
    def orbit_sign(self) -> float:
        """+1 for a counter-clockwise co-rotation rule, -1 clockwise, 0 off (also without "range_low")."""
        if self.orbit is None or "range_low" not in self.constraints:
            return 0.0
        return 1.0 if self.orbit == "ccw" else -1.0

    @property
    def step_length(self) -> float:
        """Distance flown per waypoint interval, v0 T [m]."""
        return self.platform.step_length

    @property
    def turn_radius(self) -> float:
        """Circumradius of the polygon flown turning at u_max every step [m]."""
        return self.platform.turn_radius
