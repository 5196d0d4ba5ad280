"""Strict JSON for reports: NaN and infinities as null, numpy arrays and
scalars as lists and numbers, anything else by its text (no pymeshlab)."""
from __future__ import annotations

import json
import math

import numpy as np


def jsonable(obj):
    """``obj`` with every value JSON can hold (see the module)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    return str(obj)


def json_text(obj, indent: int = 1) -> str:
    """Strict JSON text of ``obj`` (:func:`jsonable`)."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False)
