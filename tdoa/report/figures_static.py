"""Figures of the static studies: Fig 1 (Tr J surface), Fig 2 (optimal geometries), CRLB maps, estimator efficiency.

``static_geometry`` results are long: ``panel, layout, M, sensor, x, y, value`` (see the
package docstring); ``estimator_efficiency`` is the frame of
:func:`tdoa.estimators.efficiency.estimator_efficiency`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .data import StudyData
from .plotting import (
    FigureItem,
    blank_figure,
    guarded,
    km,
    legend_right,
    missing,
    new_figure,
    policy_color,
    save_png,
    uav_color,
)
from .theory import grid_maxima

__all__ = [
    "surface_grid",
    "fig1_figure",
    "fig2_figure",
    "crlb_map_figure",
    "efficiency_figure",
    "efficiency_thresholds",
    "mse_ratio",
    "target_bound",
]

#: Efficient band of MSE / tr CRLB (each estimator against its own bound, :func:`target_bound`): within a
#: factor 2 of the bound in mean-square error. The threshold σ0 is the first σ0 outside it.
EFFICIENT_BAND = (0.5, 2.0)
#: Estimators that maximise the full likelihood (mean and covariance of z): their bound is J1 + J2.
FULL_LIKELIHOOD = ("ml",)
_EST_COLORS = {"sdp": "#1f77b4", "closed_form": "#ff7f0e", "ml": "#2ca02c"}


def _panel(sd: StudyData, panel: str) -> pd.DataFrame:
    df = sd.df
    return df[df["panel"] == panel] if sd.ok else pd.DataFrame()


def _config_point(sd: StudyData, panel: str, name: str) -> np.ndarray:
    """A point from ``config[panel][name]`` (e.g. the emitter of the optimal layouts), default the origin."""
    value = (sd.config.get(panel) or {}).get(name) if isinstance(sd.config.get(panel), dict) else None
    try:
        p = np.asarray(value, dtype=float).reshape(2)
    except (TypeError, ValueError):
        return np.zeros(2)
    return p if np.isfinite(p).all() else np.zeros(2)


def _map_sensors(sd: StudyData, layout: str, rows: pd.DataFrame) -> np.ndarray | None:
    """Sensor positions of a CRLB-map layout: rows with ``sensor >= 0``, else ``config.crlb_map.layouts``."""
    if "sensor" in rows.columns and (rows["sensor"] >= 0).any():
        return rows[rows["sensor"] >= 0][["x", "y"]].to_numpy(float)
    layouts = ((sd.config.get("crlb_map") or {}).get("layouts") or {}) if isinstance(sd.config, dict) else {}
    try:
        return np.asarray(layouts[layout]["sensors"], dtype=float).reshape(-1, 2)
    except (KeyError, TypeError, ValueError):
        return None


def surface_grid(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, V)`` from long rows ``x = A, y = B, value``: axes ascending, V[i, j] at (A_i, B_j), NaN gaps."""
    try:
        grid = df.pivot(index="x", columns="y", values="value")
    except ValueError:  # duplicated (x, y): keep the first
        grid = df.pivot_table(index="x", columns="y", values="value", aggfunc="first", dropna=False)
    grid = grid.sort_index().sort_index(axis=1)
    return grid.index.to_numpy(float), grid.columns.to_numpy(float), grid.to_numpy(float)


@guarded
def fig1_figure(sd: StudyData, out: Path, *, key: str, title: str, caption: str) -> FigureItem:
    """Fig 1: Tr J for M = 3 over (A, B) as a 3-D surface (a) and contours (b), maxima marked."""
    rows = _panel(sd, "trj_surface")
    if not sd.ok or rows.empty:
        return missing(key, title, caption, sd.name, sd.reason or "no trj_surface panel")
    layout = "M3" if (rows["layout"] == "M3").any() else rows["layout"].iloc[0]
    A, B, V = surface_grid(rows[rows["layout"] == layout])
    peaks = grid_maxima(A, B, V)
    fig = blank_figure(10.0, 4.2)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    AA, BB = np.meshgrid(A, B, indexing="ij")
    # 3-D view on a grid of at most ~60 x 60 points of the domain (triangulated: no NaN outside A + B <= 360)
    stride = max(1, int(np.ceil(max(len(A), len(B)) / 60)))
    sub = (slice(None, None, stride), slice(None, None, stride))
    ok = np.isfinite(V[sub])
    ax3.plot_trisurf(AA[sub][ok], BB[sub][ok], V[sub][ok], cmap="viridis", linewidth=0, antialiased=False)
    ax3.set_xlabel("A [deg]")
    ax3.set_ylabel("B [deg]")
    ax3.set_zlabel("Tr J [1/m²]")
    ax3.set_title("(a) Tr J", fontsize=9)
    ax = fig.add_subplot(1, 2, 2)
    cs = ax.contourf(AA, BB, np.ma.masked_invalid(V), levels=20, cmap="viridis")
    ax.contour(AA, BB, np.ma.masked_invalid(V), levels=20, colors="k", linewidths=0.3)
    fig.colorbar(cs, ax=ax, label="Tr J [1/m²]")
    for a, b in peaks:
        ax.plot(a, b, "r*", ms=12)
        ax.annotate(f"max ({a:.0f}°, {b:.0f}°)", (a, b), textcoords="offset points", xytext=(6, 6), color="r")
    ax.set_xlabel("A [deg]")
    ax.set_ylabel("B [deg]")
    ax.set_aspect("equal")
    ax.set_title(f"(b) contours, layout {layout}", fontsize=9)
    note = "maxima at " + ", ".join(f"(A, B) = ({a:.0f}°, {b:.0f}°)" for a, b in peaks)
    axes_def = sd.config.get("trj_surface") if isinstance(sd.config.get("trj_surface"), dict) else {}
    if axes_def.get("A") and axes_def.get("B"):
        note += f"; axes as saved: A = {axes_def['A']}, B = {axes_def['B']}"
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key), note)


