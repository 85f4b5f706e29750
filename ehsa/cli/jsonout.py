"""Strict JSON for everything the CLI prints or writes: an undefined number (NaN, ±inf) is ``null``.

Python's :func:`json.dumps` writes ``NaN`` and ``Infinity`` by default, which no strict parser (``jq``,
JavaScript, ``json.loads`` with ``parse_constant`` raising) accepts.  This module imports only the
standard library.
"""
from __future__ import annotations

import json
import math


def strict(obj):
    """``obj`` with every non-finite float as ``None``, numpy scalars and arrays as Python values, tuples as
    lists and dictionary keys as strings (recursively)."""
    if isinstance(obj, dict):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):      # numpy scalar or array
        return strict(obj.tolist())
    return obj


def dumps(obj, **kw) -> str:
    """:func:`json.dumps` of :func:`strict` ``(obj)``, refusing any NaN left (``allow_nan=False``)."""
    return json.dumps(strict(obj), allow_nan=False, **kw)
