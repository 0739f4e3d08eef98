"""Filter consistency figure of a closed-loop Monte Carlo study: median NEES and NIS per step with their band.

For a consistent filter the position NEES and the fix's NIS are chi-square with 2 dof; the band
drawn is the 95% interval of the *median over the runs* of such values
(:func:`tdoa.consistency.median_band`), and the dotted lines the 95% interval of one value.
A curve above the band means the filter's covariance is too small for its error.
"""

from __future__ import annotations

from pathlib import Path

from ..consistency import chi2_band, median_per_step
from .data import StudyData
from .plotting import FigureItem, guarded, missing, new_figure, policy_color, save_png

__all__ = ["consistency_figure"]


@guarded
def consistency_figure(sd: StudyData, out: Path, *, key: str, title: str, caption: str, policies=None) -> FigureItem:
    """Median over runs of the NEES (left) and the NIS (right) per step, log scale, per policy, with the band."""
    if not sd.ok:
        return missing(key, title, caption, sd.name, sd.reason or "not run")
    df = sd.df
    if not {"nees", "nis"} <= set(df.columns):
        return missing(key, title, caption, sd.name, "the results have no nees/nis columns", status="not available")
    present = list(dict.fromkeys(df["policy"].tolist()))
    pols = [p for p in policies if p in present] if policies else present
    fig, axes = new_figure(1, 2, width=4.4, height=3.3)
    lo1, hi1 = chi2_band(2)
    for ax, col in zip(axes[0], ("nees", "nis"), strict=True):
        for j, pol in enumerate(pols):
            m = median_per_step(df[df["policy"] == pol], col, by=())
            m = m[m["n"] > 0]
            c = policy_color(pol, j)
            ax.semilogy(m["t"], m["median"].where(m["median"] > 0), "-", color=c, lw=1.2, label=f"{pol} median")
            if j == 0:
                ax.fill_between(m["t"], m["lo"], m["hi"], color="0.6", alpha=0.35, lw=0, label="95% band of the median")
        for v in (lo1, hi1):
            ax.axhline(v, color="0.4", ls=":", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"median {col.upper()} over runs (χ²₂ if consistent)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, loc="upper right")
    return FigureItem(key, title, caption, sd.name, "ok", save_png(fig, out, key))
