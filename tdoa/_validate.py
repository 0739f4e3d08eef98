"""Entry validation shared by the public functions.

Every public function validates its inputs once, here, and raises ``ValueError``
naming the parameter, the offending value and the expected form. Inside the
numerical kernels nothing is checked again.
"""

from __future__ import annotations

import math
import operator
from numbers import Integral, Real

import numpy as np

__all__ = ["as_flag", "as_index", "as_integer", "as_points", "as_positive", "as_real", "broadcast_batch",
           "check_sensor_count"]  # fmt: skip


def _preview(x: object, limit: int = 80) -> str:
    text = np.array2string(np.asarray(x), threshold=6, precision=6) if not np.isscalar(x) else repr(x)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def as_points(x: object, name: str, *, allow_complex: bool = False) -> np.ndarray:
    """Return ``x`` as a float (or complex) array of 2-D points, shape ``(..., 2)``.

    Raises
    ------
    ValueError
        If ``x`` is not numeric, its last axis is not of length 2, or it holds
        a non-finite value.
    """
    try:
        arr = np.asarray(x)
    except Exception as exc:  # ragged nested sequences
        raise ValueError(f"{name} must be an array of 2-D points, shape (..., 2); got {_preview(x)}") from exc
    if arr.dtype == np.float64 and arr.ndim and arr.shape[-1] == 2 and arr.size <= 64:
        # Fast path for one geometry: a sum of floats is finite iff every term is
        # (barring overflow, which falls through to the exact check).
        if math.isfinite(sum(arr.ravel().tolist())):
            return arr
    if arr.dtype.kind in "biu":
        arr = arr.astype(np.float64)
    elif arr.dtype.kind == "c" and not allow_complex:
        raise ValueError(f"{name} must be real-valued; got complex dtype {arr.dtype}")
    elif arr.dtype.kind not in "fc":
        raise ValueError(f"{name} must be a numeric array of 2-D points, shape (..., 2); got dtype {arr.dtype}")
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2) (rows are x, y in metres); got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} must be finite; got {arr[tuple(bad)]!r} at index {tuple(int(i) for i in bad)}")
    return arr


def check_sensor_count(sensors: np.ndarray, name: str = "sensors", *, min_count: int = 3) -> int:
    """Check that ``sensors`` has shape ``(..., M, 2)`` with ``M >= min_count``; return M."""
    if sensors.ndim < 2:
        raise ValueError(f"{name} must have shape (..., M, 2) with M >= {min_count}; got shape {sensors.shape}")
    m = sensors.shape[-2]
    if m < min_count:
        raise ValueError(f"{name} must hold at least {min_count} sensors (TDOA in 2-D needs M >= 3); got M = {m}")
    return m


def as_index(value: object, name: str, size: int) -> int:
    """Return ``value`` as an int in ``[0, size)``."""
    try:
        idx = operator.index(value)
    except TypeError as exc:
        raise ValueError(f"{name} must be an integer in [0, {size}); got {value!r}") from exc
    if not 0 <= idx < size:
        raise ValueError(f"{name} must be an integer in [0, {size}); got {idx}")
    return idx


def as_positive(value: object, name: str, unit: str = "") -> float:
    """Return ``value`` as a finite float > 0."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a finite number > 0{unit}; got {value!r}") from exc
    if not (np.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a finite number > 0{unit}; got {value!r}")
    return v


def as_real(value: object, name: str, *, low: float = -math.inf, strict: bool = False, what: str) -> float:
    """Return ``value`` as a float: a finite real number (Python or numpy, not a bool) above ``low`` (``>=`` unless
    ``strict``). ``what`` is the expected form as the error states it, e.g. ``"a finite number > 0 [m]"``."""
    ok = isinstance(value, (float, Real)) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and (value > low if strict else value >= low)):  # type: ignore[operator]
        raise ValueError(f"{name} must be {what}; got {value!r}")
    return float(value)  # type: ignore[arg-type]


def as_integer(value: object, name: str, low: int, high: int | None = None, what: str | None = None) -> int:
    """Return ``value`` as an int: an integer (Python or numpy, not a bool) ``>= low`` and ``< high`` if given."""
    ok = isinstance(value, Integral) and not isinstance(value, bool) and value >= low
    if not (ok and (high is None or value < high)):  # type: ignore[operator]
        want = what or (f"an integer >= {low}" if high is None else f"an integer in [{low}, {high})")
        raise ValueError(f"{name} must be {want}; got {value!r}")
    return int(value)  # type: ignore[arg-type]


def as_flag(value: object, name: str) -> bool:
    """Return ``value`` as a bool; only ``True``/``False`` (Python or numpy) are flags."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False; got {value!r}")
    return bool(value)


def broadcast_batch(sensors: np.ndarray, emitter: np.ndarray) -> tuple[int, ...]:
    """Broadcast the batch shapes of ``sensors (..., M, 2)`` and ``emitter (..., 2)``."""
    if sensors.ndim == 2 and emitter.ndim == 1:
        return ()
    try:
        return np.broadcast_shapes(sensors.shape[:-2], emitter.shape[:-1])
    except ValueError as exc:
        raise ValueError(
            "sensors (..., M, 2) and emitter (..., 2) must have broadcastable batch shapes; "
            f"got sensors {sensors.shape} and emitter {emitter.shape}"
        ) from exc