@guarded
def fig2_figure(sd: StudyData, out: Path, *, key: str, title: str, caption: str) -> FigureItem:
    """Fig 2: the optimal geometries for M = 3, 4, 5 (sensors, emitter, tr CRLB in the title)."""
    rows = _panel(sd, "optimal_geometry")
    if not sd.ok or rows.empty:
        return missing(key, title, caption, sd.name, sd.reason or "no optimal_geometry panel")
    layouts = sorted(rows["layout"].unique())
    fig, axes = new_figure(1, len(layouts), width=3.4, height=3.4)
    notes = []
    for ax, layout in zip(axes[0], layouts, strict=True):
        g = rows[rows["layout"] == layout]
        sens = g[g["sensor"] >= 0].sort_values("sensor") if "sensor" in g.columns else g
        em = g[g["sensor"] < 0] if "sensor" in g.columns else g.iloc[:0]
        e = em[["x", "y"]].to_numpy(float)[0] if len(em) else _config_point(sd, "optimal_geometry", "emitter")
        s = sens[["x", "y"]].to_numpy(float)
        for i, p in enumerate(s):
            ax.plot([km(e[0]), km(p[0])], [km(e[1]), km(p[1])], ":", color="grey", lw=0.8)
            ax.plot(km(p[0]), km(p[1]), "o", color=uav_color(i), ms=8)
            ax.annotate(f"S{i + 1}", (km(p[0]), km(p[1])), textcoords="offset points", xytext=(5, 5), fontsize=8)
        ax.plot(*km(e), "^", color="red", ms=9)
        tr = float(np.nanmin(sens["value"])) if len(sens) else np.nan
        notes.append(f"{layout}: tr CRLB = {tr:.4g} m²")
        ax.set_title(f"{layout}: tr CRLB = {tr:.4g} m²", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [km]")
        ax.set_ylabel("y [km]")
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key), "; ".join(notes))


@guarded
def crlb_map_figure(sd: StudyData, out: Path, *, key: str, title: str, caption: str) -> FigureItem:
    """log10 tr CRLB over emitter positions for each sensor layout (white: singular FIM)."""
    rows = _panel(sd, "crlb_map")
    if not sd.ok or rows.empty:
        return missing(key, title, caption, sd.name, sd.reason or "no crlb_map panel")
    layouts = list(dict.fromkeys(rows["layout"].tolist()))
    grids = {}
    for layout in layouts:
        g = rows[rows["layout"] == layout]
        X, Y, V = surface_grid(g[g["sensor"] < 0] if "sensor" in g.columns else g)
        with np.errstate(divide="ignore", invalid="ignore"):
            grids[layout] = X, Y, np.where(np.isfinite(V) & (V > 0), np.log10(V), np.nan)
    finite = np.concatenate([L[np.isfinite(L)] for _, _, L in grids.values()])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    fig, axes = new_figure(1, len(layouts), width=4.2, height=3.6)
    for ax, layout in zip(axes[0], layouts, strict=True):
        g = rows[rows["layout"] == layout]
        X, Y, L = grids[layout]
        dx = (X[1] - X[0]) / 2 if len(X) > 1 else 0.5
        dy = (Y[1] - Y[0]) / 2 if len(Y) > 1 else 0.5
        extent = km([X[0] - dx, X[-1] + dx, Y[0] - dy, Y[-1] + dy])
        mesh = ax.imshow(np.ma.masked_invalid(L).T, origin="lower", extent=extent, cmap="magma_r", vmin=vmin, vmax=vmax)
        fig.colorbar(mesh, ax=ax, label="log10 tr CRLB [m²]")
        sensors = _map_sensors(sd, layout, g)
        if sensors is not None and len(sensors):
            ax.plot(*km(sensors).T, "c^", ms=5, mec="k", mew=0.4, label="sensors")
            legend_right(ax, fontsize=7)
        ax.set_aspect("equal")
        ax.set_title(layout, fontsize=9)
        ax.set_xlabel("emitter x [km]")
        ax.set_ylabel("emitter y [km]")
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key))


