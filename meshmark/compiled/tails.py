"""SPOA's tail counts (eq 26) compiled with numba: each range's members compared with its
threshold, the count :func:`meshmark.schemes.spoa_tails.tail_counts` gets from its range counter,
exactly (integer counts), without building the counter.

Imported only when detection uses it; the compiled code is cached on disk, next to this file,
after the first use.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def tail_counts(d, lo, hi, upper, thr):
    """Per range ``q``: ``#{i in [lo_q, hi_q) : d_i > thr_q}`` where ``upper_q``, else
    ``#{… : d_i < −thr_q}``."""
    out = np.empty(lo.size, np.int64)
    for q in range(lo.size):
        count = 0
        t = thr[q]
        if upper[q]:
            for i in range(lo[q], hi[q]):
                if d[i] > t:
                    count += 1
        else:
            t = -t
            for i in range(lo[q], hi[q]):
                if d[i] < t:
                    count += 1
        out[q] = count
    return out
