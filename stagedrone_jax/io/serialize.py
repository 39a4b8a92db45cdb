"""Numbers and documents as text: stable rounding and deterministic standard JSON."""

from __future__ import annotations

import json
import math

__all__ = ["dumps_json", "num"]


def num(x, digits=6):
    """Finite float rounded for stable output, or None (JSON null) for NaN/inf."""
    x = float(x)
    if not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")


def dumps_json(doc) -> str:
    """Deterministic standard JSON (no NaN/Infinity tokens)."""
    return json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"
