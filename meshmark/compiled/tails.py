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


@njit(cache=True)
def tail_pair_counts(d, lo, hi, upper_a, thr_a, upper_b, thr_b):
    """:func:`tail_counts` of two tails ``a`` and ``b`` of every range in one pass over its
    members (the same integer counts, each member read once): a lower tail ``d < −t`` is
    counted as ``−d > t``, exactly, so that the loop has no branch."""
    out = np.empty((2, lo.size), np.int64)
    for q in range(lo.size):
        sa = 1.0 if upper_a[q] else -1.0
        sb = 1.0 if upper_b[q] else -1.0
        ta = thr_a[q]
        tb = thr_b[q]
        count_a = 0
        count_b = 0
        for i in range(lo[q], hi[q]):
            x = d[i]
            count_a += sa * x > ta
            count_b += sb * x > tb
        out[0, q] = count_a
        out[1, q] = count_b
    return out


@njit(cache=True)
def prefix_sums(d):
    """:func:`meshmark.schemes.spoa_tails.prefix_sums` (the running count and sum of squares of
    the negative ``d``, then of the positive), in its order: numpy's cumulative sums add every
    entry in turn, the zeros of the other side included, which change no bit."""
    n = d.size
    out = np.zeros((4, n + 1))
    n_neg = 0.0
    ss_neg = 0.0
    n_pos = 0.0
    ss_pos = 0.0
    for i in range(n):
        x = d[i]
        if x < 0:
            n_neg += 1.0
            ss_neg += x * x
        elif x > 0:
            n_pos += 1.0
            ss_pos += x * x
        out[0, i + 1] = n_neg
        out[1, i + 1] = ss_neg
        out[2, i + 1] = n_pos
        out[3, i + 1] = ss_pos
    return out


@njit(cache=True)
def search_in_order(a, x, order, right):
    """``np.searchsorted(a, x, "right" if right else "left")`` for finite ``x`` visited in the
    order ``order`` (ascending ``x``): one walk along the sorted ``a``, ``O(len(a) + len(x))``."""
    out = np.empty(x.size, np.intp)
    n = a.size
    p = 0
    for k in range(x.size):
        i = order[k]
        v = x[i]
        if right:
            while p < n and a[p] <= v:
                p += 1
        else:
            while p < n and a[p] < v:
                p += 1
        out[i] = p
    return out
