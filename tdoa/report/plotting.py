"""Matplotlib plumbing for the report: Agg canvases (no pyplot, no global backend), PNG output, styling.

Figures are built on :class:`matplotlib.figure.Figure` with an explicit
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, so the report never touches
pyplot's global state or the user's backend setting.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = [
    "FigureItem",
    "blank_figure",
    "new_figure",
    "save_png",
    "policy_color",
    "uav_color",
    "missing",
    "km",
    "guarded",
    "legend_right",
    "legend_below",
]

DPI = 100
#: One colour per policy of the studies, the same in every figure; ``suite`` (this suite's default method) red.
#: distance_rule's recording takes tdoa.rerun_log.POLICY_COLORS in frame order, which these follow.
_POLICY_COLORS = {
    "planned": "#1f77b4",
    "straight": "#ff7f0e",
    "planned_j1": "#2ca02c",
    "suite": "#d62728",
    "horizon": "#9467bd",
    "no_fan": "#8c564b",
}
_EXTRA = ("#e377c2", "#7f7f7f", "#bcbd22", "#17becf")  # other policies: none of the above
_UAV_COLORS = ("#e6194b", "#3cb44b", "#0082c8", "#f58231", "#911eb4", "#46f0f0", "#f032e6", "#808000")


@dataclass(frozen=True)
class FigureItem:
    """One figure of the report.

    ``status`` is ``"ok"`` (``file`` is ``figures/<key>.png`` under the output folder),
    ``"not run"`` (its study has no results) or ``"not available"`` (the study ran but lacks
    what the figure needs, e.g. UAV positions); ``note`` says why, or adds measured numbers.
    """

    key: str
    title: str
    caption: str
    study: str
    status: str
    file: str | None = None
    note: str = ""


def new_figure(nrows: int = 1, ncols: int = 1, *, width: float = 4.2, height: float = 3.4, **kw):
    """A figure with an Agg canvas and its axes array (always 2-D), sized per panel [inch]."""
    fig = Figure(figsize=(width * ncols, height * nrows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def blank_figure(width: float, height: float) -> Figure:
    """A figure with an Agg canvas and no axes (for mixed 2-D/3-D layouts)."""
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, out_dir: Path, key: str) -> str:
    """Write ``out_dir/figures/<key>.png``; returns the path relative to ``out_dir``."""
    rel = f"figures/{key}.png"
    path = Path(out_dir) / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", metadata={"Software": None})
    return rel


def legend_right(ax, *, fontsize: float = 6.5) -> None:
    """The axes' legend outside them, on the right (constrained layout makes room): it never covers data."""
    ax.legend(fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, frameon=False)


def legend_below(fig: Figure, axes, *, fontsize: float = 7.0, ncols: int = 6) -> None:
    """One legend for the whole figure, below the panels, with every distinct label of ``axes`` once."""
    handles: dict[str, object] = {}
    for ax in np.ravel(axes):
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                   ncols=min(ncols, len(handles)), fontsize=fontsize, frameon=False)  # fmt: skip


def policy_color(policy: str, order: int = 0) -> str:
    """The policy's fixed colour; a policy without one gets the ``order``-th of the spare colours."""
    return _POLICY_COLORS.get(policy, _EXTRA[order % len(_EXTRA)])


def uav_color(i: int) -> str:
    return _UAV_COLORS[i % len(_UAV_COLORS)]


def missing(key: str, title: str, caption: str, study: str, reason: str, *, status: str = "not run") -> FigureItem:
    """The placeholder entry of a figure that could not be drawn."""
    return FigureItem(key, title, caption, study, status, None, reason)


def km(values) -> np.ndarray:
    return np.asarray(values, dtype=float) / 1000.0


def guarded(builder):
    """Turn an exception inside a figure builder into a "not available" entry naming the error."""

    @functools.wraps(builder)
    def wrapper(sd, out, *, key: str, title: str, caption: str, **kw) -> FigureItem:
        try:
            return builder(sd, out, key=key, title=title, caption=caption, **kw)
        except Exception as exc:  # one broken figure must not cost the whole report
            why = f"figure failed: {type(exc).__name__}: {exc}"
            return missing(key, title, caption, sd.name, why, status="not available")

    return wrapper
