"""Rerun logging of the static-geometry study (§3, Figures 1-2): images, layouts, blueprint.

Everything is logged ``static=True`` (the study has no time axis). Entity paths
(``L`` = ``M3`` or ``M3_j1``; ``K`` = ``M3``, ``M4``, ``M5``; ``G`` = ``cluster`` or ``uaa``):

==================================  ============  =================================================
path                                archetype     content
==================================  ============  =================================================
``description``                     TextDocument  markdown: paper section, parameters, results
``trj_surface/L/image``             Image (RGB)   Tr J over (A, B), viridis, linear; x = A, y = B
                                                  (up), one pixel per grid point, grey: A + B > 360°
``trj_surface/L/argmax``            Points2D      the grid maximum (pixel coordinates)
``trj_surface/L/axes``              Points2D      corner labels (pixel coordinates)
``optimal_geometry/K/sensors``      Points2D      UAA sensors [m], display (x, -y): north up
``optimal_geometry/K/emitter``      Points2D      emitter [m] (tr CRLB in the view's name)
``optimal_geometry/K/bearings``     LineStrips2D  sensor -> emitter lines
``optimal_geometry/K/range``        LineStrips2D  the circle r = R_l
``crlb_map/G/image``                Image (RGB)   log10 tr CRLB [m^2] over the emitter grid, viridis,
                                                  one colour scale for both maps; north up
``crlb_map/G/sensors``, ``emitter`` Points2D      the layout and the reference emitter (pixels)
``crlb_map/G/axes``                 Points2D      corner labels [km] (pixel coordinates)
==================================  ============  =================================================

Images have no NaN (``rerun rrd compare`` does not equate NaN with NaN): non-finite
values are drawn grey.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from tdoa.rerun_log import UAV_COLORS
from tdoa.static_geometry import CrlbMap, OptimalGeometry, TraceSurface

__all__ = ["colorize", "log_static_geometry", "static_geometry_blueprint"]

#: Viridis at 9 evenly spaced stops (RGB), interpolated linearly.
VIRIDIS = np.array(
    [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ],
    dtype=float,
)
INVALID_COLOR = (110, 110, 110)
EMITTER_COLOR = (214, 39, 40)  # the paper's red triangle
LINE_COLOR = (180, 180, 180)
LABEL_COLOR = (40, 40, 40)  # dark: readable on the viewer's light label boxes


def colorize(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Map ``values`` (h, w) linearly from [lo, hi] onto viridis; RGB uint8 (h, w, 3), grey where non-finite."""
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    t = np.clip((np.where(ok, v, lo) - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)
    pos = t * (len(VIRIDIS) - 1)
    k = np.minimum(pos.astype(int), len(VIRIDIS) - 2)
    f = (pos - k)[..., None]
    rgb = VIRIDIS[k] * (1.0 - f) + VIRIDIS[k + 1] * f
    rgb[~ok] = INVALID_COLOR
    return np.rint(rgb).astype(np.uint8)


def _label_points(rec, path: str, uv, labels, *, color=LABEL_COLOR, radius: float = 2.0) -> None:
    rec.log(
        path,
        rr.Points2D(np.asarray(uv, dtype=float), labels=labels, colors=color, radii=rr.Radius.ui_points(radius)),
        static=True,
    )


def _log_surface(rec, name: str, surface: TraceSurface) -> tuple[float, float]:
    """Tr J image: column = A, row = B descending (B up). Returns the colour range."""
    n = surface.A_deg.size
    step = surface.A_deg[1] - surface.A_deg[0]
    lo, hi = float(np.nanmin(surface.trace)), float(np.nanmax(surface.trace))
    img = colorize(surface.trace.T, lo, hi)[::-1]
    base = f"trj_surface/{name}"
    rec.log(f"{base}/image", rr.Image(np.ascontiguousarray(img), color_model="RGB"), static=True)
    a, b = surface.argmax_deg
    uv = [[a / step + 0.5, (n - 1 - b / step) + 0.5]]
    _label_points(rec, f"{base}/argmax", uv, [f"max Tr J at A = {a:g}°, B = {b:g}°"], color=(255, 0, 0), radius=5.0)
    corners = [[0.0, float(n)], [float(n), float(n)], [0.0, 0.0]]
    _label_points(rec, f"{base}/axes", corners, ["A = 0°, B = 0°", "A = 360°", "B = 360°"])
    return lo, hi


def _display(xy: np.ndarray) -> np.ndarray:
    """Metres to the 2-D view's frame, whose y axis points down: (x, -y), so north is up."""
    out = np.array(xy, dtype=float)
    out[..., 1] *= -1.0
    return out


def _log_geometry(rec, geo: OptimalGeometry, r_l: float) -> None:
    base = f"optimal_geometry/M{geo.M}"
    s = _display(geo.sensors)
    e = _display(geo.emitter)
    colors = [UAV_COLORS[i % len(UAV_COLORS)] for i in range(geo.M)]
    labels = [f"U{i}" for i in range(geo.M)]
    rec.log(
        f"{base}/sensors", rr.Points2D(s, colors=colors, labels=labels, radii=rr.Radius.ui_points(6.0)), static=True
    )
    # tr CRLB is in the view's name and the description: a label here would cover the bearing lines.
    rec.log(f"{base}/emitter", rr.Points2D([e], colors=EMITTER_COLOR, radii=rr.Radius.ui_points(6.0)), static=True)
    strips = [np.stack([s[i], e]) for i in range(geo.M)]
    rec.log(
        f"{base}/bearings",
        rr.LineStrips2D(strips, colors=colors, radii=rr.Radius.ui_points(1.0)),
        static=True,
    )
    phi = np.linspace(0.0, 2.0 * np.pi, 181)
    circle = e + r_l * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    rec.log(f"{base}/range", rr.LineStrips2D([circle], colors=LINE_COLOR, radii=rr.Radius.ui_points(0.75)), static=True)


def _pixels(m: CrlbMap, xy: np.ndarray) -> np.ndarray:
    """Metres to pixel coordinates of the map image (row 0 = largest y)."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    dx = m.x[1] - m.x[0]
    dy = m.y[1] - m.y[0]
    u = (xy[:, 0] - (m.x[0] - 0.5 * dx)) / dx
    v = ((m.y[-1] + 0.5 * dy) - xy[:, 1]) / dy
    return np.stack([u, v], axis=-1)


def _log_map(rec, name: str, m: CrlbMap, emitter: np.ndarray, emitter_label: str, lo: float, hi: float) -> None:
    base = f"crlb_map/{name}"
    with np.errstate(divide="ignore"):
        img = colorize(np.log10(m.crlb_trace), lo, hi)[::-1]
    rec.log(f"{base}/image", rr.Image(np.ascontiguousarray(img), color_model="RGB"), static=True)
    M = m.sensors.shape[0]
    colors = [UAV_COLORS[i % len(UAV_COLORS)] for i in range(M)]
    # The Table 1 UAVs are 400 m apart on a 30 km map: labels would pile up; colours as in Fig 2.
    sensors = rr.Points2D(_pixels(m, m.sensors), colors=colors, radii=rr.Radius.ui_points(4.0))
    rec.log(f"{base}/sensors", sensors, static=True)
    rec.log(
        f"{base}/emitter",
        rr.Points2D(_pixels(m, emitter), colors=EMITTER_COLOR, labels=emitter_label, radii=rr.Radius.ui_points(5.0)),
        static=True,
    )
    dx = m.x[1] - m.x[0]
    dy = m.y[1] - m.y[0]
    x0, x1 = m.x[0] - 0.5 * dx, m.x[-1] + 0.5 * dx
    y0, y1 = m.y[0] - 0.5 * dy, m.y[-1] + 0.5 * dy
    corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    labels = [f"({x / 1e3:g}, {y / 1e3:g}) km" for x, y in corners]
    _label_points(rec, f"{base}/axes", _pixels(m, corners), labels)


def log_static_geometry(
    rec: rr.RecordingStream,
    *,
    surfaces: dict[str, TraceSurface],
    geometries: dict[int, OptimalGeometry],
    maps: dict[str, tuple[CrlbMap, np.ndarray, str]],
    r_l: float,
    description_md: str,
) -> dict[str, tuple[float, float]]:
    """Log the whole study to ``rec`` (entity paths in the module docstring).

    ``maps`` holds, per layout name, the map, the reference emitter position [m] and its label.
    Returns the colour range of every image (Tr J [1/m^2] linear; log10 tr CRLB [m^2]).
    """
    ranges = {}
    for name, surface in surfaces.items():
        ranges[f"trj_surface/{name}"] = _log_surface(rec, name, surface)
    for geo in geometries.values():
        _log_geometry(rec, geo, r_l)
    with np.errstate(divide="ignore"):
        logs = [np.log10(m.crlb_trace) for m, _, _ in maps.values()]
    finite = np.concatenate([v[np.isfinite(v)] for v in logs])
    lo, hi = float(np.floor(finite.min())), float(np.ceil(finite.max()))
    for name, (m, emitter, label) in maps.items():
        _log_map(rec, name, m, emitter, label, lo, hi)
        ranges[f"crlb_map/{name}"] = (lo, hi)
    text = description_md + _ranges_md(ranges)
    rec.log("description", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    return ranges


def _ranges_md(ranges: dict[str, tuple[float, float]]) -> str:
    rows = ["", "", "## Colour scales (viridis: dark purple = low, yellow = high; grey = undefined)", ""]
    rows += ["| image | low | high |", "|---|---|---|"]
    for path, (lo, hi) in ranges.items():
        unit = "Tr J [1/m²]" if path.startswith("trj_surface") else "log10 tr CRLB [m²]"
        rows.append(f"| `{path}` ({unit}) | {lo:.6g} | {hi:.6g} |")
    return "\n".join(rows) + "\n"


def static_geometry_blueprint(
    surfaces: list[str], geometries: dict[int, OptimalGeometry], maps: list[str], *, r_l: float
) -> rrb.Blueprint:
    """Default layout: Fig 2 layouts and the Fig 1 surfaces on top; the CRLB maps and the description below.

    Each Fig 2 view is named with its tr CRLB [m^2] and framed on its R_l circle (``r_l`` [m])
    around the emitter, with a 30% border for the labels.
    """
    map_names = {"cluster": "log10 tr CRLB: Table 1 cluster", "uaa": "log10 tr CRLB: UAA M = 4 at R_l"}
    surface_names = {"M3": "Fig 1: Tr J, M = 3 (J1 + J2)", "M3_j1": "Fig 1: Tr J, M = 3 (J1 only)"}
    geometry = []
    for M, geo in geometries.items():
        x, y = _display(geo.emitter)
        frame = rrb.VisualBounds2D(x_range=(x - 1.3 * r_l, x + 1.3 * r_l), y_range=(y - 1.3 * r_l, y + 1.3 * r_l))
        name = f"Fig 2: M = {M}, tr CRLB {geo.crlb_trace:.4g} m²"
        geometry.append(rrb.Spatial2DView(origin=f"optimal_geometry/M{M}", name=name, visual_bounds=frame))
    top = rrb.Horizontal(
        *geometry,
        rrb.Tabs(*[rrb.Spatial2DView(origin=f"trj_surface/{s}", name=surface_names.get(s, s)) for s in surfaces]),
        column_shares=[1] * len(geometry) + [1.5],
    )
    bottom = rrb.Horizontal(
        *[rrb.Spatial2DView(origin=f"crlb_map/{g}", name=map_names.get(g, g)) for g in maps],
        rrb.TextDocumentView(origin="description", name="description"),
    )
    return rrb.Blueprint(
        rrb.Vertical(top, bottom),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
    )
