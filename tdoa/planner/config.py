"""Planner configuration: Table 1 defaults and the options the paper leaves open."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["PlannerConfig", "CONSTRAINTS"]

#: Names of the barrier constraints of eq (53)-(56).
CONSTRAINTS = ("range_high", "range_low", "comm", "collision")


@dataclass(frozen=True)
class PlannerConfig:
    """Motion, constraint and objective settings of the path planner (Table 1, eq 50-59).

    Parameters
    ----------
    v0 : float
        Fixed flight speed [m/s] (150).
    T : float
        Waypoint interval [s] (1).
    u_max : float
        Turn-rate limit per step [rad] (15 deg), eq (52).
    R_h, R_l : float
        Maximum and minimum UAV-emitter distance [m] (30 km, 1 km), eq (53)-(54), measured to
        the emitter *estimate*.
    c_h, c_l : float
        Communication range and safe separation between UAVs [m] (15 km, 200 m), eq (55)-(56).
    gamma : float
        Log-barrier weight of eq (58) (1e-8). The barrier multiplies ``-sum ln g`` with g in
        metres and is added to the *logarithm* of the objective, so at 1e-8 it acts as a wall.
    crlb_steps : int
        Eq (51), ``objective="posterior"`` only: tr J^-1 for steps k <= crlb_steps, then the posterior trace.
    variance_term : bool
        Objective with J1 + J2 (the paper) or J1 only.
    turn_handling : {"bounds", "clip"}
        "bounds": heading changes are bounds inside the optimiser; "clip": the paper's Step 4,
        optimise unconstrained headings, then clip each change to +/- u_max.
    constraints : tuple of str
        Which of eq (53)-(56) enter the barrier (all four by default; §5.1 uses none).
    viability : bool
        Also require that an escape turn at the maximum rate from the next waypoint stays
        within [R_l, R_h] of the estimate (a one-step planner can otherwise steer into a
        state where no admissible heading keeps eq 54). Only with "range_low"/"range_high".
    grid_levels : int
        Heading changes per UAV in the planner's initial (interior-point) search.
    max_iter : int
        Iteration limit of a final local quasi-Newton (L-BFGS-B) refinement; 0 (the default)
        skips it. Measured with the paper's one-step objective: it changed neither the
        closed-loop error nor the final bound, for 2.5x the planning time.
    refine_levels, refine_sweeps : int
        Coordinate refinement of the grid's best point (:class:`~tdoa.planner.barrier.BarrierPlanner`
        step 2): each UAV's heading change searched over ``refine_levels`` values across the
        turn limit, the others held, for ``refine_sweeps`` sweeps, then once between those
        values; ``refine_levels = 0`` skips it (the paper preset). With the horizon objective
        the 3-level grid alone is within 1% of an 11-level exhaustive grid on only ~20% of
        sampled states (97% with the refinement; 1 sweep: 94%).

    The additions below are this project's (the paper's planner is :meth:`paper`). Measured
    two ways: (a) planned against the *true* emitter, the closed loop otherwise unchanged,
    from 16 jittered Table 1 starts (tr CRLB at step 150, median; in brackets the median step
    at which every UAV is within 1.3 km of the emitter); (b) ``run_monte_carlo`` of the Table 1
    scenario, 32 runs, seed 1 (median tr CRLB at step 150). Defaults: (a) 130 m^2 [106],
    (b) 173 m^2; the paper preset: (a) 369 m^2 [134, 6 starts never], (b) 953 m^2.

    horizon : int
        H >= 1 steps over which a heading set is scored (the paper: H = 1, the next waypoint).
        Each UAV is assumed to hold its new heading; from where that line meets the circle
        R_l about the estimate it continues as ``continuation`` says. The objective is then
        the bound of the information gathered along the horizon (see ``objective``); the
        constraints and walls stay those of the next waypoint. Why: a one-step planner cannot
        see that closing range pays off later. H = 1 (with the other additions): (a) 133 m^2
        [139], (b) 462 m^2; H = 10: (a) 127 [119]; H = 30: (a) 126 [90], (b) 181 m^2. The
        emitter is taken static at the estimate, or moving with ``PlanningState.velocity``
        when the planner is given one. For the §5.4 moving emitter (16 runs, seed 0, median
        error over steps 20-150) the horizon does not help: H = 20 932 m (596 m given the
        true velocity), H = 1 195 m, the paper preset 273 m.
    horizon_stride : int
        The horizon is sampled at steps 1, 1 + s, 1 + 2 s, ... (each sample standing for s
        steps); s = 1: (a) 138 m^2, s = 3 with H = 30: (a) 169 m^2.
    horizon_max : int
        With ``horizon_max > horizon`` the horizon extends (sampled every 3 s steps) to the
        steps the farthest UAV needs to reach R_l, at most ``horizon_max``. Off by default:
        with 60 the swarm arrives at step 76 in (a) but ends at 158 m^2, and in (b) it rushes
        in before the estimate has settled (median settling step ~85 instead of ~63): 236 m^2.
    continuation : {"orbit", "project"}
        Beyond the circle R_l: "orbit", fly along it at v0 in the co-rotation sense (without
        the rule: the sense of the velocity at entry); "project", waypoints inside it pulled
        radially out onto it. (a): 130 vs 129 m^2; "orbit" is the smoother objective (the
        step-optimality certificate needs it).
    objective : {"crlb", "posterior"}
        "posterior" is the paper's eq (51): ``tr J^-1`` for k <= ``crlb_steps``, then the
        posterior ``tr (P_{k+1|k}^-1 + sum_h J_h)^-1`` after the horizon. "crlb" (the
        default) is ``tr (mean_h J_h)^-1`` at every step, the bound of the geometry itself.
        Why: the EKF covariance the posterior trusts is often far too small while the track
        is wrong (P of tens of metres at an error of 10 km in the far field), and once P is
        small the posterior is nearly flat in the geometry and prefers anisotropic layouts
        that fill P's weakest direction. "posterior": (a) 206 m^2.
    orbit : {"ccw", "cw", None}
        Co-rotation rule (None = off, the paper): a UAV closer than ``R_l + orbit_zone`` to the
        estimate must keep a non-negative velocity component in the common sense of rotation
        about it, counter-clockwise ("ccw") or clockwise; one flying the wrong way must turn
        toward it at the full rate (:func:`~tdoa.planner.objective.corotation_ok`). A wall like
        the viability margin (no log term), dropped for a step in which no admissible heading
        set satisfies it. Only with "range_low". Why: equal-speed UAVs on one circle keep their
        spacing only if they all turn the same way; two counter-rotating UAVs must pass each
        other, which eq (56) and the viability wall turn into a detour of both to ~2 km for
        ~20 steps. None: (a) 287 m^2.
    orbit_zone : float
        Width [m] of the band outside R_l where the rule applies; default 2 rho = 1149 m at
        Table 1 values (``rho``, the turn radius at u_max: room for a half turn).
    range_sigma : float
        Robust range margins (0 = off, the paper): eq (53)-(54) and the viability wall use
        ``R_l + b`` and ``R_h - b``, ``b = min(range_sigma * s, range_margin_cap)``, ``s`` the
        standard deviation of the predicted estimate ``P_{k+1|k}`` along each UAV's line of
        sight (its largest axis for the wall): the swarm keeps out of R_l of the emitter
        positions the filter considers likely, not only of the estimate. Measured in (b), an
        earlier build: steps after step 50 inside R_l of the *true* emitter 4.2% with 0, 1.3%
        with 3 (the rest follow track losses, estimate errors of ~700 m); (a): 141 m^2 with 0.
    range_margin_cap : float
        Upper bound [m] on ``b`` (while the filter is unconverged its P spans kilometres and
        an uncapped buffer would make every heading infeasible).
    """

    v0: float = 150.0
    T: float = 1.0
    u_max: float = float(np.deg2rad(15.0))
    R_h: float = 30_000.0
    R_l: float = 1_000.0
    c_h: float = 15_000.0
    c_l: float = 200.0
    gamma: float = 1e-8
    crlb_steps: int = 3
    variance_term: bool = True
    turn_handling: str = "bounds"
    constraints: tuple[str, ...] = field(default=CONSTRAINTS)
    viability: bool = True
    grid_levels: int = 3
    max_iter: int = 0
    refine_levels: int = 11
    refine_sweeps: int = 2
    horizon: int = 20
    horizon_stride: int = 2
    horizon_max: int = 20
    continuation: str = "orbit"
    objective: str = "crlb"
    orbit: str | None = "ccw"
    orbit_zone: float | None = None
    range_sigma: float = 3.0
    range_margin_cap: float = 100.0

    def __post_init__(self) -> None:
        for name in ("v0", "T", "u_max", "R_h", "R_l", "c_h", "c_l"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"PlannerConfig.{name} must be a finite number > 0; got {value!r}")
            object.__setattr__(self, name, float(value))
        if not self.u_max <= np.pi:
            raise ValueError(f"PlannerConfig.u_max must be <= pi rad per step; got {self.u_max!r}")
        if not self.R_l < self.R_h:
            raise ValueError(f"PlannerConfig.R_l must be < R_h; got R_l = {self.R_l!r}, R_h = {self.R_h!r}")
        if not self.c_l < self.c_h:
            raise ValueError(f"PlannerConfig.c_l must be < c_h; got c_l = {self.c_l!r}, c_h = {self.c_h!r}")
        if not (np.isfinite(self.gamma) and self.gamma >= 0):
            raise ValueError(f"PlannerConfig.gamma must be a finite number >= 0; got {self.gamma!r}")
        if isinstance(self.crlb_steps, bool) or not isinstance(self.crlb_steps, int) or self.crlb_steps < 0:
            raise ValueError(f"PlannerConfig.crlb_steps must be an integer >= 0; got {self.crlb_steps!r}")
        if self.turn_handling not in ("bounds", "clip"):
            raise ValueError(f"PlannerConfig.turn_handling must be 'bounds' or 'clip'; got {self.turn_handling!r}")
        constraints = tuple(self.constraints)
        unknown = [c for c in constraints if c not in CONSTRAINTS]
        if unknown:
            raise ValueError(f"PlannerConfig.constraints must be a subset of {CONSTRAINTS}; got unknown {unknown}")
        object.__setattr__(self, "constraints", tuple(c for c in CONSTRAINTS if c in constraints))
        if isinstance(self.grid_levels, bool) or not isinstance(self.grid_levels, int) or self.grid_levels < 2:
            raise ValueError(f"PlannerConfig.grid_levels must be an integer >= 2; got {self.grid_levels!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 0:
            raise ValueError(f"PlannerConfig.max_iter must be an integer >= 0; got {self.max_iter!r}")
        rl = self.refine_levels
        if isinstance(rl, bool) or not isinstance(rl, int) or rl < 0 or rl == 1:
            raise ValueError(f"PlannerConfig.refine_levels must be 0 (off) or an integer >= 2; got {rl!r}")
        rs = self.refine_sweeps
        if isinstance(rs, bool) or not isinstance(rs, int) or rs < 1:
            raise ValueError(f"PlannerConfig.refine_sweeps must be an integer >= 1; got {rs!r}")
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"PlannerConfig.horizon must be an integer >= 1; got {self.horizon!r}")
        if isinstance(self.horizon_stride, bool) or not isinstance(self.horizon_stride, int) or self.horizon_stride < 1:
            raise ValueError(f"PlannerConfig.horizon_stride must be an integer >= 1; got {self.horizon_stride!r}")
        if isinstance(self.horizon_max, bool) or not isinstance(self.horizon_max, int) or self.horizon_max < 1:
            raise ValueError(f"PlannerConfig.horizon_max must be an integer >= 1; got {self.horizon_max!r}")
        if self.continuation not in ("orbit", "project"):
            raise ValueError(f"PlannerConfig.continuation must be 'orbit' or 'project'; got {self.continuation!r}")
        if self.objective not in ("crlb", "posterior"):
            raise ValueError(f"PlannerConfig.objective must be 'crlb' or 'posterior'; got {self.objective!r}")
        if self.orbit not in ("ccw", "cw", None):
            raise ValueError(f"PlannerConfig.orbit must be 'ccw', 'cw' or None; got {self.orbit!r}")
        if self.orbit_zone is None:
            object.__setattr__(self, "orbit_zone", 2.0 * self.turn_radius)
        for name in ("orbit_zone", "range_sigma", "range_margin_cap"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"PlannerConfig.{name} must be a finite number >= 0; got {value!r}")
            object.__setattr__(self, name, float(value))

    @classmethod
    def paper(cls, **overrides) -> PlannerConfig:
        """The paper's planner (eq 51-59): one-step objective, CRLB then posterior trace, no
        co-rotation rule, nominal range margins, the 3-level grid alone (this project's
        viability wall stays on): the previous default, whose step optimality is certified
        with that grid."""
        base = dict(horizon=1, objective="posterior", orbit=None, range_sigma=0.0, refine_levels=0)
        return cls(**{**base, **overrides})

    @property
    def orbit_sign(self) -> float:
        """+1 for a counter-clockwise co-rotation rule, -1 clockwise, 0 off (also without "range_low")."""
        if self.orbit is None or "range_low" not in self.constraints:
            return 0.0
        return 1.0 if self.orbit == "ccw" else -1.0

    @property
    def step_length(self) -> float:
        """Distance flown per waypoint interval, v0 T [m]."""
        return self.v0 * self.T

    @property
    def turn_radius(self) -> float:
        """Circumradius of the polygon flown turning at u_max every step [m]."""
        return 0.5 * self.step_length / np.sin(0.5 * self.u_max)
