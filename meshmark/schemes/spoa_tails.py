"""SPOA's interval statistics: which labelled interval a vertex falls in, the one-sided
deviations (eq 17–18) and the tail counts of eq 26, for many keys at once.

A suspect mesh is read once (:class:`SpoaPrepared`: ``d_r`` sorted by θ for both axis signs,
with cumulative sums); a key's intervals are then ranges of that order, and their statistics
are differences of the cumulative sums plus a count of the members beyond ``b·σ``
(:class:`RangeCounter`, or a direct comparison when few keys are read).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


class RangeCounter:
    """Counts ``#{i in [lo, hi) : d_i > τ}`` for many ranges at once, exactly.

    ``d`` is in θ order.  Its ranks are stored sorted within blocks of ``B`` positions
    (``B`` a power of two), so a range costs a branch-free binary search of ``log2 B``
    steps per whole block plus ≤ 2B comparisons at its ends, instead of one comparison
    per member: scoring hundreds of keys stays cheap.

    Examples
    --------
    >>> counter = RangeCounter(np.array([0.3, -1.0, 2.0, 0.5]))
    >>> q = np.searchsorted(counter.values, [0.4], side="right")  # ranks of the values <= 0.4
    >>> counter.count_below(np.array([0]), np.array([4]), q).tolist()  # members <= 0.4
    [2]
    """

    def __init__(self, d: np.ndarray) -> None:
        n = d.size
        self.n = n
        self.block = int(max(8, 2 ** round(np.log2(max(np.sqrt(n / 128.0), 1.0)))))
        order = np.argsort(d)  # tie order is irrelevant: counts compare values
        self.values = d[order]
        self.rank = np.empty(n, dtype=np.int64)
        self.rank[order] = np.arange(n)
        n_blocks = -(-n // self.block)
        padded = np.full(n_blocks * self.block, n, dtype=np.int64)  # padding is never < q
        padded[:n] = self.rank
        self.block_sorted = np.sort(padded.reshape(n_blocks, self.block), axis=1).ravel()

    def _count_in_blocks(self, blocks: np.ndarray, q: np.ndarray) -> np.ndarray:
        """``#{rank < q}`` in each of ``blocks``: binary search in the block's sorted ranks."""
        B, flat = self.block, self.block_sorted
        base = blocks * B
        pos = np.zeros(blocks.size, dtype=np.int64)
        step = B // 2
        while step:
            candidate = pos + step
            pos = np.where(flat[base + candidate - 1] < q, candidate, pos)
            step //= 2
        return pos + (flat[base + pos] < q)

    def count_below(self, lo: np.ndarray, hi: np.ndarray, q: np.ndarray) -> np.ndarray:
        """``#{i in [lo, hi) : rank_i < q}`` per range."""
        B = self.block
        first = -(-lo // B)  # first whole block
        last = hi // B  # one past the last whole block
        whole = np.maximum(last - first, 0)
        out = np.zeros(lo.size, dtype=np.int64)
        n_whole = int(whole.sum())
        if n_whole:
            rows = np.repeat(np.arange(lo.size), whole)
            blocks = np.repeat(first - np.cumsum(whole) + whole, whole) + np.arange(n_whole)
            found = self._count_in_blocks(blocks, q[rows])
            out = (out + np.bincount(rows, weights=found, minlength=lo.size)).astype(np.int64)
        # ends: [lo, first·B) and [last·B, hi), or all of [lo, hi) inside one block
        inside = whole == 0
        head_end = np.where(inside, hi, np.minimum(first * B, hi))
        tail_start = np.where(inside, hi, last * B)
        for start, stop in ((lo, head_end), (tail_start, hi)):
            size = np.maximum(stop - start, 0)
            if int(size.sum()):
                rows, members = range_members(start, size)
                hit = self.rank[members] < q[rows]
                out += np.bincount(rows, weights=hit, minlength=lo.size).astype(np.int64)
        return out


@dataclass
class SpoaPrepared:
    """Per-mesh detection state: ``d_r`` sorted by θ for both axis signs.

    Orientation 1 (−z) is orientation 0 reversed: position ``i`` of one is position
    ``n − 1 − i`` of the other, so one range counter serves both.
    """

    theta_sorted: tuple[np.ndarray, np.ndarray]
    d_sorted: tuple[np.ndarray, np.ndarray]
    #: cumulative sums (:func:`prefix_sums`) in orientation 0's order; orientation 1 reads
    #: them over the mirrored range
    prefix: np.ndarray
    n_valid: int
    n_unused: int
    name: str
    _counter: RangeCounter | None = field(default=None, repr=False)

    @property
    def counter(self) -> RangeCounter:
        """Block-sorted range counter of orientation 0, built on first use."""
        if self._counter is None:
            self._counter = RangeCounter(self.d_sorted[0])
        return self._counter


def prepared_from(theta: np.ndarray, d: np.ndarray, valid: np.ndarray, name: str) -> SpoaPrepared:
    """:class:`SpoaPrepared` of a mesh read as ``θ`` and ``d_r`` per vertex (eq 16)."""
    valid = valid & np.isfinite(d) & np.isfinite(theta)
    th, dv = theta[valid], d[valid]
    order = np.argsort(th)  # ties in θ always fall in the same interval
    th, dv = th[order], dv[order]
    flipped_t, flipped_d = (math.pi - th)[::-1].copy(), dv[::-1].copy()  # Sec. 3.3: −z
    return SpoaPrepared(
        theta_sorted=(th, flipped_t),
        d_sorted=(dv, flipped_d),
        prefix=prefix_sums(dv),
        n_valid=int(valid.sum()),
        n_unused=int((~valid).sum()),
        name=name,
    )


def prefix_sums(d: np.ndarray) -> np.ndarray:
    """Cumulative rows (length n+1): count and sum of squares of negative d, the same for
    positive d."""
    neg, pos = d < 0, d > 0
    sq = d * d
    rows = np.stack([neg, np.where(neg, sq, 0.0), pos, np.where(pos, sq, 0.0)]).astype(float)
    out = np.zeros((rows.shape[0], d.size + 1))
    np.cumsum(rows, axis=1, out=out[:, 1:])
    return out


#: below this many members per vertex (all keys, one orientation), the tail counts compare the
#: members directly instead of building the :class:`RangeCounter` (same counts exactly)
DIRECT_COUNT_FACTOR = 4


def range_members(lo: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``lo[i] … lo[i] + size[i] − 1`` of all ranges in one array, and each one's range."""
    rows = np.repeat(np.arange(lo.size), size)
    members = np.repeat(lo - np.cumsum(size) + size, size) + np.arange(int(size.sum()))
    return rows, members


def in_prefix_order(lo: np.ndarray, hi: np.ndarray, n: int, orientation: int):
    """Ranges of orientation ``orientation`` as ranges of orientation 0 (its reversal)."""
    return (lo, hi) if orientation == 0 else (n - hi, n - lo)


def side_sigmas(n_neg, ss_neg, n_pos, ss_pos):
    """One-sided deviations, eq 17–18."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(ss_neg / (n_neg - 1)), np.sqrt(ss_pos / (n_pos - 1))  # eq 17, 18


def side_stats(prefix: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Per range of the prefix order: counts and sums of squares of each side, and σ_l, σ_r."""
    n_neg = prefix[0, hi] - prefix[0, lo]
    n_pos = prefix[2, hi] - prefix[2, lo]
    ss_neg, ss_pos = prefix[1, hi] - prefix[1, lo], prefix[3, hi] - prefix[3, lo]
    sigma_l, sigma_r = side_sigmas(n_neg, ss_neg, n_pos, ss_pos)  # eq 17, 18
    return n_neg, n_pos, ss_neg, ss_pos, sigma_l, sigma_r


def tail_count(prepared: SpoaPrepared, orientation: int, lo: np.ndarray, hi: np.ndarray, size: np.ndarray,
               members, tail: tuple, b: float) -> np.ndarray:
    """Members of each range ``lo:hi`` of ``orientation`` in a tail of eq 26: ``d_r > bσ`` where
    ``upper``, else ``d_r < −bσ``; ``tail = (upper, σ)`` per range.  ``members``:
    ``(rows, d_r, upper, σ)`` of every member, to compare directly, or None to ask the range
    counter."""
    if members is not None:
        rows, seg, upper_rows, sigma_rows = members
        thr = b * sigma_rows
        hit = np.where(upper_rows, seg > thr, seg < -thr)  # eq 26
        return np.bincount(rows, weights=hit, minlength=lo.size)
    upper, sigma = tail
    thr = b * sigma
    counter = prepared.counter
    # upper: #(d_r > bσ) = N − #(d_r ≤ bσ); lower: #(d_r < −bσ)   (eq 26)
    q = np.where(
        upper,
        np.searchsorted(counter.values, thr, side="right"),
        np.searchsorted(counter.values, -thr, side="left"),
    )
    # one counter for both signs: orientation 1 is orientation 0 reversed
    below = counter.count_below(*in_prefix_order(lo, hi, counter.n, orientation), q)
    return np.where(upper, size - below, below)


# ---- interval membership of the vertices of a mesh being marked ---------------------------------
def usable(count, n_neg, n_pos, w, min_count: int):
    """Intervals with enough members, and two on the side that σ is taken from (eq 17–18)."""
    side = np.where(w > 0, n_neg, n_pos)
    return (count >= min_count) & (side >= 2)


def interval_bounds(starts: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """What θ is looked up in: per cell edge ``k·t`` the row of the last start at or before it
    (0: none), and ``bounds``, the starts between −inf and +inf (``bounds[row] = starts[row − 1]``)."""
    n_cells = int(math.pi / t) + 2
    edges = np.arange(n_cells + 1) * t
    kind = np.int32 if starts.size < np.iinfo(np.int32).max else np.int64  # 32 bits: less to move
    table = np.searchsorted(starts, edges, side="right").astype(kind)
    return table, np.concatenate(([-np.inf], starts, [np.inf]))


def interval_rows(starts: np.ndarray, theta: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """``searchsorted(starts, θ, "right")`` through a table of cells of width ``t`` (starts are
    more than ``t`` apart, so a cell holds at most one start: the answer is the table's entry
    or the next one, ~5x faster than searchsorted), and the ``bounds`` of
    :func:`interval_bounds`."""
    table, bounds = interval_bounds(starts, t)
    cell = (theta / t).astype(table.dtype)
    np.minimum(cell, table.size - 1, out=cell)
    row = table[cell]
    row += bounds[row + 1] <= theta
    return row, bounds


def membership(theta, d, valid, starts, w, t: float, min_count: int):
    """Interval index of each vertex: −1 outside labelled, usable intervals."""
    from .. import compiled

    if compiled.active(theta.size):  # the same indices, in two passes over the vertices
        from ..compiled.cut import membership as compiled_membership

        table, bounds = interval_bounds(starts, t)
        return compiled_membership(theta, d, valid, bounds, w, t, table, min_count)
    ok = valid & np.isfinite(theta) & np.isfinite(d)
    x = np.where(ok, theta, 0.0)
    row, bounds = interval_rows(starts, x, t)  # interval row − 1, if x is inside it
    ok &= x < bounds[row] + t
    row *= ok  # row 0: outside every interval
    # one bincount over (row, sign of d) slots: counts of negative, zero, positive d
    slot = 3 * row + 1
    slot += d > 0  # d is finite wherever ok (NaN elsewhere, where H is undefined: row 0)
    slot -= d < 0
    L = starts.size
    per_slot = np.bincount(slot, minlength=3 * (L + 1)).reshape(L + 1, 3)[1:]
    use = usable(per_slot.sum(axis=1), per_slot[:, 0], per_slot[:, 2], w, min_count)
    return np.where(np.concatenate(([False], use))[row], row - 1, -1).astype(np.int64, copy=False)
