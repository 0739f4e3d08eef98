"""§3, Figs 1-2: static geometry. Tr J surface for M = 3, optimal layouts for M = 3/4/5, tr CRLB maps.

No simulation: every number is the exact FIM of one fixed geometry (``tdoa.static_geometry``).
``--runs``, ``--steps`` and ``--executor`` are accepted (the shared study command line) and
ignored; ``--smoke`` uses coarser grids (4° surface, 100 x 100 maps, 4 optimiser starts);
``--seed`` seeds the random starts of the numeric check of the optimal layouts.

Writes ``OUT/static_geometry/``: ``results.parquet``, ``config.json``, ``manifest.json``
and ``static_geometry.rrd``.

``results.parquet`` is one long, tidy table:

========  =====  ===========================================================================
column    type   meaning
========  =====  ===========================================================================
panel     str    ``"trj_surface"`` | ``"optimal_geometry"`` | ``"crlb_map"``
layout    str    trj_surface: ``"M3"`` (J1 + J2), ``"M3_j1"`` (J1 only); optimal_geometry:
                 ``"M3"``, ``"M4"``, ``"M5"``; crlb_map: ``"cluster"`` (Table 1 start),
                 ``"uaa"`` (M = 4 UAA on R_l around the origin)
M         int    number of sensors
sensor    int    sensor index (optimal_geometry rows); -1 otherwise
x, y      float  trj_surface: A = theta2 - theta1 and B = theta3 - theta2 [deg], the full
                 square grid 0..360 (rows with A + B > 360 have value NaN);
                 optimal_geometry: sensor position [m]; crlb_map: emitter position [m]
value     float  trj_surface: Tr J [1/m^2]; optimal_geometry: tr CRLB of the layout [m^2]
                 (the same on every row of a layout); crlb_map: tr CRLB [m^2], +inf where
                 J is singular
========  =====  ===========================================================================

J is J1 + J2 with the paper's distance-dependent noise (``paper_scenario().noise``) except
on ``M3_j1``. ``config.json`` holds the grids, the noise, R_l, the M values and the
layouts; ``manifest.json`` the provenance and, under ``checks``, the surface maxima and the
numeric optimum found for each M next to the UAA's value.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from tdoa.equal_range import equal_range_eta
from tdoa.io import manifest, save_results
from tdoa.paper import TABLE1_EMITTER, TABLE1_R_L, TABLE1_UAV_START
from tdoa.scenario import paper_scenario
from tdoa.static_geometry import crlb_map, numeric_optimum, optimal_geometry, pixel_grid, trace_surface

from ._cli import build_parser, parse_args, record
from ._static_log import log_static_geometry, static_geometry_blueprint

STUDY = "static_geometry"
COLUMNS = ("panel", "layout", "M", "sensor", "x", "y", "value")
MS = (3, 4, 5)
UAA_MAP_M = 4
THETA0 = math.pi / 2  # sensor 0 due north of the emitter
SURFACE_RANGE = 2.0 * TABLE1_R_L  # beyond r0, so that J2 is active and J1 + J2 differs from J1
MAP_HALF_WIDTH = 15_000.0  # m, around the origin: covers the Table 1 start (~11 km out) and the emitter


@dataclasses.dataclass(frozen=True)
class Grids:
    """Resolution of one run."""

    surface_step_deg: float
    map_cells: int
    n_starts: int


FULL = Grids(surface_step_deg=1.0, map_cells=400, n_starts=16)
SMOKE = Grids(surface_step_deg=4.0, map_cells=100, n_starts=4)

DESCRIPTION = """# Static geometry (paper §3.1, Figures 1–2)

Exact FIM (J1 + J2, corrected eq 8–14), distance-dependent noise of eq (6):
σ0 = {sigma0:g} m up to r0 = {r0:g} m, β = {beta:.3g}; R_l = {r_l:g} m.

**Fig 1 — `trj_surface`.** Tr J for M = 3 sensors at the common range r = {r_surf:g} m over
A = θ2 − θ1 (x, right) and B = θ3 − θ2 (y, up), A + B ≤ 360° (grey outside), step {step:g}°.
The printed caption says B = θ3 − θ1, which gives two maxima (120°, 240°) and (240°, 120°);
with B = θ3 − θ2 the maximum is unique: found at (A, B) = ({a_max:g}°, {b_max:g}°),
Tr J = {t_max:.6g} 1/m² (closed form at a UAA, M η1 = {m_eta1:.6g}). Tab "J1 only": the same
without J2 (maximum {t_max_j1:.6g} at ({a_max_j1:g}°, {b_max_j1:g}°)). The paper plots η1 = 7
(arbitrary units): Tr J = M η1 − η2 |Σu|² is affine in |Σu|², so only the colour scale differs.

**Fig 2 — `optimal_geometry`.** Uniform angular arrays (eq 37) on R_l around the emitter
(red), north up. tr CRLB of each, against the closed-form optimum over all equal-range
layouts and a numeric optimum over the bearings ({n_starts} L-BFGS-B starts, seed {seed}):

