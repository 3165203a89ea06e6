"""SPOA: Sectional Principal Object Axis watermarking (Sec. 3, Appendix B).

The key cuts ``[0, π]`` into intervals ``Θ_m = [θ(m), θ(m) + t)`` labelled
``w_m ∈ {−1, +1}``, separated by unlabelled gaps of random length in ``(0, ε)``.  In
each labelled interval the distribution of ``d_r = r − H`` (eq 16) is reshaped on one
side: for ``w = +1`` (G1) vertices with ``d_r > b·σ_l`` are moved into ``(0, b·σ_l)``,
for ``w = −1`` (G2) vertices with ``d_r < −b·σ_r`` into ``(−b·σ_r, 0)`` (eq 17–20).
Detection measures the remaining tail shares (eq 26–27): about ``G(−b)`` on an
unmarked mesh (eq 28; in practice a mesh-dependent level, see METHOD notes in the
README) and near 0 on a marked one (eq 29).

Readings of the paper (README, "How meshmark reads the paper"):

* ``θ(1)`` is uniform in ``[0, t + ε)`` so that the whole range is used; ε is not given
  in the paper (default ``eps_deg = 0.7``, i.e. t/2).
* Moved vertices are placed at ``d_r = w·deposit·b·σ`` (``deposit = 0.5``: the middle of
  the target interval).  Moving ``r`` changes ``H`` of the neighbours, so the rule is
  re-applied, with the frame, ``H``, ``σ`` and the interval membership recomputed on
  the mesh being watermarked, until no labelled interval has a vertex left in its
  tail or ``max_iterations`` passes have run (the paper says "iterative"; a first
  prototype measured 15–30 passes).
* Intervals with fewer than ``min_interval_vertices`` vertices (near the poles) are
  skipped and counted, at embedding and at detection.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import compiled
from ..errors import ConfigError, InsufficientVerticesError
from ..frame import FRAME_KINDS
from ..keys import Key, key_streams
from ..mesh import Mesh
from ..rows import norms
from .base import EmbedReport, Scheme, register_scheme
from .common import cached_embedding_operator, cached_operator, make_report, radial_move, scheme_frame


class RangeCounter:
    """Counts ``#{i in [lo, hi) : d_i > τ}`` for many ranges at once, exactly.

    ``d`` is in θ order.  Its ranks are stored sorted within blocks of ``B`` positions
    (``B`` a power of two), so a range costs a branch-free binary search of ``log2 B``
    steps per whole block plus ≤ 2B comparisons at its ends, instead of one comparison
    per member: scoring hundreds of keys stays cheap.
    """

    def __init__(self, d: np.ndarray, weights: np.ndarray | None = None) -> None:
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
        blocks = padded.reshape(n_blocks, self.block)
        self.weights = None
        if weights is None:
            self.block_sorted = np.sort(blocks, axis=1).ravel()
        else:  # also the cumulative weight of the first k sorted members of each block
            by_block = np.argsort(blocks, axis=1)
            self.block_sorted = np.take_along_axis(blocks, by_block, axis=1).ravel()
            w = np.zeros(n_blocks * self.block)
            w[:n] = weights
            w = np.take_along_axis(w.reshape(n_blocks, self.block), by_block, axis=1)
            self.weights = np.asarray(weights, dtype=np.float64)
            self.block_cumulative = np.zeros((n_blocks, self.block + 1))
            np.cumsum(w, axis=1, out=self.block_cumulative[:, 1:])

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

    def count_below(
        self, lo: np.ndarray, hi: np.ndarray, q: np.ndarray, weighted: bool = False
    ) -> np.ndarray:
        """``#{i in [lo, hi) : rank_i < q}`` per range; with ``weighted``, the sum of those
        members' weights instead."""
        B = self.block
        first = -(-lo // B)  # first whole block
        last = hi // B  # one past the last whole block
        whole = np.maximum(last - first, 0)
        out = np.zeros(lo.size, dtype=np.float64 if weighted else np.int64)
        n_whole = int(whole.sum())
        if n_whole:
            rows = np.repeat(np.arange(lo.size), whole)
            blocks = np.repeat(first - np.cumsum(whole) + whole, whole) + np.arange(n_whole)
            found = self._count_in_blocks(blocks, q[rows])
            if weighted:
                found = self.block_cumulative.ravel()[blocks * (B + 1) + found]
            out = out + np.bincount(rows, weights=found, minlength=lo.size)
            if not weighted:
                out = out.astype(np.int64)
        # ends: [lo, first·B) and [last·B, hi), or all of [lo, hi) inside one block
        inside = whole == 0
        head_end = np.where(inside, hi, np.minimum(first * B, hi))
        tail_start = np.where(inside, hi, last * B)
        for start, stop in ((lo, head_end), (tail_start, hi)):
            size = np.maximum(stop - start, 0)
            total = int(size.sum())
            if total:
                rows, members = _range_members(start, size)
                hit = self.rank[members] < q[rows]
                if weighted:
                    out = out + np.bincount(rows, weights=hit * self.weights[members], minlength=lo.size)
                else:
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
    #: cumulative sums (:func:`_prefix_sums`) in orientation 0's order; orientation 1 reads
    #: them over the mirrored range
    prefix: np.ndarray
    n_valid: int
    n_unused: int
    name: str
    #: vertex weights in θ order (``interval_weights="area"``), else None (counts)
    weights_sorted: tuple[np.ndarray, np.ndarray] | None = None
    _counter: RangeCounter | None = field(default=None, repr=False)

    @property
    def counter(self) -> RangeCounter:
        """Block-sorted range counter of orientation 0, built on first use."""
        if self._counter is None:
            w = None if self.weights_sorted is None else self.weights_sorted[0]
            self._counter = RangeCounter(self.d_sorted[0], w)
        return self._counter


def _prefix_sums(d: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Cumulative rows (length n+1): count and sum of squares of negative d, the same for
    positive d; with weights also the weight of negative, positive and all members, and
    the squares weighted."""
    neg, pos = d < 0, d > 0
    sq = d * d if weights is None else weights * d * d
    rows = [neg, np.where(neg, sq, 0.0), pos, np.where(pos, sq, 0.0)]
    if weights is not None:
        rows += [np.where(neg, weights, 0.0), np.where(pos, weights, 0.0), weights]
    rows = np.stack(rows).astype(float)
    out = np.zeros((rows.shape[0], d.size + 1))
    np.cumsum(rows, axis=1, out=out[:, 1:])
    return out


#: below this many members per vertex (all keys, one orientation), ``ratios`` compares the
#: members directly instead of building the :class:`RangeCounter` (same counts exactly)
DIRECT_COUNT_FACTOR = 4


def _range_members(lo: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``lo[i] … lo[i] + size[i] − 1`` of all ranges in one array, and each one's range."""
    rows = np.repeat(np.arange(lo.size), size)
    members = np.repeat(lo - np.cumsum(size) + size, size) + np.arange(int(size.sum()))
    return rows, members


def _in_prefix_order(lo: np.ndarray, hi: np.ndarray, n: int, orientation: int):
    """Ranges of orientation ``orientation`` as ranges of orientation 0 (its reversal)."""
    return (lo, hi) if orientation == 0 else (n - hi, n - lo)


def _tail_count(prepared, orientation: int, lo: np.ndarray, hi: np.ndarray, mass: np.ndarray, members,
                tail: tuple, b: float) -> np.ndarray:
    """Members (or their weight) of each range ``lo:hi`` of ``orientation`` in a tail of eq 26:
    ``d_r > bσ`` where ``upper``, else ``d_r < −bσ``; ``tail = (upper, σ)`` per range.
    ``members``: ``(rows, d_r, upper, σ)`` of every member, to compare directly, or None to
    ask the range counter."""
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
    below = counter.count_below(*_in_prefix_order(lo, hi, counter.n, orientation), q,
                                weighted=prepared.weights_sorted is not None)
    return np.where(upper, mass - below, below)


def _side_sigmas(n_neg, ss_neg, n_pos, ss_pos, w_neg=None, w_pos=None):
    """One-sided deviations, eq 17–18; weighted: the weighted mean square times n/(n−1)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        if w_neg is None:
            return np.sqrt(ss_neg / (n_neg - 1)), np.sqrt(ss_pos / (n_pos - 1))  # eq 17, 18
        return (np.sqrt(ss_neg / w_neg * n_neg / (n_neg - 1)),
                np.sqrt(ss_pos / w_pos * n_pos / (n_pos - 1)))


class _SideSums:
    """Per-interval counts and sums of squares of negative and positive ``d_r``, kept up
    to date as a few members change (eq 17–18); with vertex weights also the weight of
    each side, and the squares weighted."""

    def __init__(self, interval: np.ndarray, d: np.ndarray, n_intervals: int,
                 weights: np.ndarray | None = None) -> None:
        self.n = n_intervals
        self.weighted = weights is not None
        # one slot per (interval, sign of d): negative, zero, positive
        slot = 3 * interval + 1 + np.sign(d).astype(np.int64)
        sq = d * d if weights is None else weights * d * d
        size = 3 * n_intervals
        count = np.bincount(slot, minlength=size).reshape(n_intervals, 3).T
        squares = np.bincount(slot, weights=sq, minlength=size).reshape(n_intervals, 3).T
        rows = [count[0], squares[0], count[2], squares[2]]
        if weights is not None:
            mass = np.bincount(slot, weights=weights, minlength=size).reshape(n_intervals, 3).T
            rows += [mass[0], mass[2]]
        self.values = np.array(rows, dtype=np.float64)

    def replace(self, interval: np.ndarray, old: np.ndarray, new: np.ndarray,
                weights: np.ndarray | None = None) -> None:
        """Members ``interval`` changed their ``d_r`` from ``old`` to ``new``."""
        neg_new, pos_new, neg_old, pos_old = new < 0, new > 0, old < 0, old > 0
        if weights is None:
            sq_new, sq_old = new * new, old * old
        else:
            sq_new, sq_old = weights * new * new, weights * old * old
        rows = [
            neg_new.astype(float) - neg_old,
            np.where(neg_new, sq_new, 0.0) - np.where(neg_old, sq_old, 0.0),
            pos_new.astype(float) - pos_old,
            np.where(pos_new, sq_new, 0.0) - np.where(pos_old, sq_old, 0.0),
        ]
        if weights is not None:
            rows += [np.where(neg_new, weights, 0.0) - np.where(neg_old, weights, 0.0),
                     np.where(pos_new, weights, 0.0) - np.where(pos_old, weights, 0.0)]
        for row, values in enumerate(rows):
            self.values[row] += np.bincount(interval, weights=values, minlength=self.n)

    def sigmas(self) -> tuple[np.ndarray, np.ndarray]:
        v = self.values
        n_neg, n_pos = np.rint(v[0]), np.rint(v[2])
        ss_neg, ss_pos = np.maximum(v[1], 0), np.maximum(v[3], 0)
        if not self.weighted:
            return _side_sigmas(n_neg, ss_neg, n_pos, ss_pos)
        return _side_sigmas(n_neg, ss_neg, n_pos, ss_pos, v[4], v[5])


@dataclass
class _CutState:
    """One round of SPOA's cut passes: the mesh being marked (``V`` is moved in place) and
    its labelled members grouped by interval (``idx``; ``position`` maps a vertex to its
    member slot, −1 for none), with their ``d_r`` (eq 16), ``value = d_r·w_j`` and side sums."""

    V: np.ndarray
    anchor: np.ndarray
    frame: object
    r: np.ndarray
    H: np.ndarray
    idx: np.ndarray
    position: np.ndarray
    j: np.ndarray
    wj: np.ndarray
    d: np.ndarray
    value: np.ndarray
    sums: _SideSums
    weights: np.ndarray | None
    w: np.ndarray
    b: float
    deposit: float
    margin: float
    linear: bool


def _tail_limits(s_l: np.ndarray, s_r: np.ndarray, w: np.ndarray, b: float, margin: float):
    """Per interval: ``b·σ`` of the side that bounds the tail (eq 19–20: σ_l for ``w = +1``,
    σ_r for ``w = −1``) and the limit that embedding clears, ``margin·b·σ``."""
    thr = b * np.where(w > 0, s_l, s_r)
    return thr, (thr if margin == 1 else margin * thr)


#: the cut passes scan only members whose value exceeds this fraction of their interval's
#: limit ``margin·b·σ`` as it was when the candidates were listed (list again when a limit falls
#: below it): the tail is then the same, and a pass no longer reads every member
CANDIDATE_FRACTION = 0.75


def _cut_passes(s: _CutState, op, max_passes: int):
    """G1/G2 (eq 19–20) re-applied with ``H`` and σ recomputed until no member is in its tail
    or ``max_passes`` ran.  Returns ``(passes, moved per pass, s_l, s_r)`` (σ of the last pass)."""
    is_member = s.position >= 0
    n = s.V.shape[0]
    history: list[int] = []
    floor = None
    for _ in range(max_passes):
        s_l, s_r = s.sums.sigmas()
        thr, limit = _tail_limits(s_l, s_r, s.w, s.b, s.margin)
        if floor is None or np.any(limit < floor):
            # a member below its floor can reach its tail only if its d changes: those are
            # checked again below; NaN limits (no tail) list the whole interval
            floor = np.where(np.isnan(limit), -np.inf, CANDIDATE_FRACTION * limit)
            candidates = np.flatnonzero(s.value > floor[s.j])
            listed = np.zeros(s.value.size, dtype=bool)
            listed[candidates] = True
        tail = candidates[s.value[candidates] > limit[s.j[candidates]]]
        tail.sort()  # member order, as a scan of every member gives it
        move = s.idx[tail]
        history.append(int(move.size))
        if move.size == 0:
            break
        target = s.H[move] + s.wj[tail] * s.deposit * thr[s.j[tail]]  # land inside (0, bσ)
        radial_move(s.V, move, target, s.anchor, s.frame)
        r_new = norms(s.V[move] - s.frame.centre)
        delta = r_new - s.r[move]
        s.r[move] = r_new
        s.H, touched = op.update(s.H, None if s.linear else s.V - s.frame.centre, move, delta)
        if move.size + touched.size < n // 32:
            changed = np.unique(np.concatenate((move, touched)))
            changed = changed[is_member[changed]]
        else:
            flag = np.zeros(n, dtype=bool)
            flag[move] = True
            flag[touched] = True
            changed = np.flatnonzero(flag & is_member)
        where = s.position[changed]
        new = s.r[changed] - s.H[changed]  # eq 16
        s.sums.replace(s.j[where], s.d[where], new, None if s.weights is None else s.weights[where])
        s.d[where] = new
        s.value[where] = value = new * s.wj[where]
        rising = where[(value > floor[s.j[where]]) & ~listed[where]]
        if rising.size:
            listed[rising] = True
            candidates = np.concatenate((candidates, rising))
    return len(history), history, s_l, s_r


def _compiled_cut_passes(s: _CutState, op, max_passes: int):
    """:func:`_cut_passes` compiled (:mod:`._cut_kernel`): the same watermark bit for bit."""
    from ._cut_kernel import cut_passes

    Wt = op.radial_weights_t
    history = np.zeros(max(max_passes, 1), dtype=np.int64)
    weighted = s.weights is not None
    passes, s_l, s_r = cut_passes(
        s.V, np.ascontiguousarray(s.anchor, dtype=np.float64),
        np.ascontiguousarray(s.frame.centre, dtype=np.float64), s.r, s.H, s.idx, s.position, s.j,
        s.wj, s.d, s.value, s.sums.values, s.weights if weighted else np.zeros(0), weighted,
        s.w, float(s.b), float(s.deposit), float(s.margin), Wt.indptr, Wt.indices, Wt.data,
        int(max_passes), history,
    )
    return int(passes), history[:passes].tolist(), s_l, s_r


#: ``count``: the paper's tail shares N(I_r)/N(I); ``area``: shares of surface (beyond the paper)
INTERVAL_WEIGHTS = ("count", "area")


@register_scheme("spoa")
class SPOA(Scheme):
    """SPOA scheme of Zafeiriou et al. 2005, Sec. 3.

    Parameters
    ----------
    t_deg : float
        Interval length ``t`` in degrees (paper: 1.4).
    b : float
        Tail threshold in units of the one-sided deviation (paper: 0.6).
    eps_deg : float
        Upper bound ``ε`` of the random gaps, degrees (not given in the paper).
    operator : str
        Neighbourhood operator ``H`` (``mean`` eq 11, ``median``, ``knn``, ``quadric``
        eq 15, ``bezier`` eq 14 — the paper's Table 2 used eq 14).
    operator_params : dict, optional
    max_iterations : int
        Limit of embedding passes.
    deposit : float in (0, 1)
        Where a moved vertex lands, as a fraction of ``b·σ``.
    min_interval_vertices : int
        Intervals with fewer vertices are skipped.
    frame : {"vertex", "area", "volume"}
        ``"vertex"`` is the paper's; the others are beyond the paper.
    min_eigengap : float
        See :func:`meshmark.frame.canonical_frame`.
    interval_weights : {"count", "area"}
        ``"count"`` is the paper's: tail shares and σ count vertices (eq 17–18, 26).
        ``"area"`` (beyond the paper) weights each vertex by its one-third ring area, so
        that shares measure surface rather than sampling.
    margin : float in (deposit, 1]
        Embedding clears ``d_r`` beyond ``margin·b·σ`` instead of ``b·σ`` (1 = the paper;
        below 1, beyond the paper: a safety band below the detection threshold that an
        attack must cross before the tail regrows).  Detection is unchanged.

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = data.load("bunny-small")
    >>> scheme = SPOA()
    >>> marked, report = scheme.embed(mesh, "alice")
    >>> report.ratio < 0.05
    True
    >>> float(scheme.ratios(scheme.prepare(marked), ["alice"])[0]) < 0.05
    True
    """

    higher_is_marked = False

    def __init__(
        self,
        t_deg: float = 1.4,
        b: float = 0.6,
        eps_deg: float = 0.7,
        operator: str = "mean",
        operator_params: dict | None = None,
        max_iterations: int = 60,
        deposit: float = 0.5,
        min_interval_vertices: int = 8,
        frame: str = "vertex",
        min_eigengap: float = 1e-3,
        interval_weights: str = "count",
        margin: float = 1.0,
    ) -> None:
        if not 0 < t_deg < 90:
            raise ConfigError(f"spoa: t_deg must be in (0, 90) degrees, got {t_deg!r}")
        if not b > 0:
            raise ConfigError(f"spoa: b must be positive, got {b!r}")
        if not 0 < eps_deg <= 90:
            raise ConfigError(f"spoa: eps_deg must be in (0, 90] degrees, got {eps_deg!r}")
        if not 0 < deposit < 1:
            raise ConfigError(f"spoa: deposit must be in (0, 1), got {deposit!r}")
        if not deposit < margin <= 1:
            raise ConfigError(f"spoa: margin must be in (deposit, 1] = ({deposit}, 1], got {margin!r}")
        if int(max_iterations) < 1:
            raise ConfigError(f"spoa: max_iterations must be >= 1, got {max_iterations!r}")
        if int(min_interval_vertices) < 3:
            raise ConfigError(f"spoa: min_interval_vertices must be >= 3, got {min_interval_vertices!r}")
        if frame not in FRAME_KINDS:
            raise ConfigError(f"spoa: frame must be one of {', '.join(FRAME_KINDS)}, got {frame!r}")
        if interval_weights not in INTERVAL_WEIGHTS:
            choices = ", ".join(INTERVAL_WEIGHTS)
            raise ConfigError(f"spoa: interval_weights must be one of {choices}, got {interval_weights!r}")
        self.t = math.radians(float(t_deg))
        self.eps = math.radians(float(eps_deg))
        self._params = {
            "t_deg": float(t_deg),
            "b": float(b),
            "eps_deg": float(eps_deg),
            "operator": str(operator),
            "operator_params": dict(operator_params or {}),
            "max_iterations": int(max_iterations),
            "deposit": float(deposit),
            "min_interval_vertices": int(min_interval_vertices),
            "frame": frame,
            "min_eigengap": float(min_eigengap),
            "interval_weights": interval_weights,
            "margin": float(margin),
        }

    # ---- key -> intervals ------------------------------------------------------------
    def intervals(self, key: Key) -> tuple[np.ndarray, np.ndarray]:
        """Start angles (radians) and labels ``w_m`` of the key's labelled intervals (App. B).

        Cached per scheme instance (the reference keys recur on every suspect mesh).
        """
        cache = self.__dict__.setdefault("_interval_cache", {})
        found = cache.get(key)
        if found is None:
            if len(cache) > 4096:
                cache.clear()
            found = cache[key] = self._draw_intervals(key)
        return found

    def _draw_intervals(self, key: Key) -> tuple[np.ndarray, np.ndarray]:
        positions, labels = key_streams(self.name, key)
        count = int(math.ceil(math.pi / self.t)) + 2
        u = positions.uniform(count)
        first = u[0] * (self.t + self.eps)  # θ(1) uniform in [0, t + ε)
        gaps = u[1:] * self.eps  # θ_1(m) in (0, ε)
        starts = first + np.concatenate([[0.0], np.cumsum(self.t + gaps)])
        w = labels.signs(count).astype(np.float64)
        keep = starts < math.pi
        return starts[keep], w[keep]

    # ---- per-mesh state ----------------------------------------------------------------
    def _frame(self, vertices: np.ndarray, faces: np.ndarray, name: str):
        return scheme_frame(self, vertices, faces, name)

    def _operator(self, mesh: Mesh):
        return cached_operator(self, mesh)

    def _relinearised(self, mesh: Mesh, V: np.ndarray, frame, op):
        """``op`` for the next embedding round: the same object for an operator linear in ``r``,
        else the operator's weights found anew at the vertices ``V`` (relative to ``frame``)."""
        base = self._operator(mesh)
        return base.linearised(V - frame.centre) if base.linearises else op

    def _embedding_operator(self, mesh: Mesh, frame):
        """The operator embedding uses: linear in ``r``, its weights found on ``mesh`` (eq 14's
        patch weights, :meth:`~meshmark.operators.NeighbourhoodOperator.linearised`)."""
        return cached_embedding_operator(self, mesh, frame.centre)

    def prepare(self, mesh: Mesh) -> SpoaPrepared:
        return self._prepare_with(mesh, self._operator(mesh))

    def _prepare_with(self, mesh: Mesh, op) -> SpoaPrepared:
        frame = self._frame(mesh.vertices, mesh.faces, mesh.name)
        r, theta = frame.polar(mesh.vertices)
        d = r - op(mesh.vertices - frame.centre)  # eq 16
        weights = self._vertex_weights(mesh.vertices, mesh.faces)
        return self._prepared_from(theta, d, op.valid, mesh.name, weights)

    def _vertex_weights(self, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray | None:
        """None for the paper's counts; else one-third ring areas scaled to mean 1 (scale-free)."""
        if self._params["interval_weights"] == "count":
            return None
        from ..ball_operators import vertex_areas

        area = vertex_areas(vertices, faces)
        mean = area[area > 0].mean() if np.any(area > 0) else 1.0
        return area / mean

    @staticmethod
    def _prepared_from(
        theta: np.ndarray, d: np.ndarray, valid: np.ndarray, name: str, weights: np.ndarray | None = None
    ) -> SpoaPrepared:
        valid = valid & np.isfinite(d) & np.isfinite(theta)
        if weights is not None:
            valid &= weights > 0
        th, dv = theta[valid], d[valid]
        order = np.argsort(th)  # ties in θ always fall in the same interval
        th, dv = th[order], dv[order]
        flipped_t, flipped_d = (math.pi - th)[::-1].copy(), dv[::-1].copy()  # Sec. 3.3: −z
        w_sorted = None
        if weights is not None:
            w = weights[valid][order]
            w_sorted = (w, w[::-1].copy())
        return SpoaPrepared(
            theta_sorted=(th, flipped_t),
            d_sorted=(dv, flipped_d),
            prefix=_prefix_sums(dv, None if w_sorted is None else w_sorted[0]),
            n_valid=int(valid.sum()),
            n_unused=int((~valid).sum()),
            name=name,
            weights_sorted=w_sorted,
        )

    def info(self, prepared: SpoaPrepared) -> dict:
        return {"n_valid": prepared.n_valid, "n_unused": prepared.n_unused}

    # ---- detection (eq 26-27), vectorised over keys ------------------------------------
    def _interval_stats(self, theta: np.ndarray, prefix: np.ndarray, starts: np.ndarray, orientation: int):
        lo = np.searchsorted(theta, starts, side="left")
        hi = np.searchsorted(theta, starts + self.t, side="left")
        lo_p, hi_p = _in_prefix_order(lo, hi, theta.size, orientation)
        n_neg, n_pos, ss_neg, ss_pos, s_l, s_r = self._side_stats(prefix, lo_p, hi_p)
        return lo, hi, n_neg, n_pos, s_l, s_r

    @staticmethod
    def _side_stats(prefix: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        n_neg = prefix[0, hi] - prefix[0, lo]
        n_pos = prefix[2, hi] - prefix[2, lo]
        ss_neg, ss_pos = prefix[1, hi] - prefix[1, lo], prefix[3, hi] - prefix[3, lo]
        if prefix.shape[0] == 4:
            sigma_l, sigma_r = _side_sigmas(n_neg, ss_neg, n_pos, ss_pos)  # eq 17, 18
        else:  # weighted (interval_weights="area")
            sigma_l, sigma_r = _side_sigmas(n_neg, ss_neg, n_pos, ss_pos,
                                            prefix[4, hi] - prefix[4, lo], prefix[5, hi] - prefix[5, lo])
        return n_neg, n_pos, ss_neg, ss_pos, sigma_l, sigma_r

    @staticmethod
    def _interval_mass(prefix: np.ndarray, lo: np.ndarray, hi: np.ndarray, orientation: int) -> np.ndarray:
        """Members per interval, or their total weight when weighted."""
        if prefix.shape[0] == 4:
            return (hi - lo).astype(float)
        lo, hi = _in_prefix_order(lo, hi, prefix.shape[1] - 1, orientation)
        return prefix[6, hi] - prefix[6, lo]

    def _usable(self, count, n_neg, n_pos, w):
        side = np.where(w > 0, n_neg, n_pos)
        return (count >= self._params["min_interval_vertices"]) & (side >= 2)

    def interval_ratios(self, prepared: SpoaPrepared, key: Key, orientation: int = 0):
        """Per-interval ratios ``d(Θ_j)`` (eq 26) of one key; NaN for skipped intervals."""
        starts, w = self.intervals(key)
        theta, d, prefix = (
            prepared.theta_sorted[orientation], prepared.d_sorted[orientation],
            prepared.prefix,
        )
        lo, hi, n_neg, n_pos, s_l, s_r = self._interval_stats(theta, prefix, starts, orientation)
        out = np.full(starts.size, np.nan)
        b = self._params["b"]
        use = np.flatnonzero(self._usable(hi - lo, n_neg, n_pos, w))
        size = hi[use] - lo[use]
        rows, members = _range_members(lo[use], size)
        thr = np.where(w[use] > 0, b * s_l[use], -b * s_r[use])
        seg, limit, plus = d[members], thr[rows], w[use][rows] > 0
        tail = np.where(plus, seg > limit, seg < limit)  # eq 26: d_r > bσ_l, or d_r < −bσ_r
        if prepared.weights_sorted is None:
            out[use] = np.bincount(rows, weights=tail, minlength=use.size) / size
        else:
            mass = self._interval_mass(prefix, lo[use], hi[use], orientation)
            weights = prepared.weights_sorted[orientation][members]
            out[use] = np.bincount(rows, weights=tail * weights, minlength=use.size) / mass
        return out

    def _concatenated_intervals(self, keys: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The intervals of many keys in one array: starts, labels and the key of each."""
        per_key = [self.intervals(k) for k in keys]
        starts = np.concatenate([s for s, _ in per_key])
        w = np.concatenate([x for _, x in per_key])
        return starts, w, np.repeat(np.arange(len(keys)), [s.size for s, _ in per_key])

    def ratios_by_orientation(self, prepared: SpoaPrepared, keys: Sequence[Key]) -> np.ndarray:
        return self._tail_ratios(prepared, keys, (self._params["b"],))[0]

    def _tail_ratios(
        self, prepared: SpoaPrepared, keys: Sequence[Key], thresholds: Sequence[float], contrast: bool = False
    ) -> np.ndarray:
        """``D_w`` (eq 26–27) of each key and orientation with each ``b`` of ``thresholds``,
        shape (len(thresholds), len(keys), 2); the intervals' statistics are read once.

        ``contrast`` (beyond the paper): per interval, the labelled tail's share minus the
        opposite tail's, the members of the other side beyond ``b`` times the labelled side's
        deviation (``d_r < −bσ_r`` where eq 26 counts ``d_r > bσ_l``, and the reverse), over the
        intervals whose two sides both have a deviation."""
        keys = list(keys)
        starts, w, key_of = self._concatenated_intervals(keys)
        out = np.full((len(thresholds), len(keys), 2), np.nan)
        weighted = prepared.weights_sorted is not None
        for o in (0, 1):
            theta, prefix = prepared.theta_sorted[o], prepared.prefix
            lo, hi, n_neg, n_pos, s_l, s_r = self._interval_stats(theta, prefix, starts, o)
            count = hi - lo
            use = self._usable(count, n_neg, n_pos, w)
            if contrast:
                use &= (n_neg >= 2) & (n_pos >= 2)
            lo_u, hi_u, cnt_u = lo[use], hi[use], count[use]
            plus = w[use] > 0
            # (upper tail?, the deviation that bounds it): the labelled tail (eq 26), then the opposite
            tails = [(plus, np.where(w > 0, s_l, s_r)[use])]
            if contrast:
                tails.append((~plus, np.where(w > 0, s_r, s_l)[use]))
            mass = self._interval_mass(prefix, lo_u, hi_u, o) if weighted else cnt_u
            k_use = key_of[use]
            n_int = np.bincount(k_use, minlength=len(keys))
            direct = (not weighted and prepared._counter is None
                      and cnt_u.sum() * len(thresholds) * len(tails) <= DIRECT_COUNT_FACTOR * theta.size)
            members = [None] * len(tails)
            if direct:  # few keys: compare each member, cheaper than building the range counter
                rows, positions = _range_members(lo_u, cnt_u)
                seg = prepared.d_sorted[o][positions]
                members = [(rows, seg, upper[rows], sigma[rows]) for upper, sigma in tails]
            for t, b in enumerate(thresholds):
                tail = _tail_count(prepared, o, lo_u, hi_u, mass, members[0], tails[0], b)
                if contrast:
                    tail = tail - _tail_count(prepared, o, lo_u, hi_u, mass, members[1], tails[1], b)
                ratio = tail / mass  # eq 26 (shares of weight when weighted)
                with np.errstate(invalid="ignore", divide="ignore"):
                    out[t, :, o] = np.bincount(k_use, weights=ratio, minlength=len(keys)) / n_int  # eq 27
        return out

    # ---- embedding (eq 20, G1/G2) -------------------------------------------------------
    def embed(self, mesh: Mesh, key: Key) -> tuple[Mesh, EmbedReport]:
        started = time.perf_counter()
        p = self._params
        b, deposit, margin = p["b"], p["deposit"], p["margin"]
        starts, w = self.intervals(key)
        fast = compiled.wanted(mesh.n_vertices)  # first: it may load numba for the operator too
        V = mesh.vertices.copy()
        F = mesh.faces
        frame = self._frame(V, F, mesh.name)
        anchor = frame.centre
        op = self._embedding_operator(mesh, frame)
        linear = op.radial_weights_t is not None  # H = W r: the points themselves are not needed
        # compiled passes for operators linear in r, i.e. with W (the same watermark)
        run = _compiled_cut_passes if fast and linear else _cut_passes
        converged = False
        history: list[int] = []
        passes = 0
        # Outer rounds: the frame and the interval membership of the mesh being marked.
        # Inner passes: G1/G2 re-applied with H and σ recomputed, membership frozen.
        while passes < p["max_iterations"]:
            r, theta, H, vertex_weights, valid, member = self._members(V, F, frame, op, starts, w)
            idx = np.flatnonzero(member >= 0)
            j = member[idx]
            wj = w[j]
            d = r[idx] - H[idx]  # eq 16
            value = d * wj  # > bσ exactly in the tail: G1 d_r > bσ_l, G2 d_r < −bσ_r
            member_weights = None if vertex_weights is None else vertex_weights[idx]
            # per interval, members come in vertex order both here and grouped below, so the
            # sums (and σ) are the same bits either way
            sums = _SideSums(j, d, starts.size, member_weights)
            s_l, s_r = sums.sigmas()
            _, limit = _tail_limits(s_l, s_r, w, b, margin)
            if not np.any(value > limit[j]):
                # clean on a fresh frame and membership: a pass that moves nothing
                passes += 1
                history.append(0)
                converged = True
                break
            label = j.astype(np.int16) if starts.size < np.iinfo(np.int16).max else j
            order = np.argsort(label, kind="stable")  # 16-bit ints: numpy's radix sort
            idx, j, wj, d, value = idx[order], j[order], wj[order], d[order], value[order]
            if member_weights is not None:
                member_weights = member_weights[order]
            position = np.full(V.shape[0], -1)
            position[idx] = np.arange(idx.size)
            state = _CutState(V, anchor, frame, r, H, idx, position, j, wj, d, value, sums,
                              member_weights, w, b, deposit, margin, linear)
            n_run, moved, s_l, s_r = run(state, op, p["max_iterations"] - passes)
            passes += n_run
            history.extend(moved)
            H = state.H
            frame = self._frame(V, F, mesh.name)
            # an operator that is not linear in r is linearised again at the moved vertices, so
            # that the next round (and its convergence test) reads the marked mesh as detection will
            op = self._relinearised(mesh, V, frame, op)
        if not converged:  # the passes ran out: read the marked mesh in its own frame, as detection does
            r, theta, H, vertex_weights, valid, member = self._members(V, F, frame, op, starts, w)
            inside = np.flatnonzero(member >= 0)
            j, d = member[inside], r[inside] - H[inside]  # eq 16
            wj = w[j]
            member_weights = None if vertex_weights is None else vertex_weights[inside]
            s_l, s_r = _SideSums(j, d, starts.size, member_weights).sigmas()
        # nothing moved since this frame, r, θ, H, membership and σ
        used = valid & np.isfinite(r - H) & np.isfinite(theta)  # eq 16
        per_interval = self._member_ratios(j, d, wj, s_l, s_r, starts.size, member_weights)
        n_unused = int((~used).sum())
        marked = mesh.with_vertices(V, note=f"spoa watermark ({passes} passes)")
        details = {
            **self._interval_details(mesh, per_interval),  # raises if too few intervals were scored
            "moved_per_pass": history,
            "unused_vertices": n_unused,
        }
        ratio = float(np.nanmean(per_interval))
        report = make_report(
            self, mesh, marked, iterations=passes, ratio=ratio, converged=converged,
            centre=anchor, details=details,
        )
        if linear and not fast:
            compiled.record_numpy(mesh.n_vertices, time.perf_counter() - started)
        return marked, report

    def _members(self, V: np.ndarray, F: np.ndarray, frame, op, starts: np.ndarray, w: np.ndarray):
        """``r``, θ, ``H``, vertex weights (None: the paper's counts), the valid vertices and each
        vertex's labelled interval (−1: none) of a mesh being marked, in ``frame``."""
        r, theta = frame.polar(V)
        H = op.with_radii(V - frame.centre if op.uses_points else None, r)
        vertex_weights = self._vertex_weights(V, F)
        valid = op.valid if vertex_weights is None else op.valid & (vertex_weights > 0)
        member = self._membership(theta, r - H, valid, starts, w)  # eq 16 inside
        return r, theta, H, vertex_weights, valid, member

    def _interval_details(self, mesh: Mesh, per_interval: np.ndarray) -> dict:
        """Embed-report facts about the key's intervals on the marked mesh; raises if fewer
        than 4 intervals could be scored."""
        p = self._params
        n_usable = int(np.isfinite(per_interval).sum())
        if n_usable < 4:
            raise InsufficientVerticesError(
                f"{mesh.name}: only {n_usable} of {per_interval.size} SPOA intervals have "
                f"{p['min_interval_vertices']} or more vertices; the mesh is too small for "
                f"t_deg={p['t_deg']} (use a larger t_deg or a denser mesh)"
            )
        return {
            "intervals": int(per_interval.size),
            "intervals_scored": n_usable,
            "intervals_skipped": int(per_interval.size - n_usable),
            "interval_ratios": [None if not np.isfinite(x) else float(x) for x in per_interval],
        }

    def _member_ratios(self, j, d, wj, s_l, s_r, n_intervals, weights=None) -> np.ndarray:
        """Per-interval ratios (eq 26) from the embedding's members grouped by interval:
        what :meth:`interval_ratios` reads on the marked mesh, without re-sorting it."""
        b = self._params["b"]
        tail = (d * wj) > np.where(wj > 0, b * s_l[j], b * s_r[j])  # eq 26
        mass = np.ones(j.size) if weights is None else weights
        total = np.bincount(j, weights=mass, minlength=n_intervals)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.bincount(j, weights=tail * mass, minlength=n_intervals) / total
        out[np.bincount(j, minlength=n_intervals) == 0] = np.nan  # skipped intervals
        return out

    def _interval_lookup(self, starts: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """``searchsorted(starts, θ, "right") − 1`` through a table of cells of width t.

        Starts are more than ``t`` apart, so a cell holds at most one start and the
        answer is the table's entry or the next one (~5x faster than searchsorted).
        """
        return self._interval_rows(starts, theta)[0] - 1

    def _interval_rows(self, starts: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_interval_lookup` plus one, as rows of ``bounds`` (:meth:`_interval_bounds`),
        returned too."""
        table, bounds = self._interval_bounds(starts)
        cell = (theta / self.t).astype(table.dtype)
        np.minimum(cell, table.size - 1, out=cell)
        row = table[cell]
        row += bounds[row + 1] <= theta
        return row, bounds

    def _interval_bounds(self, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What θ is looked up in: per cell edge ``k·t`` the row of the last start at or before it
        (0: none), and ``bounds``, the starts between −inf and +inf (``bounds[row] = starts[row − 1]``)."""
        n_cells = int(math.pi / self.t) + 2
        edges = np.arange(n_cells + 1) * self.t
        kind = np.int32 if starts.size < np.iinfo(np.int32).max else np.int64  # 32 bits: less to move
        table = np.searchsorted(starts, edges, side="right").astype(kind)
        return table, np.concatenate(([-np.inf], starts, [np.inf]))

    def _membership(self, theta, d, valid, starts, w):
        """Interval index of each vertex: −1 outside labelled, usable intervals."""
        if compiled.active(theta.size):  # the same indices, in two passes over the vertices
            from ._cut_kernel import membership

            table, bounds = self._interval_bounds(starts)
            min_count = self._params["min_interval_vertices"]
            return membership(theta, d, valid, bounds, w, self.t, table, min_count)
        ok = valid & np.isfinite(theta) & np.isfinite(d)
        x = np.where(ok, theta, 0.0)
        row, bounds = self._interval_rows(starts, x)  # interval row − 1, if x is inside it
        ok &= x < bounds[row] + self.t
        row *= ok  # row 0: outside every interval
        # one bincount over (row, sign of d) slots: counts of negative, zero, positive d
        slot = 3 * row + 1
        slot += d > 0  # d is finite wherever ok (NaN elsewhere, where H is undefined: row 0)
        slot -= d < 0
        L = starts.size
        per_slot = np.bincount(slot, minlength=3 * (L + 1)).reshape(L + 1, 3)[1:]
        usable = self._usable(per_slot.sum(axis=1), per_slot[:, 0], per_slot[:, 2], w)
        return np.where(np.concatenate(([False], usable))[row], row - 1, -1).astype(np.int64, copy=False)
