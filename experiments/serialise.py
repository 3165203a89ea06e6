"""Values made fit for JSON: the one helper that trial rows and the command line share."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def jsonable(value: Any) -> Any:
    """``value`` as plain Python for :func:`json.dumps`: numpy scalars and arrays become numbers
    and lists, a non-finite float its text, anything else that JSON lacks its ``str``.

    Use it on a value, or as ``json.dumps(..., default=jsonable)``.

    Examples
    --------
    >>> jsonable(np.float32(0.5)), jsonable(np.arange(2)), jsonable(float("inf")), jsonable({1})
    (0.5, [0, 1], 'inf', '{1}')
    """
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return str(value) if not isinstance(value, (str, int, float, bool, type(None), list, dict)) else value


def strict_json(value: Any) -> str:
    """``value`` as strict JSON text (RFC 8259, which ``JSON.parse`` and ``json.loads`` with
    ``parse_constant`` refusing NaN accept): a NaN becomes ``null`` (not measured), an infinity
    its text, and the rest as :func:`jsonable` makes it.

    Examples
    --------
    >>> strict_json({"snr_db": float("nan"), "ratio": np.float64(2.0), "v": [np.inf]})
    '{"snr_db": null, "ratio": 2.0, "v": ["inf"]}'
    """
    def plain(item: Any) -> Any:
        if isinstance(item, np.ndarray):
            item = item.tolist()
        elif isinstance(item, np.generic):
            item = item.item()
        if isinstance(item, float) and math.isnan(item):
            return None
        if isinstance(item, dict):
            return {str(k) if not isinstance(k, str) else k: plain(v) for k, v in item.items()}
        if isinstance(item, (list, tuple)):
            return [plain(v) for v in item]
        return jsonable(item)

    import json

    return json.dumps(plain(value), allow_nan=False)