def target_bound(estimator: str) -> str:
    """The bound an estimator can reach: ``"j1"`` for the mean-only estimators (least squares, closed form,
    SDP use only the mean structure of z and cannot exploit J2), ``"j1j2"`` for the full-likelihood ML."""
    return "j1j2" if estimator in FULL_LIKELIHOOD else "j1"


def mse_ratio(frame: pd.DataFrame) -> np.ndarray:
    """MSE / tr CRLB of each row against its estimator's own bound (:func:`target_bound`).

    The MSE is over every finite fix whatever its status (``rmse_all``): in the far field almost no fix is
    ``ok``, and the few that are would describe the status test, not the estimator. Frames without that
    column (older results) fall back to the ``ok`` fixes.
    """
    j1 = frame["crlb_rmse_j1"] if "crlb_rmse_j1" in frame.columns else frame["crlb_rmse"]
    own = np.where([target_bound(e) == "j1j2" for e in frame["estimator"]], frame["crlb_rmse"], j1)
    rmse = frame["rmse_all"] if "rmse_all" in frame.columns else frame["rmse"]
    return (rmse.to_numpy(float) / np.asarray(own, float)) ** 2


def efficiency_thresholds(df: pd.DataFrame) -> pd.DataFrame:
    """Per (geometry, estimator): ``threshold_sigma0``, the smallest σ0 whose MSE / tr CRLB (own bound) lies
    outside :data:`EFFICIENT_BAND` (NaN: efficient over the whole sweep), and ``text`` describing it."""
    rows = []
    lo, hi = EFFICIENT_BAND
    for (geom, est), g in df.groupby(["geometry", "estimator"], sort=False):
        g = g.sort_values("sigma0")
        ratio = mse_ratio(g)
        sig = g["sigma0"].to_numpy(float)
        bound = "J1 + J2" if target_bound(est) == "j1j2" else "J1"
        out = ~((ratio >= lo) & (ratio <= hi))
        if not out.any():
            thr, text = np.nan, f"{geom}/{est}: MSE/CRLB({bound}) in [{lo:g}, {hi:g}] up to σ0 = {sig.max():g} m"
        elif out[0]:
            thr, text = (
                sig[0],
                f"{geom}/{est}: outside the band already at σ0 = {sig[0]:g} m (MSE ratio {ratio[0]:.3g})",
            )
        else:
            k = int(np.argmax(out))
            thr, text = sig[k], f"{geom}/{est}: leaves the band at σ0 = {sig[k]:g} m (MSE ratio {ratio[k]:.3g})"
        rows.append({"geometry": geom, "estimator": est, "threshold_sigma0": thr, "text": text})
    return pd.DataFrame(rows, columns=["geometry", "estimator", "threshold_sigma0", "text"])


@guarded
def efficiency_figure(sd: StudyData, out: Path, *, key: str, title: str, caption: str) -> FigureItem:
    """MSE / tr CRLB against σ0 (log axes), one panel per geometry, each estimator against its own bound."""
    if not sd.ok:
        return missing(key, title, caption, sd.name, sd.reason or "not run")
    df = sd.df
    geoms = list(dict.fromkeys(df["geometry"].tolist()))
    ncols = min(3, len(geoms))
    nrows = -(-len(geoms) // ncols)
    fig, axes = new_figure(nrows, ncols, width=4.2, height=3.3)
    thr = efficiency_thresholds(df)
    notes, handles = [], {}
    for ax, geom in zip(axes.flat, geoms, strict=False):
        g = df[df["geometry"] == geom]
        band = ax.axhspan(*EFFICIENT_BAND, color="grey", alpha=0.15, lw=0)
        handles.setdefault(f"band: MSE/CRLB in [{EFFICIENT_BAND[0]:g}, {EFFICIENT_BAND[1]:g}]", band)
        for j, (est, e) in enumerate(g.groupby("estimator", sort=False)):
            e = e.sort_values("sigma0")
            c = _EST_COLORS.get(est, policy_color(est, j))
            bound = "J1 + J2" if target_bound(est) == "j1j2" else "J1"
            (line,) = ax.loglog(e["sigma0"], mse_ratio(e), "o-" if bound == "J1" else "s-", color=c, ms=4)
            handles.setdefault(f"{est}: MSE / tr CRLB({bound})", line)
            t = thr[(thr["geometry"] == geom) & (thr["estimator"] == est)]
            if len(t):
                notes.append(t["text"].iloc[0])
                if np.isfinite(t["threshold_sigma0"].iloc[0]):
                    ax.axvline(t["threshold_sigma0"].iloc[0], color=c, ls="--", lw=0.8)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel("σ0 [m]")
        ax.set_ylabel("MSE / tr CRLB")
        ax.set_title(f"{geom} (M = {int(g['M'].iloc[0]) if 'M' in g else '?'})", fontsize=9)
    for ax in list(axes.flat)[len(geoms) :]:
        ax.set_visible(False)
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center", ncols=min(4, len(handles)),
               fontsize=7, frameon=False)  # fmt: skip
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key), "; ".join(notes))