| M | UAA tr CRLB [m²] | closed form [m²] | numeric optimum [m²] |
|---|---|---|---|
{geometry_rows}

**Heat maps — `crlb_map`.** log10 tr CRLB [m²] with the emitter anywhere on a
{cells}×{cells} grid over ±{half_km:g} km, for the paper's initial cluster (Table 1, 400 m
square ~11 km from the emitter) and for the M = 4 UAA on R_l around the origin, one colour
scale for both. The cluster is accurate only for emitters close to it (and poor at the
true emitter, red: {cluster_at_emitter:.4g} m², the nearest cell); the UAA gives {uaa_centre:.4g} m² at its
centre ({uaa_min:.4g} m² in the nearest cells, half a cell off). Grey: J singular.
"""


def _study_parser():
    parser = build_parser(f"python -m studies.{STUDY}", __doc__, runs=1, steps=1)
    for action in parser._actions:
        if action.dest in ("runs", "steps", "executor"):
            action.help = "ignored: this study has no Monte Carlo runs"
    return parser


def compute(grids: Grids, *, seed: int) -> dict:
    """Every array of the study (no I/O)."""
    noise = paper_scenario().noise
    surfaces = {
        "M3": trace_surface(noise, r=SURFACE_RANGE, step_deg=grids.surface_step_deg),
        "M3_j1": trace_surface(noise, r=SURFACE_RANGE, step_deg=grids.surface_step_deg, variance_term=False),
    }
    geometries = {M: optimal_geometry(M, TABLE1_R_L, noise, theta0=THETA0) for M in MS}
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(MS))]
    numeric = {
        M: numeric_optimum(M, TABLE1_R_L, noise, rng=rng, n_starts=grids.n_starts)
        for M, rng in zip(MS, rngs, strict=True)
    }
    axis = pixel_grid(0.0, MAP_HALF_WIDTH, grids.map_cells)
    maps = {
        "cluster": crlb_map(TABLE1_UAV_START, noise, x=axis, y=axis),
        "uaa": crlb_map(geometries[UAA_MAP_M].sensors, noise, x=axis, y=axis),
    }
    return {"noise": noise, "surfaces": surfaces, "geometries": geometries, "numeric": numeric, "maps": maps}


def results_frame(res: dict) -> pd.DataFrame:
    """The long, tidy table of the module docstring."""
    parts = []
    for name, s in res["surfaces"].items():
        a, b = np.meshgrid(s.A_deg, s.B_deg, indexing="ij")
        parts.append(_part("trj_surface", name, 3, -1, a.ravel(), b.ravel(), s.trace.ravel()))
    for M, g in res["geometries"].items():
        sensor = np.arange(M)
        parts.append(_part("optimal_geometry", f"M{M}", M, sensor, g.sensors[:, 0], g.sensors[:, 1], g.crlb_trace))
    for name, m in res["maps"].items():
        x, y = np.meshgrid(m.x, m.y, indexing="xy")
        parts.append(_part("crlb_map", name, m.sensors.shape[0], -1, x.ravel(), y.ravel(), m.crlb_trace.ravel()))
    return pd.concat(parts, ignore_index=True)[list(COLUMNS)]


def _part(panel: str, layout: str, M: int, sensor, x, y, value) -> pd.DataFrame:
    n = len(x)
    return pd.DataFrame(
        {
            "panel": np.full(n, panel, dtype=object),
            "layout": np.full(n, layout, dtype=object),
            "M": np.full(n, M, dtype=np.int64),
            "sensor": np.broadcast_to(np.asarray(sensor, dtype=np.int64), (n,)).copy(),
            "x": np.asarray(x, dtype=np.float64),
            "y": np.asarray(y, dtype=np.float64),
            "value": np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy(),
        }
    )


def study_config(res: dict, grids: Grids, *, smoke: bool) -> dict:
    """config.json: grids, noise, R_l, M values and layouts (plain JSON)."""
    noise = res["noise"]
    axis = res["maps"]["cluster"].x
    grid = {"center": 0.0, "half_width": MAP_HALF_WIDTH, "n": grids.map_cells, "spacing": float(axis[1] - axis[0])}
    return {
        "study": STUDY,
        "smoke": smoke,
        "noise": {
            "type": type(noise).__name__,
            **dataclasses.asdict(noise),
            "beta": noise.beta,
            "sigma0": noise.sigma0,
        },
        "R_l": TABLE1_R_L,
        "M_values": list(MS),
        "trj_surface": {
            "M": 3,
            "r": SURFACE_RANGE,
            "step_deg": grids.surface_step_deg,
            "A": "theta2 - theta1 [deg]",
            "B": "theta3 - theta2 [deg]",
            "domain": "A + B <= 360 (value NaN outside)",
            "grid": "A, B each 0..360 in steps of step_deg",
            "emitter": [0.0, 0.0],
            "layouts": {"M3": {"variance_term": True}, "M3_j1": {"variance_term": False}},
        },
        "optimal_geometry": {
            "layout": "uniform angular array (eq 37) around the emitter",
            "r": TABLE1_R_L,
            "theta0_rad": THETA0,
            "emitter": [0.0, 0.0],
            "variance_term": True,
            "numeric_check": {"method": "L-BFGS-B over the bearings", "n_starts": grids.n_starts},
        },
        "crlb_map": {
            "x": grid,
            "y": grid,
            "cells": "x, y are cell centres",
            "variance_term": True,
            "layouts": {
                "cluster": {"source": "tdoa.paper.TABLE1_UAV_START", "sensors": TABLE1_UAV_START.tolist()},
                "uaa": {"M": UAA_MAP_M, "r": TABLE1_R_L, "sensors": res["geometries"][UAA_MAP_M].sensors.tolist()},
            },
        },
        "ignored_options": ["runs", "steps", "executor"],
    }


def _checks(res: dict) -> dict:
    out = {
        f"trj_surface_{k}": {"argmax_deg": list(s.argmax_deg), "max": s.max_value} for k, s in res["surfaces"].items()
    }
    for M, g in res["geometries"].items():
        value, theta = res["numeric"][M]
        out[f"optimal_M{M}"] = {
            "uaa_crlb_trace": g.crlb_trace,
            "closed_form": g.bound,
            "numeric_optimum": value,
            "numeric_bearings_deg": np.degrees(theta).tolist(),
        }
    return out


def description(res: dict, grids: Grids, *, seed: int) -> str:
    """The markdown of the description panel (deterministic for given inputs)."""
    noise = res["noise"]
    s, s1 = res["surfaces"]["M3"], res["surfaces"]["M3_j1"]
    rows = []
    for M, g in res["geometries"].items():
        rows.append(f"| {M} | {g.crlb_trace:.10g} | {g.bound:.10g} | {res['numeric'][M][0]:.10g} |")
    cluster, uaa_map = res["maps"]["cluster"], res["maps"]["uaa"]
    i = int(np.argmin(np.abs(cluster.x - TABLE1_EMITTER[0])))
    k = int(np.argmin(np.abs(cluster.y - TABLE1_EMITTER[1])))
    return DESCRIPTION.format(
        sigma0=noise.sigma0,
        r0=noise.r0,
        beta=noise.beta,
        r_l=TABLE1_R_L,
        r_surf=SURFACE_RANGE,
        step=grids.surface_step_deg,
        a_max=s.argmax_deg[0],
        b_max=s.argmax_deg[1],
        t_max=s.max_value,
        m_eta1=3 * equal_range_eta(3, SURFACE_RANGE, noise.beta)[0],
        t_max_j1=s1.max_value,
        a_max_j1=s1.argmax_deg[0],
        b_max_j1=s1.argmax_deg[1],
        n_starts=grids.n_starts,
        seed=seed,
        geometry_rows="\n".join(rows),
        cells=grids.map_cells,
        half_km=MAP_HALF_WIDTH / 1e3,
        cluster_at_emitter=float(cluster.crlb_trace[k, i]),
        uaa_centre=res["geometries"][UAA_MAP_M].crlb_trace,
        uaa_min=float(np.min(uaa_map.crlb_trace)),
    )


def _log(rec, res: dict, text: str) -> None:
    uaa_centre = res["geometries"][UAA_MAP_M].emitter
    maps = {
        "cluster": (res["maps"]["cluster"], np.asarray(TABLE1_EMITTER), "emitter (Table 1)"),
        "uaa": (res["maps"]["uaa"], uaa_centre, "UAA centre"),
    }
    log_static_geometry(
        rec, surfaces=res["surfaces"], geometries=res["geometries"], maps=maps, r_l=TABLE1_R_L, description_md=text
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``python -m studies.static_geometry --help``)."""
    args = parse_args(_study_parser(), argv)
    grids = SMOKE if args.smoke else FULL
    t0 = time.perf_counter()
    res = compute(grids, seed=args.seed)
    df = results_frame(res)
    wall = time.perf_counter() - t0
    folder = Path(args.out) / STUDY
    config = study_config(res, grids, smoke=args.smoke)
    meta = manifest(seed=args.seed, wall_time_s=wall, study=STUDY, smoke=args.smoke, checks=_checks(res))
    save_results(folder, df, config, meta)

    text = description(res, grids, seed=args.seed)
    blueprint = static_geometry_blueprint(list(res["surfaces"]), res["geometries"], list(res["maps"]), r_l=TABLE1_R_L)
    rec_id = str(uuid.uuid5(uuid.NAMESPACE_URL, f"tdoa/{STUDY}?smoke={args.smoke}&seed={args.seed}"))
    record(STUDY, args, blueprint, lambda rec: _log(rec, res, text), rec_id=rec_id)
    print(f"{STUDY}: wrote {folder} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
