"""Simulation scenarios: the paper's Table 1 set-up and its variants (frozen; vary with dataclasses.replace)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ._validate import as_integer, as_real
from .estimators.ekf import EKFConfig
from .noise import ConstantNoise, DistanceDependentNoise, NoiseModel, paper_noise
from .paper import TABLE1_UAV_START
from .planner import margins
from .planner.config import PlannerConfig

__all__ = [
    "Scenario",
    "paper_scenario",
    "initial_positions",
    "replace_planner",
    "scenario_to_dict",
    "scenario_from_dict",
]

ESTIMATORS = ("ml", "sdp+ml", "sdp", "closed_form")
ACQUIRE = ("global_ml", "estimator")
PRESETS = ("suite", "paper")
INIT_COVARIANCES = ("likelihood", "fix", "fixed")


def initial_positions(M: int) -> np.ndarray:
    """Initial UAV positions chi_i(1) [m] for M UAVs.

    The paper gives them for M = 4 only (the corners of a 400 m square, §5). This
    project's choice for other M keeps the same square: M = 3 takes UAV1-UAV3 (the
    paper's reference UAV1 stays), M = 5 adds a fifth UAV at the square's centre
    (283 m from each corner, above c_l = 200 m), M = 6..8 add UAVs on the square's
    edge midpoints (200 m from the corners, exactly c_l, so they are moved out 10%).
    """
    if isinstance(M, bool) or not isinstance(M, (int, np.integer)) or not 3 <= M <= 8:
        raise ValueError(f"M must be an integer in [3, 8] for the paper's start layout; got {M!r}")
    square = TABLE1_UAV_START
    centre = square.mean(axis=0)
    extra = [centre]
    for a, b in ((0, 1), (1, 2), (2, 3), (3, 0))[: max(0, M - 5)]:
        mid = 0.5 * (square[a] + square[b])
        extra.append(centre + 1.1 * (mid - centre))
    pts = np.vstack([square, np.array(extra)])
    return pts[:M].copy()


@dataclass(frozen=True)
class Scenario:
    """Everything one closed-loop episode needs (paper §5, Table 1; defaults and why in docs/math.md).

    Attributes
    ----------
    name : str
    uav_start : tuple of (x, y)
        Initial waypoints [m], M >= 3 rows.
    heading_start : float
        Initial heading of every UAV [rad] (pi/2, north).
    emitter_start : tuple
        Emitter state ``[x, vx, y, vy]`` at k = 1 [m, m/s]; zero velocity is a static emitter.
    emitter_accel_std : float
        Std. dev. of the emitter's white-noise acceleration [m/s^2] (0: straight line, the paper).
    noise : NoiseModel
        Range noise of the TOA measurements (and the model the estimators and planner assume).
    planner : PlannerConfig
    ekf : EKFConfig
    estimator : {"ml", "sdp+ml", "sdp", "closed_form"}
        Source of the per-step fix while a track is established: the full-likelihood ML refined
        from the filter's prediction (this suite's default; a refinement that does not fit the data
        falls back to the global search), the SDP refined by the ML, the paper's SDP alone
        (``paper_scenario(preset="paper")``), or Chan-Ho. Why the prediction: the planner steers by
        the estimate, and a start at the prediction skips the SDP solve, the costliest part of a
        step, without losing accuracy once a track holds (the comparison is in docs/filter.md).
    acquire : {"global_ml", "estimator"}
        The fix while the tracker is acquiring (before the first track, and after a fix the filter
        did not take, so that a restart starts from it): the global ML search of the full
        likelihood (``localize_ml(start="global")``, this suite's default), or ``estimator`` as
        while tracking (the paper preset: its SDP throughout).
    sdp_reweight : int
        Extra SDP solves with Sigma re-evaluated at the latest fix (``localize_sdp(reweight=)``):
        0 with an ML step (it maximises the full likelihood, so a reweighted SDP start changes
        little), 1 in ``preset="paper"`` (the SDP alone, where the round matters).
    n_steps : int
        Episode length (the paper does not state it; 150).
    ref : int
        Reference sensor of the TDOA differences (UAV1).
    init_covariance : {"likelihood", "fix", "fixed"}
        The EKF's initial position covariance (its mean is the first usable fix, and again at
        each restart): ``"likelihood"`` (this suite's default), the second moment about the fix
        of the snapshot's normalised likelihood (:func:`tdoa.tracker.likelihood_spread`); ``"fix"``,
        the covariance the fix reports (the local bound at the fix, times ``ekf.init_inflation``;
        in the far field it misstates the error, since the bound changes along the likelihood's
        valley); ``"fixed"``, ``init_std^2 I`` (the paper preset: the paper leaves it open).
    init_std : float
        Standard deviation [m] per axis of the initial position covariance with
        ``init_covariance="fixed"``.

    gate : float
        Chi-square threshold (2 dof; 13.82 = 99.9%) of the fix innovation; a fix beyond it is
        not used ("gated").
    max_fix_range : float
        A fix farther than this [m] from the swarm's centroid is not used: a relaxation that
        failed in the far field can return a finite but absurd point. The default is R_h, the
        mission's premise that the emitter lies within R_h of the UAVs.
    reinit_after : int
        After this many consecutive usable fixes that the filter could not take (gated, or a
        singular FIM at the prediction) the track is restarted at the latest fix.
    ambiguous_fixes : {"track", "drop"}
        What the loop does with an AMBIGUOUS fix (M = 3: two exact roots; the estimator returns
        the one nearest the hint, the current estimate). ``"track"``: use it once a track exists
        (the hint then comes from the filter and the innovation gate still screens it); before
        that, and always with ``"drop"``, it is not used. With M = 3 two roots are common, so
        ``"drop"`` discards many fixes.

    Information model: the filter weights each fix by ``R = (J1 + J2)^-1`` at the prediction
    (eq 40), the same model the planner scores geometries with (``PlannerConfig.variance_term``).
    J2 is the range information the noise level carries (sigma grows with range); the
    full-likelihood ML fix draws on it, so it is the bound that fix is judged by, and with it in
    both roles the planner steers for the information the filter will use. Two costs: the filter
    assumes the noise level a/SNR0 is known exactly, and while the prediction is in the far field
    of the swarm (its range nearly unobservable) the Gaussian bound misstates how the fixes
    spread. :func:`paper_scenario`'s default method therefore gates such fixes with their
    likelihood spread and updates the track with the moments of its prediction times the
    snapshot's likelihood (``EKFConfig(fix_r_at="posterior")``, :func:`tdoa.tracker.fix_r`,
    :func:`tdoa.estimators.likelihood.posterior_moments`, and for M = 3, whose snapshots have two
    equally likely roots, :func:`~tdoa.estimators.likelihood.posterior_moments_cartesian`) instead
    of with the fix as a point, which keeps the acquiring filter consistent and at its information
    bound. The paper preset keeps ``R = J1^-1`` at the prediction. The closed-loop comparison is in
    docs/filter.md.
    """

    name: str = "table1"
    uav_start: tuple[tuple[float, float], ...] = field(default_factory=lambda: tuple(map(tuple, TABLE1_UAV_START)))
    heading_start: float = float(np.pi / 2)
    emitter_start: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    emitter_accel_std: float = 0.0
    noise: NoiseModel = field(default_factory=paper_noise)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    ekf: EKFConfig = field(default_factory=EKFConfig)
    estimator: str = "ml"
    acquire: str = "global_ml"
    sdp_reweight: int = 0
    n_steps: int = 150
    ref: int = 0
    init_covariance: str = "likelihood"
    init_std: float = 10_000.0
    gate: float = 13.82
    max_fix_range: float = 30_000.0
    reinit_after: int = 3
    ambiguous_fixes: str = "track"

    def _real(self, name: str, low: float, *, strict: bool, what: str) -> None:
        object.__setattr__(self, name, as_real(getattr(self, name), name, low=low, strict=strict, what=what))

    def _integer(self, name: str, low: int, high: int | None = None) -> None:
        object.__setattr__(self, name, as_integer(getattr(self, name), name, low, high))

    def __post_init__(self) -> None:
        try:
            start = np.asarray(self.uav_start, dtype=float)
        except (TypeError, ValueError):
            start = np.zeros((0, 0))
        if start.ndim != 2 or start.shape[1] != 2 or start.shape[0] < 3 or not np.isfinite(start).all():
            raise ValueError(f"uav_start must be M >= 3 finite (x, y) rows; got {self.uav_start!r}")
        object.__setattr__(self, "uav_start", tuple(tuple(map(float, p)) for p in start))
        try:
            em = np.asarray(self.emitter_start, dtype=float)
        except (TypeError, ValueError):
            em = np.zeros(0)
        if em.shape != (4,) or not np.isfinite(em).all():
            raise ValueError(f"emitter_start must be a finite state [x, vx, y, vy]; got {self.emitter_start!r}")
        object.__setattr__(self, "emitter_start", tuple(map(float, em)))
        self._real("heading_start", -math.inf, strict=True, what="a finite angle [rad]")
        self._real("emitter_accel_std", 0.0, strict=False, what="a finite number >= 0")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}; got {self.estimator!r}")
        if self.acquire not in ACQUIRE:
            raise ValueError(f"acquire must be one of {ACQUIRE}; got {self.acquire!r}")
        self._integer("sdp_reweight", 0)
        self._integer("n_steps", 1)
        self._real("init_std", 0.0, strict=True, what="a finite number > 0 [m]")
        if self.init_covariance not in INIT_COVARIANCES:
            raise ValueError(f"init_covariance must be one of {INIT_COVARIANCES}; got {self.init_covariance!r}")
        self._real("gate", 0.0, strict=True, what="a finite chi-square threshold > 0")
        self._real("max_fix_range", 0.0, strict=True, what="a finite number > 0 [m]")
        self._integer("reinit_after", 1)
        if self.ambiguous_fixes not in ("track", "drop"):
            raise ValueError(f"ambiguous_fixes must be 'track' or 'drop'; got {self.ambiguous_fixes!r}")
        self._integer("ref", 0, len(self.uav_start))
        if not isinstance(self.planner, PlannerConfig):
            raise ValueError(f"planner must be a PlannerConfig; got {self.planner!r}")
        if not isinstance(self.ekf, EKFConfig):
            raise ValueError(f"ekf must be an EKFConfig; got {self.ekf!r}")
        if not (
            callable(getattr(self.noise, "variance", None)) and callable(getattr(self.noise, "dlog_variance", None))
        ):
            raise ValueError(
                f"noise must be a noise model (ConstantNoise or DistanceDependentNoise); got {self.noise!r}"
            )

    @property
    def M(self) -> int:
        """Number of UAVs."""
        return len(self.uav_start)

    @property
    def start_positions(self) -> np.ndarray:
        """Initial waypoints as an (M, 2) array."""
        return np.array(self.uav_start)

    @property
    def emitter_motion(self) -> str:
        """'static' or 'cv'."""
        return "static" if self.emitter_start[1] == 0.0 and self.emitter_start[3] == 0.0 else "cv"


def paper_scenario(
    M: int = 4, *, noise: NoiseModel | None = None, emitter: str = "static", preset: str = "suite"
) -> Scenario:
    """The paper's Table 1 scenario for M UAVs (§5.2 by default: distance-dependent noise, all constraints).

    ``emitter="cv"`` gives §5.4: ``x_t(1) = [0, 50/sqrt 2, 0, 50/sqrt 2]`` with a
    constant-velocity EKF. ``preset="suite"`` (default) uses this suite's method (the default
    :class:`~tdoa.planner.PlannerConfig`'s trajectory planner and the SDP + ML fix); ``preset="paper"`` the
    paper's (:meth:`PlannerConfig.paper`, the one-step eq 51 planner, and the SDP fix alone). For a static
    emitter the suite's method flies the far-field fan (``PlannerConfig(transit="fan")``,
    :mod:`tdoa.planner.transit`) before the planner, which halves the runs that lose the track while the swarm
    crosses the far field; a moving emitter does not (the fan's later arrival leaves the swarm short of the
    UAA limit about it; docs/planner.md). The suite's tracker takes the far-field posterior update, and for a
    static emitter the accumulated refinement (``EKFConfig.accumulate``). Vary anything else with
    ``dataclasses.replace``.
    """
    if emitter not in ("static", "cv"):
        raise ValueError(f"emitter must be 'static' or 'cv'; got {emitter!r}")
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {PRESETS}; got {preset!r}")
    v = 50.0 / np.sqrt(2.0)
    paper = {
        "planner": PlannerConfig.paper(),
        "estimator": "sdp",
        "sdp_reweight": 1,
        "acquire": "estimator",
        "init_covariance": "fixed",
    }
    suite = {"planner": PlannerConfig(transit="fan")} if emitter == "static" else {}
    method = paper if preset == "paper" else suite
    return Scenario(
        name=f"table1_M{M}_{emitter}",
        uav_start=tuple(map(tuple, initial_positions(M))),
        emitter_start=(0.0, v, 0.0, v) if emitter == "cv" else (0.0, 0.0, 0.0, 0.0),
        noise=paper_noise() if noise is None else noise,
        ekf=EKFConfig(
            motion="cv" if emitter == "cv" else "static",
            variance_term=preset != "paper",
            fix_r_at="prediction" if preset == "paper" else "posterior",
            accumulate=preset != "paper" and emitter == "static",
        ),
        **method,
    )


def replace_planner(scenario: Scenario, **changes) -> Scenario:
    """``scenario`` with the :class:`~tdoa.planner.PlannerConfig` fields in ``changes`` replaced, e.g.
    ``replace_planner(paper_scenario(), transit=None)``: the suite's method without its far-field fan (the
    ``no_fan`` arm of ``distance_rule``). The new config validates its fields as ``PlannerConfig`` does."""
    return dataclasses.replace(scenario, planner=dataclasses.replace(scenario.planner, **changes))


_NOISES = {"ConstantNoise": ConstantNoise, "DistanceDependentNoise": DistanceDependentNoise}


def scenario_to_dict(scenario: Scenario) -> dict:
    """The whole scenario, every default filled in, as JSON-ready data."""
    out = {}
    for f in dataclasses.fields(scenario):
        value = getattr(scenario, f.name)
        if dataclasses.is_dataclass(value):
            value = {"type": type(value).__name__, **dataclasses.asdict(value)}
        elif isinstance(value, tuple):
            value = [list(v) if isinstance(v, tuple) else v for v in value]
        out[f.name] = value
    return out


def scenario_from_dict(data: dict) -> Scenario:
    """Inverse of :func:`scenario_to_dict`."""
    data = dict(data)
    fields = {f.name for f in dataclasses.fields(Scenario)}
    missing = sorted({"noise", "planner", "ekf", "uav_start", "emitter_start"} - data.keys())
    unknown = sorted(data.keys() - fields)
    if missing or unknown:
        raise ValueError(f"scenario data must hold the fields of Scenario; missing {missing}, unknown {unknown}")
    noise = dict(data.pop("noise"))
    if noise.get("type") not in _NOISES:
        raise ValueError(f"scenario data's noise type must be one of {sorted(_NOISES)}; got {noise.get('type')!r}")
    noise_cls = _NOISES[noise.pop("type")]
    planner = dict(data.pop("planner"))
    planner.pop("type", None)
    planner["constraints"] = tuple(planner["constraints"])
    ekf = dict(data.pop("ekf"))
    ekf.pop("type", None)
    return Scenario(
        noise=noise_cls(**noise),
        planner=PlannerConfig(**planner),
        ekf=EKFConfig(**ekf),
        uav_start=tuple(map(tuple, data.pop("uav_start"))),
        emitter_start=tuple(data.pop("emitter_start")),
        **data,
    )


#: Start checks of :func:`scenario_problems`, in order: constraint -> (PlannerConfig field, equation,
#: the side of the allowed limit, what sets it, an alternative).
_START_LIMITS = {
    "range_low": ("R_l", "eq 54", "<=", "closest start range", ", or a start farther away"),
    "range_high": ("R_h", "eq 53", ">=", "farthest start range", ", or a start closer in"),
    "collision": ("c_l", "eq 56", "<=", "closest start pair", ""),
    "comm": ("c_h", "eq 55", ">=", "widest start pair", ""),
}


def scenario_problems(scenario: Scenario) -> list[str]:
    """Why ``scenario`` cannot be flown as configured: one line per problem, empty when it can.

    Only what is truly impossible is reported (each line names the setting, its value
    and the allowed range). The rules, for the constraints active in
    ``scenario.planner.constraints``:

    1. **The start respects eq (53)-(56)** against the emitter's start position: every
       UAV's range within ``[R_l, R_h]``, every pair's separation within ``[c_l, c_h]``
       (equality is feasible, as for the margins).
    2. **A UAV can stay within R_h** (``range_high``). Flying at v0 and turning at most
       u_max per step T, the tightest path is a regular polygon of circumradius
       ``rho = v0 T / (2 sin(u_max/2))`` (``PlannerConfig.turn_radius``); a path that turns
       less is wider. So the UAVs can loiter in ``[R_l, R_h]`` for ever (on a circle about
       the emitter of radius ``max(rho, R_l) <= R_h``) iff ``rho <= R_h``. With ``rho > R_h``
       it is impossible when the planner's viability wall is on (it demands exactly that),
       and otherwise when the episode is longer than the longest path that fits in the
       disc (``n_steps v0 T > pi R_h``). ``range_low`` alone never conflicts with the turn
       limit (a wider circle always exists).

    Not checked (not impossible, or not decidable this simply): whether the *initial
    headings* let every UAV avoid R_l near the start (the planner then reports
    ``recovering``), and whether M UAVs can loiter together within ``[c_l, c_h]``.
    The field-level checks (finite, positive, R_l < R_h, c_l < c_h, 0 < u_max <= pi) are
    the dataclasses' own and raise at construction.
    """
    cfg = scenario.planner
    active = set(cfg.constraints)
    X = scenario.start_positions
    emitter = np.array([scenario.emitter_start[0], scenario.emitter_start[2]])
    g = margins(X, emitter, cfg)  # g1..g4 of eq (53)-(56) at the start; < 0 is violated
    i, j = np.triu_indices(len(X), k=1)  # the pair order of margins()
    out = []
    for name, (field_, eq, side, worst, other) in _START_LIMITS.items():
        if name not in active or not g[name].min() < 0:
            continue
        k = int(np.argmin(g[name]))
        if name.startswith("range"):
            d = np.hypot(*(X - emitter).T)
            who = f"UAV{k + 1} starts {d[k]:.1f} m from the emitter"
        else:
            d = np.hypot(*(X[i] - X[j]).T)
            who = f"UAV{i[k] + 1} and UAV{j[k] + 1} start {d[k]:.1f} m apart"
        bound = d.min() if side == "<=" else d.max()
        out.append(
            f"planner.{field_} = {getattr(cfg, field_):g} m: {who} ({eq}); "
            f"allowed: planner.{field_} {side} {bound:.1f} m (the {worst}){other}"
        )
    rho, L = cfg.turn_radius, cfg.step_length
    too_long = scenario.n_steps * L > np.pi * cfg.R_h
    if "range_high" in active and rho > cfg.R_h and (cfg.viability or too_long):
        why = "the planner's viability wall" if cfg.viability else f"n_steps = {scenario.n_steps}"
        if L <= 2 * cfg.R_h:
            fix = f"planner.u_max >= {np.rad2deg(2 * np.arcsin(L / (2 * cfg.R_h))):.4g} deg at this v0 T"
        else:
            fix = f"planner.v0 * planner.T <= 2 R_h = {2 * cfg.R_h:g} m"
        out.append(
            f"planner.u_max = {np.rad2deg(cfg.u_max):.4g} deg with planner.v0 = {cfg.v0:g} m/s, "
            f"planner.T = {cfg.T:g} s: "
            f"the tightest turn has radius {rho:.1f} m > planner.R_h = {cfg.R_h:g} m, so no UAV can stay within R_h "
            f"({why}); allowed: v0 T / (2 sin(u_max/2)) <= R_h, i.e. {fix}"
        )
    return out


def validate_scenario(scenario: Scenario) -> Scenario:
    """Return ``scenario`` if it can be flown; else ``ValueError``, one line per :func:`scenario_problems` item."""
    problems = scenario_problems(scenario)
    if problems:
        raise ValueError("\n".join(problems))
    return scenario
