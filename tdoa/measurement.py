"""TDOA measurement model (paper eq 1-4, 15-16).

TOA range errors ``v_i ~ N(0, sigma_i^2)`` are independent. With reference sensor
``ref`` the M-1 range differences are ``z = T (r + v)``: ``T`` has +1 in column i
and -1 in column ``ref`` (rows in increasing sensor order, ``ref`` skipped). So
the TDOA noise is ``v_i - v_ref`` (erratum to eq 2, which prints ``+``), the
mean is ``mu(x) = T r(x)`` and the covariance ``Sigma(x) = T diag(sigma^2) T^T``
(eq 3, right for any reference).
"""

from __future__ import annotations

import numpy as np

from ._validate import as_index
from .geometry import ranges, validate_geometry
from .noise import NoiseModel

__all__ = ["check_noise", "difference_matrix", "draw_tdoa", "simulate_tdoa", "tdoa_covariance", "tdoa_mean"]


def check_noise(noise: object) -> NoiseModel:
    """Check that ``noise`` implements the :class:`~tdoa.noise.NoiseModel` protocol."""
    if not (callable(getattr(noise, "variance", None)) and callable(getattr(noise, "dlog_variance", None))):
        raise ValueError(
            "noise must be a noise model with variance(r) and dlog_variance(r), e.g. "
            f"ConstantNoise(10.0) or paper_noise(); got {noise!r}"
        )
    return noise


def difference_matrix(M: int, ref: int = 0) -> np.ndarray:
    """The (M-1) x M difference matrix T of eq (15)-(16) for reference sensor ``ref``."""
    if isinstance(M, bool) or not isinstance(M, (int, np.integer)) or M < 3:
        raise ValueError(f"M must be an integer >= 3; got {M!r}")
    ref = as_index(ref, "ref", M)
    others = [i for i in range(M) if i != ref]
    T = np.zeros((M - 1, M))
    T[np.arange(M - 1), others] = 1.0
    T[:, ref] = -1.0
    return T


def _others(M: int, ref: int) -> np.ndarray:
    return np.delete(np.arange(M), ref)


def tdoa_mean(sensors: object, emitter: object, *, ref: int = 0) -> np.ndarray:
    """Noise-free range differences ``mu = T r`` [m], shape ``(..., M-1)`` (eq 1).

    Entry j is ``r_i - r_ref`` for the j-th sensor ``i != ref``. Complex inputs
    are propagated (for complex-step differentiation).
    """
    s, e = validate_geometry(sensors, emitter, allow_complex=True)
    M = s.shape[-2]
    ref = as_index(ref, "ref", M)
    r = ranges(s, e)
    return r[..., _others(M, ref)] - r[..., ref : ref + 1]


def tdoa_covariance(sensors: object, emitter: object, noise: NoiseModel, *, ref: int = 0) -> np.ndarray:
    """TDOA covariance ``Sigma = T diag(sigma^2(r)) T^T`` [m^2], shape ``(..., M-1, M-1)`` (eq 3).

    Equal to ``diag(sigma_i^2, i != ref) + sigma_ref^2 * 1 1^T``. Complex inputs are
    propagated (for complex-step differentiation).
    """
    s, e = validate_geometry(sensors, emitter, allow_complex=True)
    check_noise(noise)
    M = s.shape[-2]
    ref = as_index(ref, "ref", M)
    var = noise.variance(ranges(s, e))
    v_other = var[..., _others(M, ref)]
    cov = np.broadcast_to(var[..., ref, None, None], v_other.shape + (M - 1,)).copy()
    idx = np.arange(M - 1)
    cov[..., idx, idx] += v_other
    return cov


def simulate_tdoa(
    sensors: object,
    emitter: object,
    noise: NoiseModel,
    *,
    ref: int = 0,
    rng: np.random.Generator,
    size: int | tuple[int, ...] | None = None,
) -> np.ndarray:
    """Draw noisy range differences ``z = T (r + v)``, ``v_i ~ N(0, sigma^2(r_i))`` (eq 2, 4).

    Parameters
    ----------
    sensors : array (..., M, 2)
    emitter : array (..., 2)
    noise : NoiseModel
    ref : int
        Reference sensor.
    rng : numpy.random.Generator
        The only source of randomness.
    size : int or tuple, optional
        Extra leading shape of independent draws.

    Returns
    -------
    ndarray, shape ``size + (..., M-1)``
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)); got {rng!r}")
    s, e = validate_geometry(sensors, emitter)
    check_noise(noise)
    ref = as_index(ref, "ref", s.shape[-2])
    lead = () if size is None else ((size,) if np.isscalar(size) else tuple(size))
    return draw_tdoa(s, e, noise, ref, rng, lead)


def draw_tdoa(
    s: np.ndarray, e: np.ndarray, noise: NoiseModel, ref: int, rng: np.random.Generator, lead: tuple[int, ...] = ()
) -> np.ndarray:
    """:func:`simulate_tdoa` on validated inputs (float ``s (..., M, 2)``, ``e (..., 2)``, ``ref`` in range).

    The closed loop's per-step draw: the same arithmetic and the same use of ``rng``.
    """
    M = s.shape[-2]
    r = ranges(s, e)
    v = rng.standard_normal(lead + r.shape) * np.sqrt(noise.variance(r))
    toa = r + v
    if toa.ndim == 1:  # one snapshot: basic indexing, same values
        return np.delete(toa, ref) - toa[ref]
    return toa[..., _others(M, ref)] - toa[..., ref : ref + 1]
