"""Number formatting shared by the claims, tables and captions."""

from __future__ import annotations

import math

__all__ = ["num"]


def num(x: object, sig: int = 3, unit: str = "") -> str:
    """``x`` to ``sig`` significant digits, ``1.23e4`` style outside [1e-3, 1e5); ``"n/a"`` for None/NaN."""
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if v == 0 or 1e-3 <= abs(v) < 1e5:
        text = f"{v:.{sig}g}"
        if "e" in text:  # .3g of e.g. 12345.0 gives 1.23e+04
            text = f"{v:.0f}"
    else:
        mant, exp = f"{v:.{sig - 1}e}".split("e")
        if "." in mant:
            mant = mant.rstrip("0").rstrip(".")
        text = f"{mant}e{int(exp)}"
    return f"{text} {unit}".rstrip() if unit else text
