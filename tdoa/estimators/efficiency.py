"""Monte Carlo efficiency of the single-snapshot estimators against the CRLB (issues 3, 13).

:func:`estimator_efficiency` returns a tidy DataFrame, one row per (geometry, sigma0,
estimator), with the RMSE next to ``sqrt(tr CRLB)`` for J1 + J2 (the exact bound, eq 7-14)
and for J1 alone (the bound for an estimator that uses only the TDOA values), so that the
mean-only estimators (closed form, SDP) can be drawn against J1 and the full-likelihood ML
against J1 + J2 (``bound`` names the one each targets), and the threshold region where an
estimator breaks away from its bound is visible. Both RMSEs are given: over the OK fixes, and
over every fix with a finite position (in the far field almost no fix is OK).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .._validate import as_integer
from ..executors import make_executor
from ..fim import crlb_trace
from ..geometry import uaa, validate_geometry
from ..measurement import simulate_tdoa
from ..noise import DistanceDependentNoise
from ..paper import TABLE1_EMITTER, TABLE1_UAV_START
from .closed_form import localize_closed_form
from .ml import localize_ml
from .result import BOUND, Status
from .sdp import localize_sdp

__all__ = ["default_geometries", "estimator_efficiency"]

ESTIMATORS = {"closed_form": localize_closed_form, "sdp": localize_sdp, "ml": localize_ml}
_FAILURES = [s for s in Status if s is not Status.OK]


def default_geometries() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The paper's initial cluster (Table 1, emitter at the origin) and a UAA of M = 4 at 3 km around it."""
    return {
        "table1_start": (np.array(TABLE1_UAV_START), np.array(TABLE1_EMITTER)),
        "uaa_3km": (uaa(4, 3000.0), np.zeros(2)),
    }


def _check(sigma0s, geometries, n_trials, estimators, options):
    try:
        sig = [float(v) for v in np.atleast_1d(np.asarray(sigma0s, dtype=object))]
    except (TypeError, ValueError):
        sig = []
    if not sig or not all(math.isfinite(v) and v > 0.0 for v in sig):
        raise ValueError(f"sigma0s must be a non-empty sequence of finite numbers > 0 [m]; got {sigma0s!r}")
    if geometries is not None and not isinstance(geometries, Mapping):
        raise ValueError(f"geometries must map names to (sensors (M, 2), emitter (2,)); got {geometries!r}")
    geoms = default_geometries() if geometries is None else dict(geometries)
    if not geoms:
        raise ValueError("geometries must map at least one name to (sensors (M, 2), emitter (2,))")
    checked = {}
    for name, pair in geoms.items():
        try:
            sensors, emitter = pair
        except (TypeError, ValueError) as exc:
            msg = f"geometries[{name!r}] must be a pair (sensors (M, 2), emitter (2,)); got {pair!r}"
            raise ValueError(msg) from exc
        s, e = validate_geometry(sensors, emitter)
        if s.ndim != 2 or e.shape != (2,):
            raise ValueError(f"geometries[{name!r}] must be one layout: sensors (M, 2), emitter (2,)")
        checked[str(name)] = (s, e)
    n_trials = as_integer(n_trials, "n_trials", 1)
    est = list(estimators) if not isinstance(estimators, str) else [estimators]
    bad = [e for e in est if e not in ESTIMATORS]
    if not est or bad:
        raise ValueError(f"estimators must be a non-empty subset of {sorted(ESTIMATORS)}; got {estimators!r}")
    if options is not None and not (
        isinstance(options, Mapping) and all(isinstance(v, Mapping) for v in options.values())
    ):
        raise ValueError(f"options must map estimator names to keyword mappings; got {options!r}")
    opts = {} if options is None else {k: dict(v) for k, v in options.items()}
    if set(opts) - set(ESTIMATORS):
        raise ValueError(f"options keys must be estimator names {sorted(ESTIMATORS)}; got {sorted(opts)}")
    return sig, checked, int(n_trials), est, opts


