"""SPOA's interval statistics: which labelled interval a vertex falls in, the one-sided
deviations (eq 17–18) and the tail counts of eq 26, for many keys at once.

A suspect mesh is read once (:class:`SpoaPrepared`: ``d_r`` sorted by θ for both axis signs,
with cumulative sums); a key's intervals are then ranges of that order, and their statistics
are differences of the cumulative sums plus a count of the members beyond ``b·σ``
(:class:`RangeCounter`, or a direct comparison when few keys are read).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import compiled


class RangeCounter:
    """Counts ``#{i in [lo, hi) : rank_i < q}`` for many ranges at once, exactly.

    ``d`` is in θ order and ``rank_i`` is the rank of ``d_i`` among all values.  The ranks are
    held in a wavelet matrix (Claude, Navarro & Ordóñez, SPIRE 2012): one bit plane per bit
    of a rank, each stably partitioned by its bit, with the running count of zeros.  A query
    descends the ``log2 n`` planes, and every step is one vectorised operation over all
    queries, so a range costs ``O(log n)`` whatever its length: scoring hundreds of keys stays
    cheap.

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
        order = np.argsort(d)  # tie order is irrelevant: counts compare values
        self.values = d[order]
        index = np.int32 if n < np.iinfo(np.int32).max else np.int64
        self.rank = np.empty(n, dtype=index)
        self.rank[order] = np.arange(n, dtype=index)
        self.n_bits = max(1, (n - 1).bit_length())
        # zeros[p, i]: zeros among the first i entries of plane p (planes from the top bit down)
        self.zeros = np.zeros((self.n_bits, n + 1), dtype=index)
        self.n_zeros = np.empty(self.n_bits, dtype=index)
        position = np.arange(n, dtype=index)
        plane = self.rank
        for p, bit in enumerate(range(self.n_bits - 1, -1, -1)):
            one = (plane >> bit) & 1  # 0/1 arithmetic: ~2x faster than boolean masks
            np.cumsum(1 - one, out=self.zeros[p, 1:])
            self.n_zeros[p] = n_zeros = self.zeros[p, n]
            before = self.zeros[p, :n]
            # stable partition, zeros first: a 0 goes to its count of earlier zeros, a 1 after them all
            destination = before + one * (n_zeros + position - before - before)
            partitioned = np.empty_like(plane)
            partitioned[destination] = plane
            plane = partitioned

    def count_below(self, lo: np.ndarray, hi: np.ndarray, q: np.ndarray) -> np.ndarray:
        """``#{i in [lo, hi) : rank_i < q}`` per range (``0 <= q <= n``)."""
        index = self.zeros.dtype
        lo, hi, q = lo.astype(index), hi.astype(index), np.asarray(q).astype(index)  # copies: updated below
        everything = q >= (1 << self.n_bits)  # q = n = 2**bits: every member counts
        size = hi - lo
        count = np.zeros(lo.size, dtype=index)
        # in place, into buffers made once (measured: 59 -> 37 ms for 247k ranges of a 48k mesh)
        zero_lo, zero_hi, one, step = (np.empty_like(lo) for _ in range(4))
        for p, bit in enumerate(range(self.n_bits - 1, -1, -1)):
            zeros = self.zeros[p]
            np.take(zeros, lo, out=zero_lo)
            np.take(zeros, hi, out=zero_hi)
            np.right_shift(q, bit, out=one)
            one &= 1
            # q has a 1 here: every member with a 0 here is below q; follow the 1s, else the 0s
            np.subtract(zero_hi, zero_lo, out=step)
            step *= one
            count += step
            for bound, zero in ((lo, zero_lo), (hi, zero_hi)):  # zero + one * (n_zeros + bound - 2 zero)
                bound += self.n_zeros[p]
                bound -= zero
                bound -= zero
                bound *= one
                bound += zero
        return np.where(everything, size, count)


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
    if compiled.active(d.size, TAIL_KERNEL_MIN_VERTICES):  # numba is loaded: one pass, the same bits
        from ..compiled.tails import prefix_sums as compiled_prefix_sums

        return compiled_prefix_sums(np.ascontiguousarray(d, dtype=np.float64))
    neg, pos = d < 0, d > 0
    sq = d * d
    rows = np.stack([neg, np.where(neg, sq, 0.0), pos, np.where(pos, sq, 0.0)]).astype(float)
    out = np.zeros((rows.shape[0], d.size + 1))
    np.cumsum(rows, axis=1, out=out[:, 1:])
    return out


