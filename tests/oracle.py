"""Independent reference computations used by the tests.

The numeric FIM differentiates the public measurement model (``tdoa_mean`` and
``tdoa_covariance``) by complex step, which is exact to rounding (no
subtractive cancellation), and applies the Slepian-Bangs formula with dense
linear algebra. It shares no code with ``tdoa.fim``.
"""

from __future__ import annotations

import numpy as np

from tdoa import tdoa_covariance, tdoa_mean

H = 1e-30  # complex-step size relative to the coordinates (any tiny value works)


def model_derivatives(sensors, emitter, noise, *, ref=0, basis=None):
    """mu, Sigma and their derivatives w.r.t. the emitter's x and y, by complex step.

    ``basis`` (K x (M-1), full row rank) re-expresses the differences as
    ``A z``: ``mu -> A mu``, ``Sigma -> A Sigma A^T``.
    """
    sensors = np.asarray(sensors, dtype=float)
    emitter = np.asarray(emitter, dtype=float)
    scale = max(1.0, float(np.abs(sensors).max()), float(np.abs(emitter).max()))
    h = H * scale
    mu = tdoa_mean(sensors, emitter, ref=ref)
    sigma = tdoa_covariance(sensors, emitter, noise, ref=ref)
    dmu, dsig = [], []
    for k in range(2):
        e = emitter.astype(complex)
        e[k] += 1j * h
        dmu.append(np.imag(tdoa_mean(sensors, e, ref=ref)) / h)
        dsig.append(np.imag(tdoa_covariance(sensors, e, noise, ref=ref)) / h)
    if basis is not None:
        A = np.asarray(basis, dtype=float)
        mu, sigma = A @ mu, A @ sigma @ A.T
        dmu = [A @ d for d in dmu]
        dsig = [A @ d @ A.T for d in dsig]
    return mu, sigma, dmu, dsig


def numeric_fim(sensors, emitter, noise, *, ref=0, basis=None, variance_term=True):
    """Slepian-Bangs FIM from complex-step derivatives, shape (2, 2)."""
    _, sigma, dmu, dsig = model_derivatives(sensors, emitter, noise, ref=ref, basis=basis)
    J = np.empty((2, 2))
    si_dmu = [np.linalg.solve(sigma, d) for d in dmu]
    si_dsig = [np.linalg.solve(sigma, d) for d in dsig]
    for k in range(2):
        for m in range(2):
            J[k, m] = dmu[k] @ si_dmu[m]
            if variance_term:
                J[k, m] += 0.5 * np.trace(si_dsig[k] @ si_dsig[m])
    return J


def equal_range_sensors(theta, r, emitter=(0.0, 0.0)):
    """Sensors at range ``r`` whose bearings (emitter seen from sensor) are ``theta``, (..., M, 2)."""
    theta = np.asarray(theta, dtype=float)
    u = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    return np.asarray(emitter) - r * u


def rel_err(a, b):
    """Largest entrywise error of ``a`` against ``b``, relative to the largest entry of ``b``."""
    a = np.asarray(a)
    b = np.asarray(b)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def goodness_of_fit_reach(z, sensors, noise, fix, cov, max_range, *, ref=0, level=0.999):
    """Farthest point (Mahalanobis^2 under ``cov`` from ``fix``) whose TDOA residual ``e^T Sigma(x)^-1 e`` is
    within the chi2_{M-1} ``level`` point, on a dense polar grid (720 bearings x 400 log-spaced ranges from
    10 m to ``max_range`` about the sensors' centroid) with the public model and dense solves.

    Returns ``(d2, point)``; ``(0.0, None)`` when no grid point fits.
    """
    import scipy.stats

    sensors = np.asarray(sensors, dtype=float)
    c = sensors.mean(axis=0)
    th = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    rad = np.geomspace(10.0, max_range, 400)
    pts = (c + rad[:, None, None] * np.stack([np.cos(th), np.sin(th)], -1)).reshape(-1, 2)
    e = np.asarray(z, dtype=float) - tdoa_mean(sensors, pts[:, None, :], ref=ref)[:, 0]
    sig = tdoa_covariance(sensors, pts[:, None, :], noise, ref=ref)[:, 0]
    q = np.einsum("ki,ki->k", e, np.linalg.solve(sig, e[..., None])[..., 0])
    inside = q <= scipy.stats.chi2.ppf(level, sensors.shape[0] - 1)
    if not inside.any():
        return 0.0, None
    d = pts[inside] - np.asarray(fix, dtype=float)
    d2 = np.einsum("ki,ki->k", d, np.linalg.solve(np.asarray(cov, dtype=float), d.T).T)
    k = int(np.argmax(d2))
    return float(d2[k]), pts[inside][k]
