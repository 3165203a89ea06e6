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