#: below this many members per vertex (all keys, one orientation), the tail counts compare the
#: members directly instead of building the :class:`RangeCounter` (same counts exactly)
DIRECT_COUNT_FACTOR = 4
#: with numba loaded, the compiled tail counts run from this size (they beat both numpy paths)
TAIL_KERNEL_MIN_VERTICES = 1000


def search_many(
    a: np.ndarray, x: np.ndarray, side: str = "left", order: np.ndarray | None = None
) -> np.ndarray:
    """``np.searchsorted(a, x, side)`` for many unsorted ``x``, the same positions, faster:
    ``x`` is searched in sorted order (``order``, its argsort, if known), so that the search
    walks ``a`` once instead of missing the cache at every step of every query."""
    if x.size < 1024:
        return np.searchsorted(a, x, side=side)
    if order is None:
        order = np.argsort(x)
    if compiled.active(a.size, TAIL_KERNEL_MIN_VERTICES) and np.isfinite(x[order[-1]]) \
            and np.isfinite(x[order[0]]):  # numba is loaded: one merge walk, the same positions
        from ..compiled.tails import search_in_order

        return search_in_order(a, x, order, side == "right")
    out = np.empty(x.size, dtype=np.intp)
    out[order] = np.searchsorted(a, x[order], side=side)
    return out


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


def tail_counts(
    prepared: SpoaPrepared,
    lo: np.ndarray,
    hi: np.ndarray,
    members: tuple[np.ndarray, np.ndarray] | None,
    tails: list[tuple[np.ndarray, np.ndarray]],
    thresholds: Sequence[float],
) -> list[list[np.ndarray]]:
    """Members of each range ``lo:hi`` (orientation 0's order) in the tails of eq 26, for every
    ``b`` of ``thresholds`` (outer list) and every tail ``(upper, σ)`` of ``tails`` (inner
    list, arrays per range): ``d_r > bσ`` where ``upper``, else ``d_r < −bσ``.

    ``members``: ``(range of each member, its d_r)``, to compare directly, or None to ask the
    range counter, all thresholds and tails in one query."""
    n = prepared.d_sorted[0].size
    if compiled.active(n, TAIL_KERNEL_MIN_VERTICES):  # numba is loaded: compare every member, compiled
        from ..compiled.tails import tail_counts as compiled_counts
        from ..compiled.tails import tail_pair_counts

        upper = np.concatenate([u for _ in thresholds for u, _s in tails])
        thr = np.concatenate([b * sigma for b in thresholds for _u, sigma in tails])
        repeat = len(thresholds) * len(tails)
        d = prepared.d_sorted[0]
        if repeat == 2:  # both tails of a range in one pass over its members
            U, T = upper.reshape(2, -1), thr.reshape(2, -1)
            counts = tail_pair_counts(d, lo, hi, U[0], T[0], U[1], T[1])
        else:
            counts = compiled_counts(d, np.tile(lo, repeat), np.tile(hi, repeat), upper, thr)
        return [list(per_threshold) for per_threshold in counts.reshape(len(thresholds), len(tails), -1)]
    if members is not None:
        rows, seg = members
        out = []
        for b in thresholds:
            per_tail = []
            for upper, sigma in tails:
                thr = b * sigma[rows]
                hit = np.where(upper[rows], seg > thr, seg < -thr)  # eq 26
                per_tail.append(np.bincount(rows, weights=hit, minlength=lo.size))
            out.append(per_tail)
        return out
    counter = prepared.counter
    upper = np.concatenate([u for _ in thresholds for u, _s in tails])
    thr = np.concatenate([b * sigma for b in thresholds for _u, sigma in tails])
    # upper: #(d_r > bσ) = N − #(d_r ≤ bσ); lower: #(d_r < −bσ)   (eq 26)
    q = np.empty(upper.size, dtype=np.intp)
    q[upper] = search_many(counter.values, thr[upper], side="right")
    q[~upper] = search_many(counter.values, -thr[~upper], side="left")
    repeat = len(thresholds) * len(tails)
    below = counter.count_below(np.tile(lo, repeat), np.tile(hi, repeat), q)
    counts = np.where(upper, np.tile(hi - lo, repeat) - below, below).reshape(len(thresholds), len(tails), -1)
    return [list(per_threshold) for per_threshold in counts]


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
