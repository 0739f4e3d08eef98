"""Range-noise models for the TOA errors (paper eq 5-6).

A noise model maps the sensor-emitter range ``r`` [m] to the variance
``sigma^2(r)`` [m^2] of the independent TOA range error ``v_i ~ N(0, sigma_i^2)``.
The FIM also needs the logarithmic slope ``d ln sigma^2 / dr`` [1/m], which is
what carries the range information of the variance law (the J2 term).

Both methods accept complex ranges (the branch is chosen on the real part), so
the measurement model can be differentiated by complex step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ._validate import as_positive

__all__ = ["ConstantNoise", "DistanceDependentNoise", "NoiseModel", "paper_noise", "variance_law"]


@runtime_checkable
class NoiseModel(Protocol):
    """What the measurement model and the FIM need from a noise model.

    Both methods take a float or an array of ranges (numpy semantics); a float
    in gives a float out, which keeps the single-geometry FIM fast.
    """

    def variance(self, r: np.ndarray) -> np.ndarray:
        """TOA range-error variance sigma^2(r) [m^2], elementwise over ranges ``r`` [m]."""
        ...

    def dlog_variance(self, r: np.ndarray) -> np.ndarray | None:
        """Slope d ln sigma^2 / dr [1/m] elementwise, or ``None`` if sigma^2 does not depend on r."""
        ...


@dataclass(frozen=True)
class ConstantNoise:
    """The same range standard deviation ``sigma`` [m] at every sensor (paper §5.1)."""

    sigma: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", as_positive(self.sigma, "sigma", " m"))

    def variance(self, r: np.ndarray | float) -> np.ndarray | float:
        """sigma^2 for every range in ``r`` (a float for a float)."""
        if type(r) is float:
            return self.sigma * self.sigma
        return np.full(np.shape(r), self.sigma**2)

    def dlog_variance(self, r: np.ndarray) -> None:
        """None: the variance does not depend on range, so J2 = 0."""
        return None


@dataclass(frozen=True)
class DistanceDependentNoise:
    """Distance-dependent TOA noise, paper eq (6).

    ``sigma^2(r) = (a / SNR0) * max(1, r / r0)^2`` with ``SNR0 = 10^(snr0_db / 10)``;
    for ``r > r0`` this is ``beta * r^2`` with ``beta = a / (SNR0 * r0^2)``. At
    exactly ``r = r0`` the ``r <= r0`` branch applies (the FIM jumps there).

    Parameters
    ----------
    a : float
        Constant of eq (5)-(6) [m^2]; ``a / SNR0`` is the range variance at ``r <= r0``.
    snr0_db : float
        SNR at the shortest distance, in dB.
    r0 : float
        Range [m] below which the variance stops decreasing.
    """

    a: float
    snr0_db: float
    r0: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", as_positive(self.a, "a", " m^2"))
        try:
            snr = float(self.snr0_db)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"snr0_db must be a finite number (dB); got {self.snr0_db!r}") from exc
        if not np.isfinite(snr):
            raise ValueError(f"snr0_db must be a finite number (dB); got {self.snr0_db!r}")
        object.__setattr__(self, "snr0_db", snr)
        object.__setattr__(self, "r0", as_positive(self.r0, "r0", " m"))
        # Derived constants, computed once (not fields: they follow from a, snr0_db, r0). The
        # scalar variance() runs several times per sensor in every estimator call.
        snr0 = 10.0 ** (snr / 10.0)
        object.__setattr__(self, "_var0", self.a / snr0)
        object.__setattr__(self, "_beta", self.a / (snr0 * self.r0**2))

    @classmethod
    def from_sigma0(cls, sigma0: float, r0: float, snr0_db: float = 30.0) -> DistanceDependentNoise:
        """The model whose standard deviation is ``sigma0`` [m] for ``r <= r0``."""
        sigma0 = as_positive(sigma0, "sigma0", " m")
        unit = cls(a=1.0, snr0_db=snr0_db, r0=r0)  # validates snr0_db and r0 before they are used
        return cls(a=sigma0**2 * unit.snr0, snr0_db=unit.snr0_db, r0=unit.r0)

    @property
    def snr0(self) -> float:
        """SNR0 as a power ratio."""
        return 10.0 ** (self.snr0_db / 10.0)

    @property
    def sigma0(self) -> float:
        """Standard deviation [m] for ``r <= r0``: sqrt(a / SNR0)."""
        return float(np.sqrt(self.a / self.snr0))

    @property
    def beta(self) -> float:
        """beta = a / (SNR0 r0^2) (dimensionless): sigma^2 = beta r^2 beyond r0."""
        return self._beta

    def variance(self, r: np.ndarray | float) -> np.ndarray | float:
        """sigma^2(r) of eq (6) [m^2] (a float for a float)."""
        if type(r) is float:
            return self._beta * r * r if r > self.r0 else self._var0
        r = np.asarray(r)
        if r.dtype.kind == "c":
            return np.where(np.real(r) > self.r0, self._beta * r * r, self._var0)
        v = np.maximum(r, self.r0)
        v *= v
        v *= self._beta
        return v

    def dlog_variance(self, r: np.ndarray | float) -> np.ndarray | float:
        """d ln sigma^2 / dr [1/m]: 2/r beyond r0, 0 at or inside r0 (a float for a float)."""
        if type(r) is float:
            return 2.0 / r if r > self.r0 else 0.0
        r = np.asarray(r)
        if r.dtype.kind != "c":
            return np.divide(2.0, r, out=np.zeros(r.shape), where=r > self.r0)
        far = np.real(r) > self.r0
        return np.where(far, 2.0 / np.where(far, r, 1.0), 0.0)


def paper_noise() -> DistanceDependentNoise:
    """The project default: sigma0 = 10 m at r <= r0 = 1000 m, SNR0 = 30 dB, a = 1e5 m^2.

    The paper never gives ``a`` or ``r0``; docs/math.md (section 8) says why these values.
    """
    return DistanceDependentNoise(a=1.0e5, snr0_db=30.0, r0=1000.0)


def variance_law(noise: NoiseModel, name: str = "noise") -> tuple[float, float, float]:
    """``(var0 [m^2], beta, r0 [m])`` with ``sigma^2(r) = beta r^2`` for ``r > r0``, else ``var0`` (eq 6).

    :class:`ConstantNoise` is ``(sigma^2, 0, inf)``. The compiled kernels (the likelihood of
    :mod:`tdoa.estimators.likelihood`, the trajectory planner's rollout) take the law as these
    numbers; other noise models raise ``ValueError`` naming the caller's parameter ``name``.
    """
    if isinstance(noise, DistanceDependentNoise):
        return noise.variance(0.0), noise.beta, noise.r0
    if isinstance(noise, ConstantNoise):
        return noise.variance(0.0), 0.0, math.inf
    raise ValueError(f"{name} must be a ConstantNoise or DistanceDependentNoise (the compiled kernels); got {noise!r}")
