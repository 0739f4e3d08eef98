"""Rerun recordings of a Monte Carlo study; the only engine module that imports rerun.

:func:`log_study` turns the tidy frame of :func:`tdoa.simulate.run_monte_carlo` into a
recording; :func:`study_blueprint` is its default layout; :func:`open_file_recording` /
:func:`close_file_recording` write a reproducible ``.rrd`` without a viewer.

Timelines: ``step`` (sequence, the paper's k = 1..n) and ``sim_time`` (duration,
``t = (k - 1) T`` [s]). Every series is sent whole with ``send_columns``; styling
(``SeriesLines`` names and colours, point colours and sizes) is logged once, static.

Entity paths (``P`` a series: the policy name, or ``policy_M{M}`` when the frame holds
several swarm sizes; ``i`` = 0..M-1 a UAV; the map and the per-run series are those of
the representative run of each series). Map positions are in the display frame (x, -y) [m]:
a 2-D view's y axis points down, so this puts north up as in the paper's figures.

=======================  ==================  ==============================================
path                     archetype           content
=======================  ==================  ==============================================
``description``          TextDocument        markdown: paper section, parameters (static)
``map/P/uav/i``          Points2D            waypoint x_i(k) of UAV i [m]
``map/P/trail/i``        LineStrips2D        path of UAV i up to step k [m]
``map/P/emitter``        Points2D            true emitter x_t(k) [m]
``map/P/emitter_trail``  LineStrips2D        path of the emitter up to step k [m]
``map/P/ekf``            Points2D            EKF estimate x_hat(k) [m] (steps with a track)
``map/P/ekf_cov``        LineStrips2D        95% ellipse of the EKF covariance P(k) around
                                             x_hat(k) (chi-square 2 dof, 5.991) [m]
``map/P/fix``            Points2D            SDP fix [m] (steps with a fix)
``map/P/range_low``      LineStrips2D        the circle R_l around the true emitter, eq (54)
                                             (when the range constraint is in force) [m]
``bearing/P/uav{i}``     Scalars             theta_i(k) [deg], bearing of the emitter seen
                                             from UAV i, unwrapped over time
``fim_eig/P/min``, max   Scalars             eigenvalues of J at the truth [1/m^2]
``crlb_trace/P``         Scalars             tr CRLB (J1 + J2) at the truth [m^2]
``crlb_trace/P/uaa``     Scalars             tr CRLB of the UAA on R_l around the emitter
                                             [m^2], from the formation step k_f on
                                             (:func:`uaa_limit`; static emitter, R_l in force)
``P_trace/P``            Scalars             tr P of the EKF [m^2]
``margin/P/g1`` .. g4    Scalars             constraint margins of eq (53)-(56) [m]
``rmse/P``               Scalars             sqrt(mean over runs of err^2) [m], all runs
``rmse_log10/P``         Scalars             log10 of the same (the RMSE spans 4 decades)
``rmse/P/bound``         Scalars             sqrt(mean over runs of tr B_k) [m], B_k the track
                                             bound (frame column ``crlb_trace_track``: the CRB
                                             from every snapshot so far); also under
                                             ``rmse_log10/P/bound`` as log10
``consistency/P/nees``   Scalars             log10 of the median over runs of the position NEES
``consistency/P/nis``    Scalars             log10 of the median over runs of the fix's NIS
``consistency/P/lo``, hi Scalars             log10 of the 95% band of that median for a
                                             consistent filter (chi-square 2 dof, n runs)
=======================  ==================  ==============================================

:func:`study_blueprint` frames each map (:func:`map_bounds`: UAVs, trails, emitter and the
R_l circle of the representative run) and gives the maps most of the window.

Non-finite values (no track yet, a singular FIM, a constraint not in force) are not
logged: they show as gaps, and ``rerun rrd compare`` does not treat NaN as equal to NaN.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb

from . import metrics
from .consistency import median_per_step
from .fim import crlb_trace
from .geometry import bearings, covariance_ellipse, uaa
from .planner import formation_time
from .scenario import scenario_from_dict

__all__ = [
    "SIGMA0_LOG_TIMELINE",
    "close_file_recording",
    "efficiency_blueprint",
    "log_efficiency",
    "log_study",
    "map_bounds",
    "open_file_recording",
    "rmse_per_step",
    "series_names",
    "study_blueprint",
    "uaa_limit",
]

#: One colour per policy (RGB), in the order the policies appear in the frame (ten: a swarm_size recording
#: has one series per policy and M).
POLICY_COLORS = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)  # fmt: skip
#: One colour per UAV (RGB).
UAV_COLORS = ((230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180), (70, 240, 240))
EMITTER_COLOR = (0, 0, 0)
#: The J1-only bound of the efficiency recording (EMITTER_COLOR draws the J1 + J2 bound).
BOUND_J1_COLOR = (150, 150, 150)
#: Points per covariance ellipse outline.
ELLIPSE_POINTS = 48
EKF_COLOR = (255, 0, 255)
FIX_COLOR = (128, 128, 128)
RANGE_COLOR = (150, 150, 150)
#: Points per R_l circle.
CIRCLE_POINTS = 73
#: Appended to the description panel when a recording holds a ``crlb_trace/P/uaa`` series.
LIMIT_NOTE = (
    "\n\n**UAA limit.** In the tr CRLB panel, *UAA limit P* is the bound of the uniform angular array "
    "on R_l around the emitter, the best layout the range constraint allows; it starts at the first step "
    "the swarm could have flown into it (the formation-time bound from the start), so before that step "
    "no policy can reach it.\n"
)
#: Blank border of a framed map, as a fraction of the data's extent on each side.
MAP_MARGIN = 0.08


def _color(table: Sequence[tuple[int, int, int]], i: int) -> tuple[int, int, int]:
    return table[i % len(table)]


def _n_uavs(df: pd.DataFrame) -> int:
    """UAVs with a finite position column ``x_uav{i}`` in ``df``."""
    i = 0
    while f"x_uav{i}" in df.columns and np.isfinite(df[f"x_uav{i}"].to_numpy(dtype=float)).any():
        i += 1
    return i


def series_names(df: pd.DataFrame) -> pd.Series:
    """The series each row belongs to: its policy, or ``policy_M{M}`` when ``df`` holds several M."""
    if "M" in df.columns and df["M"].nunique() > 1:
        return df["policy"].astype(str) + "_M" + df["M"].astype(int).astype(str)
    return df["policy"].astype(str)


def rmse_per_step(df: pd.DataFrame) -> pd.DataFrame:
    """RMSE over runs per (series, step), :func:`tdoa.metrics.rmse_per_step` grouped by :func:`series_names`.

    Returns columns ``series, policy, M, step, t, rmse, n`` (``n`` the runs with a finite
    ``err``; ``rmse`` is NaN where ``n = 0``).
    """
    frame = df.assign(series=series_names(df))
    if "M" not in frame.columns:
        frame["M"] = -1
    return metrics.rmse_per_step(frame, by=("series", "policy", "M"))


def _index(step: np.ndarray, t: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("step", sequence=step), rr.TimeColumn("sim_time", duration=t)]


def _series(rec, path: str, step, t, values, *, name: str, color) -> None:
    """One scalar series: static styling, then the finite samples in one ``send_columns``."""
    values = np.asarray(values, dtype=float)
    rec.log(path, rr.SeriesLines(names=name, colors=color), static=True)
    ok = np.isfinite(values)
    if ok.any():
        rec.send_columns(path, indexes=_index(step[ok], t[ok]), columns=rr.Scalars.columns(scalars=values[ok]))


def _display(xy: np.ndarray) -> np.ndarray:
    """Metres to the map's display frame (x, -y): a 2-D view's y axis points down, so north is up."""
    out = np.array(xy, dtype=float)
    out[..., 1] *= -1.0
    return out


def _points(rec, path: str, step, t, xy, *, color, radius: float, label: str | None = None) -> None:
    """One moving point (one per step, finite rows only), styling static; ``xy`` in metres."""
    style = rr.Points2D.from_fields(colors=color, radii=rr.Radius.ui_points(radius), labels=label)
    rec.log(path, style, static=True)
    ok = np.isfinite(xy).all(axis=1)
    if ok.any():
        pos = _display(xy[ok])
        rec.send_columns(path, indexes=_index(step[ok], t[ok]), columns=rr.Points2D.columns(positions=pos))


def _trail(rec, path: str, step, t, xy, *, color) -> None:
    """The path of one point up to each step (finite rows only), styling static; ``xy`` in metres."""
    rec.log(path, rr.LineStrips2D.from_fields(colors=color, radii=rr.Radius.ui_points(1.0)), static=True)
    ok = np.isfinite(xy).all(axis=1)
    if ok.any():
        pts = _display(xy[ok])
        strips = [pts[: k + 1] for k in range(len(pts))]
        rec.send_columns(path, indexes=_index(step[ok], t[ok]), columns=rr.LineStrips2D.columns(strips=strips))


def _circles(centres: np.ndarray, radius: float) -> np.ndarray:
    """Circles of ``radius`` [m] around each row of ``centres`` (n, 2): (n, CIRCLE_POINTS, 2) [m]."""
    phi = np.linspace(0.0, 2.0 * np.pi, CIRCLE_POINTS)
    ring = radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    return centres[:, None, :] + ring[None, :, :]


def _series_scenario(config: dict | None, series: str, M: int) -> dict | None:
    """The scenario (``config.json`` form) a series ran on; the arm with ``M`` UAVs when there are several."""
    if not config or "scenarios" not in config:
        return None
    policy = series.rsplit("_M", 1)[0] if series not in config.get("policies", {}) else series
    labels = config.get("policies", {}).get(policy, {}).get("scenarios", list(config["scenarios"]))
    scenarios = [config["scenarios"][a] for a in labels if a in config["scenarios"]]
    scenarios = [sc for sc in scenarios if len(sc.get("uav_start", ())) == M] or scenarios
    return scenarios[0] if scenarios else None


def range_low_radius(config: dict | None, series: str, M: int) -> float | None:
    """R_l [m] of the scenario a series ran on when its range constraint (eq 54) is in force, else None.

    ``config`` is a study's ``config.json`` content (``scenarios`` by arm label, ``policies``
    naming each result policy's arms); the arm with ``M`` UAVs is chosen when there are several.
    """
    sc = _series_scenario(config, series, M)
    if sc is None:
        return None
    planner = sc.get("planner", {})
    return float(planner["R_l"]) if "range_low" in planner.get("constraints", ()) else None


def uaa_limit(config: dict | None, series: str, M: int) -> tuple[int, float] | None:
    """The formation step k_f and tr CRLB [m^2] of the UAA on R_l around the emitter, or None.

    The limit is ``tr CRLB`` (J1 + J2, the scenario's noise and reference sensor) of
    :func:`tdoa.geometry.uaa` (M, R_l) centred on the emitter, the best layout the range
    constraint allows (eq 54, Theorem 1). No swarm reaches it before the formation-time
    bound (:func:`tdoa.planner.formation_time` from the start waypoints and headings); the
    closed loop's first row is the start, so the layout can first exist at
    ``k_f = 1 + steps``. None unless the range constraint is in force and the emitter is
    static (zero start velocity and no acceleration noise): a moving emitter has no fixed
    layout to form.
    """
    sc = _series_scenario(config, series, M)
    if sc is None or range_low_radius(config, series, M) is None:
        return None
    x, vx, y, vy = (float(v) for v in sc["emitter_start"])
    if vx != 0.0 or vy != 0.0 or float(sc.get("emitter_accel_std", 0.0)) != 0.0:
        return None
    scenario = scenario_from_dict(sc)
    start = np.asarray(scenario.uav_start, dtype=float)
    emitter = np.array([x, y])
    bound = formation_time(start, np.full(len(start), scenario.heading_start), emitter, scenario.planner)
    best = uaa(len(start), scenario.planner.R_l, center=emitter)
    return 1 + int(bound.steps), float(crlb_trace(best, emitter, scenario.noise, ref=scenario.ref))


def map_bounds(
    df: pd.DataFrame, config: dict | None = None, *, representative_run: int = 0
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The (x, y) ranges [m], in the display frame (x, -y), of one frame for every map of ``df``.

    The frame holds, for every series, the representative run's UAV waypoints, the emitter's
    path and the R_l circle around it (:func:`range_low_radius`), with a border of
    :data:`MAP_MARGIN` of the extent (at least 100 m) on each side; one frame for all series
    so that the maps compare at one scale.
    """
    series = series_names(df)
    pts = []
    for name in dict.fromkeys(series.tolist()):
        rows = df[(series == name) & (df["run"] == representative_run)]
        M = int(rows["M"].iloc[0]) if "M" in rows.columns else _n_uavs(rows)
        truth = rows[["x_true", "y_true"]].to_numpy(dtype=float)
        pts += [truth, *(rows[[f"x_uav{i}", f"y_uav{i}"]].to_numpy(dtype=float) for i in range(M))]
        r_l = range_low_radius(config, name, M)
        if r_l is not None:
            pts.append(_circles(truth[np.isfinite(truth).all(axis=1)], r_l).reshape(-1, 2))
    xy = _display(np.concatenate(pts))
    xy = xy[np.isfinite(xy).all(axis=1)]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = np.maximum(MAP_MARGIN * (hi - lo), 100.0)
    return (float(lo[0] - pad[0]), float(hi[0] + pad[0])), (float(lo[1] - pad[1]), float(hi[1] + pad[1]))


def _outlines(rec, path: str, step, t, outlines: np.ndarray, *, color) -> None:
    """One closed outline per step (n, k, 2) [m] (steps with a finite outline), styling static."""
    rec.log(path, rr.LineStrips2D.from_fields(colors=color, radii=rr.Radius.ui_points(1.0)), static=True)
    ok = np.isfinite(outlines).all(axis=(1, 2))
    if ok.any():
        strips = rr.LineStrips2D.columns(strips=list(_display(outlines[ok])))
        rec.send_columns(path, indexes=_index(step[ok], t[ok]), columns=strips)


def _log_run(rec, run: pd.DataFrame, policy: str, M: int, color, r_l: float | None = None) -> None:
    """The representative run of one policy: map entities (the R_l circle when ``r_l``) and per-run series."""
    run = run.sort_values("step")
    step = run["step"].to_numpy(dtype=np.int64)
    t = run["t"].to_numpy(dtype=float)
    uav = np.stack([run[[f"x_uav{i}", f"y_uav{i}"]].to_numpy(dtype=float) for i in range(M)], axis=1)  # (n, M, 2)
    truth = run[["x_true", "y_true"]].to_numpy(dtype=float)
    _trail(rec, f"map/{policy}/emitter_trail", step, t, truth, color=EMITTER_COLOR)
    for i in range(M):
        c = _color(UAV_COLORS, i)
        _points(rec, f"map/{policy}/uav/{i}", step, t, uav[:, i], color=c, radius=5.0, label=f"U{i}")
        _trail(rec, f"map/{policy}/trail/{i}", step, t, uav[:, i], color=c)
    # The emitter, the estimate and the fix sit together once the track converges, with the UAVs
    # near them on R_l: colours (the description names them), labels only on the UAVs.
    _points(rec, f"map/{policy}/emitter", step, t, truth, color=EMITTER_COLOR, radius=6.0)
    ekf = run[["x_hat", "y_hat"]].to_numpy(dtype=float)
    _points(rec, f"map/{policy}/ekf", step, t, ekf, color=EKF_COLOR, radius=4.0)
    cov = run[["P_xx", "P_xy", "P_xy", "P_yy"]].to_numpy(dtype=float).reshape(-1, 2, 2)
    _outlines(rec, f"map/{policy}/ekf_cov", step, t, covariance_ellipse(ekf, cov, n=ELLIPSE_POINTS), color=EKF_COLOR)
    fix = run[["x_fix", "y_fix"]].to_numpy(dtype=float)
    _points(rec, f"map/{policy}/fix", step, t, fix, color=FIX_COLOR, radius=2.5)
    if r_l is not None:
        _outlines(rec, f"map/{policy}/range_low", step, t, _circles(truth, r_l), color=RANGE_COLOR)

    theta = np.degrees(np.unwrap(bearings(uav, truth), axis=0))  # (n, M)
    for i in range(M):
        _series(
            rec, f"bearing/{policy}/uav{i}", step, t, theta[:, i], name=f"θ{i} {policy}", color=_color(UAV_COLORS, i)
        )
    _series(rec, f"fim_eig/{policy}/min", step, t, run["fim_eig_min"], name=f"λ_min {policy}", color=color)
    _series(rec, f"fim_eig/{policy}/max", step, t, run["fim_eig_max"], name=f"λ_max {policy}", color=color)
    _series(rec, f"crlb_trace/{policy}", step, t, run["crlb_trace"], name=f"tr CRLB {policy}", color=color)
    _series(rec, f"P_trace/{policy}", step, t, run["P_trace"], name=f"tr P {policy}", color=color)
    for g in range(1, 5):
        c = _color(UAV_COLORS, g - 1)
        _series(rec, f"margin/{policy}/g{g}", step, t, run[f"margin_g{g}"], name=f"g{g} {policy}", color=c)


def log_study(
    rec: rr.RecordingStream,
    df: pd.DataFrame,
    config: dict | None = None,
    *,
    description_md: str,
    representative_run: int = 0,
) -> None:
    """Log a Monte Carlo frame to ``rec`` (entity paths in the module docstring).

    Parameters
    ----------
    rec
        The recording stream (its ``log_time`` should be disabled for reproducible files).
    df
        The tidy frame of :func:`tdoa.simulate.run_monte_carlo` (or as read back from
        ``results.parquet``).
    config
        The study's ``config.json`` content (scenarios by arm label, as
        :func:`tdoa.scenario.scenario_to_dict` gives them, and the arms of each policy):
        appended to the description as a JSON block, and its R_l draws the range circle
        (``None``: neither).
    description_md
        Markdown shown in the description panel.
    representative_run
        The run shown on the map and in the per-run series, for every series.
    """
    required = {"policy", "run", "step", "t", "err", "x_true", "y_true", "x_uav0", "y_uav0"}
    missing = sorted(required - set(df.columns))
    if missing:
        raise ValueError(f"df must be a run_monte_carlo frame; missing columns {missing}")
    runs = set(df["run"].unique().tolist())
    if representative_run not in runs:
        raise ValueError(f"representative_run must be one of the runs {sorted(runs)}; got {representative_run!r}")
    rmse = rmse_per_step(df)
    series = series_names(df)
    limits = False
    for k, name in enumerate(dict.fromkeys(series.tolist())):
        color = _color(POLICY_COLORS, k)
        rows = df[series == name]
        M = int(rows["M"].iloc[0]) if "M" in rows.columns else _n_uavs(rows)
        run = rows[rows["run"] == representative_run]
        _log_run(rec, run, name, M, color, r_l=range_low_radius(config, name, M))
        limit = uaa_limit(config, name, M)
        step = np.unique(run["step"].to_numpy(dtype=np.int64))
        if limit is not None and (step >= limit[0]).any():  # an episode shorter than k_f: no series
            k_f, value = limit
            step = step[step >= k_f]
            t = run.groupby("step")["t"].first().loc[step].to_numpy(dtype=float)
            values = np.full(step.shape, value)
            _series(rec, f"crlb_trace/{name}/uaa", step, t, values, name=f"UAA limit {name}", color=color)
            limits = True
        r = rmse[rmse["series"] == name]
        step, t, value = r["step"].to_numpy(dtype=np.int64), r["t"].to_numpy(dtype=float), r["rmse"].to_numpy()
        _series(rec, f"rmse/{name}", step, t, value, name=name, color=color)
        with np.errstate(divide="ignore"):
            _series(rec, f"rmse_log10/{name}", step, t, np.log10(value), name=f"log10 {name}", color=color)
        if "crlb_trace_track" in rows.columns:
            _log_track_bound(rec, rows, name, color)
        if {"nees", "nis"} <= set(rows.columns):
            _log_consistency(rec, rows, name, color)
    text = description_md + (LIMIT_NOTE if limits else "")
    if config is not None:
        text += "\n\n## Scenario (config.json)\n\n```json\n" + json.dumps(config, indent=2, sort_keys=True) + "\n```\n"
    rec.log("description", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def _log_track_bound(rec, rows: pd.DataFrame, name: str, color) -> None:
    """sqrt of the mean over runs of the track bound's trace per step, beside the RMSE it bounds (inf, at step 1 of
    a moving emitter, is not logged)."""
    b = metrics.track_bound_per_step(rows, by=())
    step, t, value = b["step"].to_numpy(dtype=np.int64), b["t"].to_numpy(dtype=float), b["bound"].to_numpy()
    label = f"√ mean tr B_k {name}"
    light = tuple(int(c + 0.5 * (255 - c)) for c in color)  # the policy's colour, paler: the bound beside its RMSE
    _series(rec, f"rmse/{name}/bound", step, t, value, name=label, color=light)
    with np.errstate(divide="ignore"):
        _series(rec, f"rmse_log10/{name}/bound", step, t, np.log10(value), name=f"log10 {label}", color=light)


def _log_consistency(rec, rows: pd.DataFrame, name: str, color) -> None:
    """log10 of the median NEES and NIS over runs per step, and the 95% band of that median (chi-square 2 dof)."""
    grey = (150, 150, 150)
    for col in ("nees", "nis"):
        m = median_per_step(rows, col, by=())
        step, t = m["step"].to_numpy(dtype=np.int64), m["t"].to_numpy(dtype=float)
        with np.errstate(divide="ignore"):
            label = f"log10 median {col.upper()} {name}"
            _series(rec, f"consistency/{name}/{col}", step, t, np.log10(m["median"]), name=label, color=color)
            if col == "nees":
                for side in ("lo", "hi"):
                    label = f"95% band {name}"
                    _series(rec, f"consistency/{name}/{side}", step, t, np.log10(m[side]), name=label, color=grey)


def study_blueprint(
    policies: Sequence[str], bounds: tuple[tuple[float, float], tuple[float, float]] | None = None
) -> rrb.Blueprint:
    """Default layout: the maps (a grid taking most of the window) left; RMSE, bearings and the rest right.

    ``policies`` are the series names (:func:`series_names`), in display order; ``bounds``
    (:func:`map_bounds`: x and y ranges [m]) frames every map, else the viewer fits the data
    it sees. Bearings get one tab per series (the UAV colours of its map); the description is a
    tab beside the per-run plots; the side panels start collapsed.
    """
    frame = None if bounds is None else rrb.VisualBounds2D(x_range=bounds[0], y_range=bounds[1])
    maps = [rrb.Spatial2DView(origin=f"map/{p}", name=f"map: {p} (run shown)", visual_bounds=frame) for p in policies]
    grid = rrb.Grid(*maps, grid_columns=1 if len(maps) == 1 else 2 if len(maps) <= 4 else 3)
    right = rrb.Vertical(
        rrb.Tabs(
            rrb.TimeSeriesView(origin="rmse_log10", name="log10 RMSE over runs [m]"),
            rrb.TimeSeriesView(origin="rmse", name="RMSE over runs [m]"),
        ),
        rrb.Tabs(*[rrb.TimeSeriesView(origin=f"bearing/{p}", name=f"θ_i [deg] {p}") for p in policies]),
        rrb.Tabs(
            rrb.TextDocumentView(origin="description", name="description"),
            rrb.TimeSeriesView(origin="fim_eig", name="FIM eigenvalues [1/m²]"),
            rrb.TimeSeriesView(origin="crlb_trace", name="tr CRLB [m²]"),
            rrb.TimeSeriesView(origin="P_trace", name="tr P [m²]"),
            rrb.TimeSeriesView(origin="margin", name="constraint margins [m]"),
            rrb.TimeSeriesView(origin="consistency", name="log10 median NEES / NIS, 95% band"),
        ),
    )
    return rrb.Blueprint(
        rrb.Horizontal(grid, right, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="step", state="collapsed"),
    )


def open_file_recording(app_id: str, recording_id: str, path: str | os.PathLike, blueprint: rrb.Blueprint):
    """A recording stream writing to a temporary file next to ``path``; no viewer, no ``log_time``.

    The recording id is fixed by the caller and no recording properties (start time) are
    sent, so the same data gives the same content (``rerun rrd compare``). Finish with
    :func:`close_file_recording`, which moves the file into place atomically.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # No time-based batching: chunk boundaries and order then depend on the data alone, not
    # on how fast it was logged (``rerun rrd compare`` compares chunk by chunk).
    batcher = rr.ChunkBatcherConfig.NEVER()
    rec = rr.RecordingStream(app_id, recording_id=recording_id, send_properties=False, batcher_config=batcher)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(path.with_name(f".{path.name}.tmp"), default_blueprint=blueprint)
    return rec


def close_file_recording(rec: rr.RecordingStream, path: str | os.PathLike) -> Path:
    """Flush and close ``rec`` (from :func:`open_file_recording`) and move its file to ``path``."""
    path = Path(path)
    rec.flush()
    rec.disconnect()
    os.replace(path.with_name(f".{path.name}.tmp"), path)
    return path


#: (path root, column): every finite fix, each estimator against the bound it targets (J1 for the mean-only
#: estimators, J1 + J2 for ML), against J1, and the RMSE itself, as the report's efficiency figure.
_EFFICIENCY_SERIES = (
    ("efficiency", "efficiency_ratio_all_target"),
    ("efficiency_j1", "efficiency_ratio_all_j1"),
    ("rmse", "rmse_all"),
)


#: The efficiency recording's default timeline: sigma0 on a log scale, 1000 log10(sigma0 / 1 mm).
SIGMA0_LOG_TIMELINE = "log10_sigma0_mm_x1000"


def _sigma0_log(sigma0: np.ndarray) -> np.ndarray:
    return np.rint(1e3 * np.log10(np.asarray(sigma0, dtype=float) * 1e3)).astype(np.int64)


def _sigma0_index(sigma0: np.ndarray) -> list:
    """Both sigma0 timelines of the efficiency recording for sigma0 [m] values (logarithmic first)."""
    mm = np.rint(np.asarray(sigma0, dtype=float) * 1e3).astype(np.int64)
    return [rr.TimeColumn(SIGMA0_LOG_TIMELINE, sequence=_sigma0_log(sigma0)), rr.TimeColumn("sigma0_mm", sequence=mm)]


def log_efficiency(rec: rr.RecordingStream, df: pd.DataFrame, *, description_md: str) -> None:
    """Log the frame of :func:`tdoa.estimators.estimator_efficiency` (RMSE / sqrt(tr CRLB) against sigma0).

    Timelines (sequences): ``log10_sigma0_mm_x1000`` = round(1000 log10(sigma0 / 1 mm)), the default x axis (3000
    is 1 m, 4000 10 m, 5000 100 m: a logarithmic sigma0 axis, which Rerun's time-series views do not offer), and
    ``sigma0_mm``, sigma0 in millimetres (linear). The RMSE is over
    every finite fix, whatever its status (in the far field few fixes are ``ok``). Paths
    ``efficiency/{geometry}/{estimator}`` (RMSE / sqrt(tr CRLB) of the bound the estimator targets: J1 for
    the closed form and the SDP, J1 + J2 for ML) and ``efficiency_j1/{geometry}/{estimator}`` (against
    the J1-only bound), ``rmse/{geometry}/{estimator}`` and ``rmse/{geometry}/crlb`` [m] (J1 + J2);
    ``rmse_log10/{geometry}/{estimator}``, ``rmse_log10/{geometry}/crlb`` (J1 + J2) and
    ``rmse_log10/{geometry}/crlb_j1`` (J1 alone), log10 of metres: both bounds on one axis (in the far field
    J1 alone bounds them far above J1 + J2, which a linear axis cannot show); ``description`` (markdown).
    """
    required = {"geometry", "sigma0", "estimator", "crlb_rmse", "crlb_rmse_j1", *(c for _, c in _EFFICIENCY_SERIES)}
    missing = sorted(required - set(df.columns))
    if missing:
        raise ValueError(f"df must be an estimator_efficiency frame; missing columns {missing}")
    rec.log("description", rr.TextDocument(description_md, media_type=rr.MediaType.MARKDOWN), static=True)
    for geometry, g in df.groupby("geometry", sort=False):
        for k, (estimator, e) in enumerate(g.groupby("estimator", sort=False)):
            e = e.sort_values("sigma0")
            sigma0 = e["sigma0"].to_numpy(dtype=float)
            color = _color(POLICY_COLORS, k)
            for root, column in _EFFICIENCY_SERIES:
                path = f"{root}/{geometry}/{estimator}"
                rec.log(path, rr.SeriesLines(names=estimator, colors=color), static=True)
                _sigma0_series(rec, path, sigma0, e[column].to_numpy(dtype=float))
            path = f"rmse_log10/{geometry}/{estimator}"
            rec.log(path, rr.SeriesLines(names=f"log10 {estimator}", colors=color), static=True)
            _sigma0_series(rec, path, sigma0, _log10_positive(e["rmse_all"].to_numpy(dtype=float)))
        c = g.drop_duplicates("sigma0").sort_values("sigma0")
        sigma0 = c["sigma0"].to_numpy(dtype=float)
        full, j1 = c["crlb_rmse"].to_numpy(dtype=float), c["crlb_rmse_j1"].to_numpy(dtype=float)
        rec.log(f"rmse/{geometry}/crlb", rr.SeriesLines(names="sqrt tr CRLB", colors=EMITTER_COLOR), static=True)
        _sigma0_series(rec, f"rmse/{geometry}/crlb", sigma0, full)
        for name, values, color in (("crlb", full, EMITTER_COLOR), ("crlb_j1", j1, BOUND_J1_COLOR)):
            path = f"rmse_log10/{geometry}/{name}"
            label = "log10 sqrt tr CRLB (J1 + J2)" if name == "crlb" else "log10 sqrt tr CRLB (J1 alone)"
            rec.log(path, rr.SeriesLines(names=label, colors=color), static=True)
            _sigma0_series(rec, path, sigma0, _log10_positive(values))


def _log10_positive(values: np.ndarray) -> np.ndarray:
    """log10 of ``values``, NaN where a value is not finite and positive (left out of the plot)."""
    out = np.full(values.shape, np.nan)
    ok = np.isfinite(values) & (values > 0.0)
    out[ok] = np.log10(values[ok])
    return out


def _sigma0_series(rec: rr.RecordingStream, path: str, sigma0: np.ndarray, values: np.ndarray) -> None:
    """Send the finite ``values`` against both sigma0 timelines (:func:`_sigma0_index`)."""
    ok = np.isfinite(values)
    if ok.any():
        rec.send_columns(path, indexes=_sigma0_index(sigma0[ok]), columns=rr.Scalars.columns(scalars=values[ok]))


def efficiency_blueprint(geometries: Sequence[str], sigma0: Sequence[float] | None = None) -> rrb.Blueprint:
    """Default layout of :func:`log_efficiency`: per geometry, the efficiency ratio and the RMSE against sigma0.

    The x axis is the logarithmic timeline :data:`SIGMA0_LOG_TIMELINE`. ``sigma0`` [m] (the swept values)
    fixes every plot's x range to the whole sweep; the side
    panels start collapsed.
    """
    axis = None
    if sigma0 is not None and len(sigma0):
        x = _sigma0_log(sigma0)
        lo, hi = int(x.min()), int(x.max())
        pad = max((hi - lo) // 50, 1)
        start = rrb.TimeRangeBoundary.absolute(seq=lo - pad)
        axis = rrb.TimeAxis(view_range=rr.TimeRange(start=start, end=rrb.TimeRangeBoundary.absolute(seq=hi + pad)))
    views = []
    for g in geometries:
        views.append(rrb.TimeSeriesView(origin=f"efficiency/{g}", name=f"{g}: RMSE / sqrt(tr CRLB)", axis_x=axis))
        views.append(rrb.TimeSeriesView(origin=f"rmse/{g}", name=f"{g}: RMSE and sqrt(tr CRLB) [m]", axis_x=axis))
        views.append(rrb.TimeSeriesView(origin=f"rmse_log10/{g}", name=f"{g}: log10 RMSE and both bounds [m]",
                                        axis_x=axis, plot_legend=rrb.Corner2D.LeftTop))  # fmt: skip
    grid = rrb.Grid(*views)
    return rrb.Blueprint(
        rrb.Horizontal(grid, rrb.TextDocumentView(origin="description", name="description"), column_shares=[3, 1]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=SIGMA0_LOG_TIMELINE, state="collapsed"),
    )
