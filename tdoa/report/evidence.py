"""Shared pieces of the theorem rows: the :class:`Evidence` record, the rounding tolerance, the equal-range setting."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..noise import DistanceDependentNoise

__all__ = ["NOISE_EQ", "R_EQ", "TOL", "Evidence"]

#: Relative tolerance for "equal" in exact evaluations: rounding of the 2x2 FIM is ~1e-13.
TOL = 1e-9
R_EQ = 2000.0  # common range of the equal-range checks [m], beyond r0 = 1 km so J2 is active
NOISE_EQ = DistanceDependentNoise.from_sigma0(10.0, 1000.0)  # beta = 1e-4


@dataclass(frozen=True)
class Evidence:
    """What the engine computed for one theorem row: ``numbers`` (decided on) and ``text`` (shown)."""

    numbers: dict[str, float] = field(default_factory=dict)
    text: str = ""