def estimator_efficiency(
    *,
    sigma0s: Sequence[float] = (1.0, 3.0, 10.0, 30.0, 100.0),
    geometries: Mapping[str, tuple[object, object]] | None = None,
    n_trials: int = 200,
    seed: int | np.random.SeedSequence = 0,
    estimators: Sequence[str] = ("sdp", "closed_form", "ml"),
    r0: float = 1000.0,
    snr0_db: float = 30.0,
    ref: int = 0,
    options: Mapping[str, Mapping[str, object]] | None = None,
    executor: object = "serial",
) -> pd.DataFrame:
    """RMSE of each estimator against ``sqrt(tr CRLB)`` over Monte Carlo TDOA snapshots.

    Noise is ``DistanceDependentNoise.from_sigma0(sigma0, r0, snr0_db)`` (eq 6). Each
    (geometry, sigma0) cell gets its own generator from ``np.random.SeedSequence(seed).spawn``
    and one vectorised draw of ``n_trials`` snapshots (``simulate_tdoa(..., size=n_trials)``);
    every estimator sees the same snapshots (common random numbers). ``ml`` (the global search)
    gets the same trial's SDP fix as an extra start when ``"sdp"`` is run and its fix is finite.

    ``rmse``, ``bias`` and the ``efficiency_ratio`` columns are over the trials whose status is
    OK; the non-OK trials are counted by status in the ``n_<code>`` columns next to them (``n_ok``
    + the failure counts = ``n_trials``; with ``n_ok = 0`` the RMSE is NaN, and the counts say
    why). The ``_all`` columns are over every trial with a finite position (``n_finite``).

    Parameters
    ----------
    sigma0s : sequence of float
        Range standard deviations [m] at ``r <= r0`` (paper: 1, 3, 10, 30, 100 m).
    geometries : mapping, optional
        ``name -> (sensors (M, 2), emitter (2,))`` [m]; default :func:`default_geometries`.
    n_trials : int
        Snapshots per (geometry, sigma0).
    seed : int or SeedSequence
        The only source of randomness: the same seed gives the same DataFrame (up to the
        timing column ``median_solve_time_s``).
    estimators : sequence of str
        Any of ``"sdp"``, ``"closed_form"``, ``"ml"``, in output order.
    r0, snr0_db : float
        Noise model of eq (6) (project defaults: r0 = 1000 m, SNR0 = 30 dB).
    ref : int
        Reference sensor of the simulated TDOAs.
    options : mapping, optional
        Extra keyword arguments per estimator, e.g. ``{"sdp": {"reweight": 0}}``.
    executor : {"serial", "processes", "dask"}, None or Executor
        Where the cells run (:func:`tdoa.executors.make_executor`; None: local processes, one
        per core). The cells carry their own seeds, so the frame does not depend on it.

    Returns
    -------
    pandas.DataFrame
        Columns ``geometry, M, sigma0, estimator, bound ("J1" or "J1+J2", the bound the estimator
        targets), n_trials, n_ok, rmse, bias, crlb_rmse (J1 + J2), crlb_rmse_j1, efficiency_ratio
        (= rmse / crlb_rmse), efficiency_ratio_j1, crlb_rmse_target (the targeted bound),
        efficiency_ratio_target, n_finite, rmse_all, efficiency_ratio_all, efficiency_ratio_all_j1,
        efficiency_ratio_all_target, median_solve_time_s`` and ``n_<status code>`` for every non-OK
        :class:`Status`; metres and seconds.
    """
    sig, geoms, n, est, opts = _check(sigma0s, geometries, n_trials, estimators, options)
    if not isinstance(seed, np.random.SeedSequence):
        seed = as_integer(seed, "seed", 0, what="a non-negative integer or a numpy SeedSequence")
    DistanceDependentNoise.from_sigma0(sig[0], r0, snr0_db)  # r0 and snr0_db are checked once, by the model
    pool = make_executor(executor)
    children = np.random.SeedSequence(seed).spawn(len(geoms) * len(sig))
    cells = [
        (name, s, e, sigma0, children[g * len(sig) + k], n, tuple(est), opts, r0, snr0_db, ref)
        for g, (name, (s, e)) in enumerate(geoms.items())
        for k, sigma0 in enumerate(sig)
    ]
    try:
        rows = [row for cell_rows in pool.map(_cell, cells) for row in cell_rows]
    finally:
        if pool is not executor:
            pool.close()
    return pd.DataFrame(rows)


def _cell(task) -> list[dict]:
    """One (geometry, sigma0) cell: its own generator, one vectorised draw, every estimator on each snapshot."""
    name, s, e, sigma0, child, n, est, opts, r0, snr0_db, ref = task
    noise = DistanceDependentNoise.from_sigma0(sigma0, r0, snr0_db)
    Z = simulate_tdoa(s, e, noise, ref=ref, rng=np.random.default_rng(child), size=n)
    bound = math.sqrt(float(crlb_trace(s, e, noise, ref=ref)))
    bound_j1 = math.sqrt(float(crlb_trace(s, e, noise, ref=ref, variance_term=False)))
    runs = {name_: [] for name_ in est}
    for z in Z:
        sdp_fix = None
        for est_name in sorted(est, key=["closed_form", "sdp", "ml"].index):
            kw = dict(opts.get(est_name, {}))
            if est_name == "ml" and sdp_fix is not None and "x0" not in kw:
                kw["x0"] = sdp_fix
            res = ESTIMATORS[est_name](z, s, noise, ref=ref, **kw)
            if est_name == "sdp" and np.isfinite(res.position).all():
                sdp_fix = res.position
            runs[est_name].append(res)
    return [_summarise(name, s.shape[0], sigma0, est_name, runs[est_name], e, bound, bound_j1) for est_name in est]


def _summarise(geometry, M, sigma0, estimator, results, emitter, bound, bound_j1):
    ok = [r for r in results if r.ok]
    err = np.array([r.position - emitter for r in ok]).reshape(-1, 2)
    rmse = math.sqrt(float((err**2).sum(axis=1).mean())) if ok else math.nan
    finite = [r for r in results if np.isfinite(r.position).all()]
    err_all = np.array([r.position - emitter for r in finite]).reshape(-1, 2)
    rmse_all = math.sqrt(float((err_all**2).sum(axis=1).mean())) if finite else math.nan
    target = BOUND[estimator]
    bound_target = bound if target == "J1+J2" else bound_j1
    row = {
        "geometry": geometry,
        "M": M,
        "sigma0": sigma0,
        "estimator": estimator,
        "bound": target,
        "n_trials": len(results),
        "n_ok": len(ok),
        "rmse": rmse,
        "bias": float(np.hypot(*err.mean(axis=0))) if ok else math.nan,
        "crlb_rmse": bound,
        "crlb_rmse_j1": bound_j1,
        "efficiency_ratio": rmse / bound,
        "efficiency_ratio_j1": rmse / bound_j1,
        "crlb_rmse_target": bound_target,
        "efficiency_ratio_target": rmse / bound_target,
        "n_finite": len(finite),
        "rmse_all": rmse_all,
        "efficiency_ratio_all": rmse_all / bound,
        "efficiency_ratio_all_j1": rmse_all / bound_j1,
        "efficiency_ratio_all_target": rmse_all / bound_target,
        "median_solve_time_s": float(np.median([r.solve_time_s for r in results])),
    }
    for status in _FAILURES:
        row[f"n_{status.code}"] = sum(r.status is status for r in results)
    return row
