"""How the report writes numbers and names: one formatter per kind of value, used by every
section so the same number reads the same everywhere."""

from __future__ import annotations

import hashlib
import math
import re
from typing import Any

DASH = "\u2014"  # a value that was not recorded (or is not finite)


def fmt(v: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits (scientific outside 10^-(digits-1) ..
    10^digits), DASH for None / NaN / inf, other values as text."""
    if v is None:
        return DASH
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(x):
        return DASH
    if x == 0:
        return "0"
    if abs(x) >= 10**digits or abs(x) < 10 ** -(digits - 1):
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


def pct(x: float | None) -> str:
    """A fraction in [0, 1] as a whole percentage ("83%")."""
    return DASH if x is None or not math.isfinite(x) else f"{100 * x:.0f}%"


def fmt_step(s: int | None) -> str:
    """A step number, "never" for None (an estimator that never leaves the band)."""
    return "never" if s is None else str(int(s))


def coverage(alpha: float) -> str:
    """The coverage 1 - alpha of a two-sided chi-square band as a label: 0.05 -> "95%"."""
    return f"{round(100 * (1 - alpha), 6):g}%"


def slug(name: str) -> str:
    """A file-name-safe, unique and stable form of a user-supplied name."""
    s = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")[:40] or "x"
    return f"{s}-{hashlib.sha1(name.encode('utf-8')).hexdigest()[:8]}"
