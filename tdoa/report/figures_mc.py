"""Figures of the closed-loop Monte Carlo studies (paper Figs 4–7 and the J1-only ablation).

Each builder takes a loaded :class:`~tdoa.report.data.StudyData` and the output folder and
returns :class:`~tdoa.report.plotting.FigureItem` entries; a study that did not run gives
"not run" entries, a frame without UAV positions gives "not available" path figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..metrics import (
    bearings_deg,
    orbit_onsets,
    representative_run,
    rmse_per_step,
    spread_index,
    track_bound_per_step,
    uav_positions,
)
from .data import StudyData
from .limits import formation_step, policy_scenario, uaa_limit
from .plotting import (
    FigureItem,
    guarded,
    km,
    legend_below,
    legend_right,
    missing,
    new_figure,
    policy_color,
    save_png,
    uav_color,
)

__all__ = ["paths_figure", "bearings_figure", "bounds_figure", "rmse_figure", "ranges_figure", "ablation_figure"]

_NO_UAV = "the results have no per-UAV columns (x_uav{i}, y_uav{i})"


def _policies(df: pd.DataFrame, wanted: tuple[str, ...] | None = None) -> list[str]:
    present = list(dict.fromkeys(df["policy"].tolist()))
    return [p for p in wanted if p in present] if wanted else present


def _run(df: pd.DataFrame, policy: str) -> pd.DataFrame:
    sub = df[df["policy"] == policy]
    return sub[sub["run"] == representative_run(sub)].sort_values("step")


def _median_per_step(df: pd.DataFrame, col: str) -> pd.DataFrame:
    v = df[["step", "t"]].copy()
    v["v"] = df[col].replace([np.inf, -np.inf], np.nan).to_numpy(dtype=float)
    return v.groupby("step", sort=True).agg(t=("t", "first"), v=("v", "median")).reset_index()


def _panels(df: pd.DataFrame, policies, by_M: bool) -> list[tuple[str, pd.DataFrame]]:
    """``(label, representative run)`` per policy, or per M of the first policy."""
    pols = _policies(df, policies)
    if by_M:
        sub = df[df["policy"] == pols[0]] if pols else df.iloc[:0]
        out = []
        for M, g in sub.groupby("M", sort=True):
            run = g[g["run"] == representative_run(g)].sort_values("step")
            out.append((f"M = {int(M)}, {pols[0]}", run))
        return out
    return [(pol, _run(df, pol)) for pol in pols]


@guarded
def paths_figure(
    sd: StudyData,
    out: Path,
    *,
    key: str,
    title: str,
    caption: str,
    policies=None,
    by_M: bool = False,
    zoom: float = 3500.0,
) -> FigureItem:
    """UAV paths of the representative run per policy (or per M): full view (top), zoom on the emitter (bottom)."""
    if not sd.ok:
        return missing(key, title, caption, sd.name, sd.reason or "not run")
    panels = _panels(sd.df, policies, by_M)
    if not panels or uav_positions(panels[0][1]).shape[1] == 0:
        return missing(key, title, caption, sd.name, _NO_UAV, status="not available")
    R_l = float(sd.scenario_value("planner", "R_l", default=1000.0))
    fig, axes = new_figure(2, len(panels), width=4.0, height=3.8)
    for j, (label, run) in enumerate(panels):
        uav = uav_positions(run)
        truth = run[["x_true", "y_true"]].to_numpy(dtype=float)
        ekf = run[["x_hat", "y_hat"]].to_numpy(dtype=float)
        moving = np.ptp(truth, axis=0).max() > 1.0
        phi = np.linspace(0, 2 * np.pi, 200)
        for row, ax in enumerate(axes[:, j]):
            for i in range(uav.shape[1]):
                ax.plot(*km(uav[:, i]).T, "-", color=uav_color(i), lw=1.2, label=f"UAV{i + 1}")
                ax.plot(*km(uav[0, i]), "s", color=uav_color(i), ms=4)
                ax.plot(*km(uav[-1, i]), "o", color=uav_color(i), ms=4)
            ax.plot(*km(ekf).T, "o", mfc="none", mec="tab:blue", ms=2.5, mew=0.6, label="EKF estimate")
            if moving:
                ax.plot(*km(truth).T, "-", color="red", lw=1.0, label="true emitter path")
            ax.plot(*km(truth[-1]), "^", color="red", ms=7, label="true emitter")
            ring = truth[-1] + R_l * np.stack([np.cos(phi), np.sin(phi)], -1)
            ax.plot(*km(ring).T, ":", color="grey", lw=0.8)
            if row == 1:
                centre, half = truth[-1], zoom
            else:
                pts = np.vstack([uav.reshape(-1, 2), truth])
                lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
                centre, half = (lo + hi) / 2, 0.54 * max(hi - lo)
            ax.set_xlim(km(centre[0] - half), km(centre[0] + half))
            ax.set_ylim(km(centre[1] - half), km(centre[1] + half))
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel("x [km]")
            ax.set_ylabel("y [km]")
            ax.set_title(f"{label} (run {int(run['run'].iloc[0])})" + (", zoom" if row else ""), fontsize=9)
    legend_below(fig, axes)
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key))


@guarded
def bearings_figure(
    sd: StudyData, out: Path, *, key: str, title: str, caption: str, policies=None, by_M: bool = False
) -> FigureItem:
    """θ_i(t) of the representative run per policy (or per M), and the median spread index S_1 over runs."""
    if not sd.ok:
        return missing(key, title, caption, sd.name, sd.reason or "not run")
    df = sd.df
    panels = _panels(df, policies, by_M)
    if not panels or uav_positions(panels[0][1]).shape[1] == 0:
        return missing(key, title, caption, sd.name, _NO_UAV, status="not available")
    fig, axes = new_figure(1, len(panels) + 1, width=3.8, height=3.2)
    for j, (label, run) in enumerate(panels):
        theta = bearings_deg(run)
        ax = axes[0, j]
        for i in range(theta.shape[1]):
            ax.plot(run["t"], theta[:, i], color=uav_color(i), lw=1.2, label=f"θ{i + 1}")
        ax.set_title(f"{label} (run {int(run['run'].iloc[0])})", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("bearing θ_i [deg]")
    ax = axes[0, -1]
    groups = ("policy", "M") if by_M else ("policy",)
    for j, (gk, sub) in enumerate(df[df["policy"].isin(_policies(df, policies))].groupby(list(groups), sort=False)):
        gk = gk if isinstance(gk, tuple) else (gk,)
        s = [pd.Series(spread_index(r), index=r.sort_values("step")["t"].to_numpy()) for _, r in sub.groupby("run")]
        med = pd.concat(s, axis=1).median(axis=1)
        label = f"M = {int(gk[1])}" if by_M else gk[0]
        color = uav_color(j) if by_M else policy_color(gk[0], j)
        ax.plot(med.index, med.to_numpy(), color=color, label=label)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("median over runs of S₁ = |Σ exp(jθ_i)|/M")
    ax.set_title("angular spread (0 = balanced)", fontsize=9)
    legend_right(ax)
    legend_below(fig, axes[0, :-1])
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key))


@guarded
def bounds_figure(
    sd: StudyData, out: Path, *, key: str, title: str, caption: str, policies=None, limits: bool = False
) -> FigureItem:
    """Median over runs of tr CRLB (J1 + J2 solid, J1 only dashed) and of the FIM eigenvalues.

    ``limits``: also draw the UAA-on-R_l bound (horizontal) and the formation-time step k_f (vertical, at
    t = (k_f − 1) T) of the ``suite`` policy's scenario (:mod:`tdoa.report.limits`).
    """
    if not sd.ok:
        return missing(key, title, caption, sd.name, sd.reason or "not run")
    df = sd.df
    fig, axes = new_figure(1, 2, width=4.4, height=3.3)
    for j, pol in enumerate(_policies(df, policies)):
        sub = df[df["policy"] == pol]
        c = policy_color(pol, j)
        for col, ls, lab in (("crlb_trace", "-", "J1+J2"), ("crlb_trace_j1", "--", "J1 only")):
            if col in sub.columns:
                m = _median_per_step(sub, col)
                axes[0, 0].semilogy(m["t"], m["v"].where(m["v"] > 0), ls, color=c, label=f"{pol}, {lab}")
        for col, ls in (("fim_eig_min", "-"), ("fim_eig_max", "--")):
            if col in sub.columns:
                m = _median_per_step(sub, col)
                axes[0, 1].semilogy(m["t"], m["v"].where(m["v"] > 0), ls, color=c, label=f"{pol}, {col[8:]}")
    if limits:
        bound, k_f = uaa_limit(sd), formation_step(sd)
        t_f = (k_f - 1) * policy_scenario(sd).planner.T
        axes[0, 0].axhline(bound, color="k", ls=":", lw=1.0, label=f"UAA on R_l: {bound:.4g} m²")
        axes[0, 0].axvline(t_f, color="k", ls="-.", lw=1.0, label=f"formation bound k_f = {k_f} (t = {t_f:g} s)")
    axes[0, 0].set_ylabel("median tr CRLB at the truth [m²]")
    axes[0, 1].set_ylabel("median eigenvalue of J [1/m²]")
    for ax in axes[0]:
        ax.set_xlabel("t [s]")
        legend_right(ax)
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key))


#: Line style per policy in the per-M RMSE figure (colour tells the swarm sizes apart).
_BY_M_STYLE = {"planned": "-", "straight": ":"}


@guarded
def rmse_figure(
    sd: StudyData,
    out: Path,
    *,
    key: str,
    title: str,
    caption: str,
    policies=None,
    by_M: bool = False,
    track_bound: bool = False,
) -> FigureItem:
    """RMSE per step (log scale) per policy, or per M (solid: planned, dotted: straight, dashed: other policies).

    ``track_bound``: also draw, dotted in the policy's colour, ``sqrt(mean over runs of tr B_k)`` of the frame's
    ``crlb_trace_track`` (:mod:`tdoa.track_bound`), the RMSE an estimator at the track bound would have.
    """
    if not sd.ok:
        return missing(key, title, caption, sd.name, sd.reason or "not run")
    df = sd.df
    df = df[df["policy"].isin(_policies(df, policies))]
    fig, axes = new_figure(1, 1, width=6.0, height=3.6)
    ax = axes[0, 0]
    by = ("policy", "M") if by_M else ("policy",)
    rm = rmse_per_step(df, by)
    Ms = sorted(df["M"].unique()) if by_M else []
    for j, (grp_key, g) in enumerate(rm.groupby(list(by), sort=False)):
        grp_key = grp_key if isinstance(grp_key, tuple) else (grp_key,)
        pol = grp_key[0]
        if by_M:
            M = grp_key[1]
            color = uav_color(Ms.index(M))
            ls, label = _BY_M_STYLE.get(pol, "--"), f"M = {M}" + ("" if pol == "planned" else f" ({pol})")
        else:
            color, ls, label = policy_color(pol, j), "-", pol
        ax.semilogy(g["t"], g["rmse"], ls, color=color, lw=1.3, label=f"{label} ({int(g['n'].max())} runs)")
        if track_bound and not by_M and "crlb_trace_track" in df.columns:
            b = track_bound_per_step(df[df["policy"] == pol], by=())
            b = b[np.isfinite(b["bound"])]
            ax.semilogy(b["t"], b["bound"], ":", color=color, lw=1.3, label=f"{label}: √ mean tr B_k")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("RMSE [m]")
    ax.grid(True, which="both", alpha=0.3)
    legend_right(ax, fontsize=7)
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key))


@guarded
def ranges_figure(sd: StudyData, out: Path, *, key: str, title: str, caption: str, policy="planned") -> FigureItem:
    """Range ρ_i(t) of each UAV to the true emitter (representative run), R_l band and orbit onsets."""
    if not sd.ok:
        return missing(key, title, caption, sd.name, sd.reason or "not run")
    df = sd.df[sd.df["policy"] == policy]
    if df.empty or uav_positions(_run(df, policy)).shape[1] == 0:
        return missing(key, title, caption, sd.name, _NO_UAV, status="not available")
    R_l = float(sd.scenario_value("planner", "R_l", default=1000.0))
    run = _run(df, policy)
    uav = uav_positions(run)
    truth = run[["x_true", "y_true"]].to_numpy(dtype=float)
    rho = np.hypot(*(uav - truth[:, None, :]).transpose(2, 0, 1))
    onset = orbit_onsets(run, R_l)
    fig, axes = new_figure(1, 1, width=6.0, height=3.4)
    ax = axes[0, 0]
    ax.axhspan(0.9 * R_l / 1e3, 1.1 * R_l / 1e3, color="grey", alpha=0.2, label="[0.9, 1.1] R_l")
    for i in range(rho.shape[1]):
        ax.semilogy(run["t"], km(rho[:, i]), color=uav_color(i), label=f"UAV{i + 1}")
        t0 = onset.loc[onset["uav"] == i, "onset_t"]
        if len(t0) and np.isfinite(t0.iloc[0]):
            ax.axvline(t0.iloc[0], color=uav_color(i), ls=":", lw=1)
    ax.axvline(63.0, color="k", ls="--", lw=0.8, label="paper: t = 63 s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("range to the true emitter [km]")
    ax.set_title(f"{policy}, run {int(run['run'].iloc[0])} (dotted: detected orbit onset)", fontsize=9)
    legend_right(ax, fontsize=7)
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key))


@guarded
def ablation_figure(sd: StudyData, out: Path, *, key: str, title: str, caption: str) -> FigureItem:
    """J1 + J2 objective (planned) vs J1 only (planned_j1): RMSE per step and median tr CRLB."""
    if not sd.ok:
        return missing(key, title, caption, sd.name, sd.reason or "not run")
    df = sd.df
    pols = _policies(df, ("planned", "planned_j1", "straight"))
    if "planned_j1" not in pols or "planned" not in pols:
        return missing(key, title, caption, sd.name, "no planned_j1 policy in the results", status="not available")
    fig, axes = new_figure(1, 2, width=4.4, height=3.4)
    rm = rmse_per_step(df[df["policy"].isin(pols)])
    for j, pol in enumerate(pols):
        c = policy_color(pol, j)
        alpha = 0.45 if pol == "straight" else 1.0
        g = rm[rm["policy"] == pol]
        axes[0, 0].semilogy(g["t"], g["rmse"], color=c, alpha=alpha, label=pol)
        sub = df[df["policy"] == pol]
        for col, ls, lab in (("crlb_trace", "-", "J1+J2"), ("crlb_trace_j1", "--", "J1 only")):
            m = _median_per_step(sub, col)
            axes[0, 1].semilogy(m["t"], m["v"].where(m["v"] > 0), ls, color=c, alpha=alpha, label=f"{pol}: {lab}")
    axes[0, 0].set_ylabel("RMSE [m]")
    axes[0, 1].set_ylabel("median tr CRLB at the truth [m²]")
    for ax in axes[0]:
        ax.set_xlabel("t [s]")
        legend_right(ax)
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key))
