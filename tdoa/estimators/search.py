r"""Global search of the full likelihood: starting points for the ML refinement.

In the far field the TDOA mean carries almost no range information (J1's range eigenvalue falls
as ``aperture^2 / r^4``); the range is carried by the noise level, ``sigma(r) = sqrt(beta) r``
(J2). The likelihood ``l(x)`` of :mod:`tdoa.estimators.likelihood` is then a long valley along
the bearing, whose minimum in range a local method started at a collapsed fix (the closed form
or the SDP, which use the mean alone and sit near the sensors) does not reach. So the ML starts
from a search: ``l`` on a polar grid around the sensors' centroid, :data:`N_ANGLES` bearings over
the full circle times :data:`N_RANGES` ranges log-spaced from a quarter of the aperture to
``max_range`` (default R_h = 30 km, the largest range of the paper's scenarios), and the grid's
local minima (8-neighbourhood, periodic in bearing), at most :data:`N_GRID_STARTS`, lowest first.

The ML adds the closed-form fix (which covers an emitter inside the swarm, where the grid does
not reach) and a caller's ``x0``, refines the starts in order of ``l``, and skips a start whose
``l`` exceeds the best refined value by more than :data:`SKIP_MARGIN` nats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..noise import NoiseModel
from .likelihood import likelihood_terms_grid

__all__ = [
    "N_ANGLES",
    "N_GRID_STARTS",
    "N_RANGES",
    "SKIP_MARGIN",
    "Grid",
    "grid_starts",
    "likelihood_grid",
]

#: Bearings of the polar grid (spacing 5.6 degrees).
N_ANGLES = 64
#: Ranges of the polar grid, log-spaced.
N_RANGES = 24
#: Grid local minima refined at most.
N_GRID_STARTS = 3
#: A start whose ``l`` is more than this above the best refined ``l`` is not refined [nats].
SKIP_MARGIN = 20.0

_THETA = np.linspace(0.0, 2.0 * math.pi, N_ANGLES, endpoint=False)
_COS, _SIN = np.cos(_THETA), np.sin(_THETA)


@dataclass(frozen=True, eq=False)
class Grid:
    """``l`` on the polar grid: points ``x, y`` [m], values ``f`` and residuals ``q = e^T Sigma^-1 e``,
    each ``(N_RANGES, N_ANGLES)``; ``minima`` the local minima ``(l, x, y)``, lowest first."""

    x: np.ndarray
    y: np.ndarray
    f: np.ndarray
    q: np.ndarray
    minima: list[tuple[float, float, float]]


def likelihood_grid(z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, max_range: float) -> Grid:
    """``l`` on the polar grid (module docstring) and its local minima, at most :data:`N_GRID_STARTS`.

    Parameters
    ----------
    z : ndarray (M-1,)
        Range differences [m].
    sensors : ndarray (M, 2)
        Sensor positions [m].
    noise : NoiseModel
    ref : int
        Reference sensor of ``z``.
    max_range : float
        Outer range of the grid from the sensors' centroid [m].
    """
    cx, cy = sensors.mean(axis=0).tolist()
    aperture = float(np.ptp(sensors, axis=0).max())
    lo = min(0.25 * aperture, 0.1 * max_range)
    rad = np.geomspace(lo, max_range, N_RANGES)[:, None]
    x, y = cx + rad * _COS, cy + rad * _SIN  # (N_RANGES, N_ANGLES)
    f, q = likelihood_terms_grid(z, sensors, noise, ref, x, y)
    idx = _local_minima(f)[:N_GRID_STARTS]
    fl, xl, yl = f.ravel(), x.ravel(), y.ravel()
    minima = [(float(fl[i]), float(xl[i]), float(yl[i])) for i in idx.tolist()]
    return Grid(x, y, f, q, minima)


def _local_minima(values: np.ndarray) -> np.ndarray:
    """Flat indices of the finite local minima (8-neighbourhood, periodic in bearing) of ``values``
    ``(N_RANGES, N_ANGLES)`` on the polar grid, lowest first."""
    nr, na = values.shape
    pad = np.full((nr + 2, na + 2), math.inf)
    pad[1:-1, 1:-1] = values
    pad[1:-1, 0], pad[1:-1, -1] = values[:, -1], values[:, 0]  # periodic in bearing
    is_min = np.isfinite(values)
    for di in (0, 1, 2):
        for dj in (0, 1, 2):
            if di != 1 or dj != 1:
                is_min &= values <= pad[di : di + nr, dj : dj + na]
    idx = np.flatnonzero(is_min)
    return idx[np.argsort(values.ravel()[idx], kind="stable")]


def grid_starts(
    z: np.ndarray, sensors: np.ndarray, noise: NoiseModel, ref: int, max_range: float
) -> list[tuple[float, float, float]]:
    """The local minima ``(l, x [m], y [m])`` of :func:`likelihood_grid`, lowest ``l`` first."""
    return likelihood_grid(z, sensors, noise, ref, max_range).minima
