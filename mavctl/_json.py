"""JSON for mavctl's outputs: numpy arrays and scalars as lists and numbers, complex as
[re, im], NaN and inf (not JSON) as null."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def finite(obj: Any) -> Any:
    """Replace NaN/inf (not JSON) by None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def dumps(data: Any) -> str:
    """``data`` as indented JSON text (see the module docstring)."""
    return json.dumps(finite(json.loads(json.dumps(data, default=json_default))), indent=2)
