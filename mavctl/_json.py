"""JSON for mavctl's outputs: numpy arrays and scalars as lists and numbers, complex as
[re, im], NaN and inf (not JSON) as null.

The conventions every JSON output follows:

- the top-level object opens with ``mavctl_version`` (the package version) and ``schema``,
  ``"mavctl.<kind>/<n>"``: the kind of output (``verify``, ``envelope``, ``design`` …) and
  the version n of its layout, an integer that starts at 1 and grows when a key changes
  meaning or goes away (:func:`stamped`);
- quantities are in SI unless their key says otherwise, and each object that holds
  quantities carries a ``units`` map from its own keys to their units (``"-"``:
  dimensionless, a fraction where the key says so: 0.2 = 20%; ``"wingbeats"``; ``"U"``, ``"R"``:
  the vehicle's mean flapping speed and wing length);
- verdict failures are records ``{criterion, value, limit, unit, message}``.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from . import __version__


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


def stamped(kind: str, data: dict[str, Any], version: int = 1) -> dict[str, Any]:
    """``data`` with ``mavctl_version`` and ``schema`` = ``"mavctl.<kind>/<version>"`` in front."""
    return {"mavctl_version": __version__, "schema": f"mavctl.{kind}/{version}", **data}


def dumps(data: Any) -> str:
    """``data`` as indented JSON text (see the module docstring)."""
    return json.dumps(finite(json.loads(json.dumps(data, default=json_default))), indent=2)
