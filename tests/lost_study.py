"""Measurement behind docs/filter.md's lost-track section (not collected by pytest): what the literal rule counts
for estimators that need not be unbiased.

The track bound (docs/math.md §6.3) binds unbiased estimators only. A biased estimator could in principle stay
within the rule's 200 m where an unbiased one cannot, if it knew where the emitter is likely to be. This module
gives the most such an estimator can know, the exact posterior of a static emitter from every snapshot so far under
a flat prior on the disc of ``max_fix_range`` about the swarm's centroid, and three estimates from it: its mean
(the minimum mean-square-error estimate under that prior), its mode (the maximum of the summed likelihood, what the
filter computes) and the centre of the disc of radius ``LOST_ERROR`` = 200 m that holds the most posterior mass.
That last one is the Bayes estimator of the rule's own per-step indicator: no function of the data is within
200 m of the truth with a larger posterior probability at that step.

``python -m tests.lost_study SEED RUNS``: runs 0..RUNS-1 of the default method at SEED, on ``run_monte_carlo``'s
seeding (the runs ``distance_rule``'s ``suite`` arm flies at that seed), keeping every snapshot. At each step 31-60
each estimate replaces the filter's; later steps keep the filter's error (there the posterior is within about
50 m and the estimates agree). Prints the runs the literal rule counts lost for the filter and each estimate, and
the mean over runs of the largest 200 m disc mass at steps 31 / 36 / 41 / 46 / 51: under the prior, the
probability that any estimator is within 200 m of the emitter at that step.
"""

from __future__ import annotations

import math
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd
from scipy.signal import fftconvolve

from tdoa.estimators.likelihood import neg_log_likelihood_grid
from tdoa.report.claims_track import LOST_AFTER, LOST_ERROR, is_lost
from tdoa.scenario import paper_scenario

from .test_accumulated import episode_with_snapshots, polar_sum, run_stream

SC = paper_scenario()
#: The steps whose estimate comes from the batch posterior (the far field, where the estimates can differ).
STEPS = range(LOST_AFTER + 1, 61)
#: Steps at which the largest disc mass is printed.
REPORT_STEPS = (31, 36, 41, 46, 51)
#: The polar first pass (bearings x log-spaced ranges) and the Cartesian grid's points per axis.
POLAR, CARTESIAN = (360, 400), 241


def best_disc(gx: np.ndarray, gy: np.ndarray, density: np.ndarray, radius: float) -> tuple[np.ndarray, float]:
    """``(centre (2,), mass)``: the disc of ``radius`` [m] holding the most of ``density`` (ny, nx), a non-negative,
    unnormalised density on the uniform grid of axes ``gx`` (nx,) and ``gy`` (ny,) [m], equal spacing in both; ``mass``
    is its share of the grid's total. The disc's mass at every grid point is one FFT convolution with the disc's
    indicator."""
    h = float(gx[1] - gx[0])
    k = math.ceil(radius / h)
    u = np.arange(-k, k + 1) * h
    disc = (u[:, None] ** 2 + u[None, :] ** 2 <= radius**2).astype(float)
    mass = fftconvolve(density, disc, mode="same")
    i, j = np.unravel_index(np.argmax(mass), mass.shape)
    return np.array([gx[j], gy[i]]), float(mass[i, j] / density.sum())


def posterior_estimates(Z: np.ndarray, S: np.ndarray, centre: np.ndarray, radius: float):
    """``(mean, mode, disc centre, disc mass)`` of the batch posterior of snapshots ``Z (K, M-1)``, ``S (K, M, 2)``
    under a flat prior on the disc of ``radius`` about ``centre``: a polar pass (area element ``r^2 d(log r) d
    theta``) for its mean and spread, then a Cartesian grid over +-6 of its standard deviations (at least 3 disc
    radii) for the three estimates."""
    x, y, rad, L = polar_sum(Z, S, centre, radius, *POLAR)
    w = np.exp(-(L - L.min())) * rad[:, None] ** 2
    w /= w.sum()
    m = np.array([(w * x).sum(), (w * y).sum()])
    sd = math.sqrt(float((w * ((x - m[0]) ** 2 + (y - m[1]) ** 2)).sum()))
    g = np.linspace(-1.0, 1.0, CARTESIAN) * max(6.0 * sd, 3.0 * LOST_ERROR)
    gx, gy = m[0] + g, m[1] + g
    X, Y = np.meshgrid(gx, gy)
    L = sum(neg_log_likelihood_grid(z, s, SC.noise, SC.ref, X, Y) for z, s in zip(Z, S, strict=True))
    p = np.exp(-(L - L.min()))
    mean = np.array([(p * X).sum(), (p * Y).sum()]) / p.sum()
    i = np.unravel_index(np.argmin(L), L.shape)
    disc, mass = best_disc(gx, gy, p, LOST_ERROR)
    return mean, np.array([X[i], Y[i]]), disc, mass


def _one(job: tuple[int, int]) -> dict:
    seed, run = job
    ep, Z, S = episode_with_snapshots(SC, run_stream(seed, run))
    truth = ep.truth[0]
    errs = {name: np.hypot(*(ep.ekf_mean - ep.truth).T) for name in ("filter", "mean", "mode", "disc")}
    masses = {}
    for k in STEPS:
        mean, mode, disc, mass = posterior_estimates(Z[:k], S[:k], S[k - 1].mean(axis=0), SC.max_fix_range)
        for name, e in (("mean", mean), ("mode", mode), ("disc", disc)):
            errs[name][k - 1] = math.hypot(*(e - truth))
        masses[k] = mass
    lost = {f"lost_{n}": is_lost(np.where(np.isfinite(e), e, np.inf)[LOST_AFTER:]) for n, e in errs.items()}
    return {"run": run, **lost, **{f"mass_{k}": masses[k] for k in REPORT_STEPS}}


def measure(seed: int, runs: int) -> pd.DataFrame:
    with ProcessPoolExecutor(2) as ex:
        df = pd.DataFrame(list(ex.map(_one, [(seed, r) for r in range(runs)])))
    lost = df.filter(like="lost_").sum()
    print(f"seed {seed}, {runs} runs; runs lost by the literal rule: "
          + ", ".join(f"{k.removeprefix('lost_')} {int(v)}" for k, v in lost.items()))  # fmt: skip
    print("mean over runs of the largest posterior mass within 200 m, steps "
          + " / ".join(map(str, REPORT_STEPS)) + ": "
          + " / ".join(f"{df[f'mass_{k}'].mean():.3f}" for k in REPORT_STEPS))  # fmt: skip
    return df


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m tests.lost_study SEED RUNS")
    measure(int(sys.argv[1]), int(sys.argv[2]))
