"""SPOA's embedding passes (eq 16–20): G1/G2 move the tail vertices of each labelled interval
into ``(0, b·σ)``, and are re-applied with ``H`` and σ recomputed until no member is left in
its tail.

One round freezes the frame and the interval membership (:class:`CutState`); a pass moves the
members beyond ``b·σ`` and updates ``H`` of their neighbours in time proportional to those
neighbourhoods (the operator is linear in ``r``, or linearised).  The compiled twin
(:mod:`meshmark.compiled.cut`) runs the same arithmetic in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..rows import norms
from .common import radial_move
from .spoa_tails import side_sigmas


class SideSums:
    """Per-interval counts and sums of squares of negative and positive ``d_r``, kept up to date
    as a few members change (eq 17–18).

    Examples
    --------
    >>> sums = SideSums(np.array([0, 0, 0]), np.array([-1.0, -2.0, 3.0]), 1)
    >>> [float(x[0]) for x in sums.sigmas()]  # sqrt((1 + 4) / 1), sqrt(9 / 0)
    [2.23606797749979, inf]
    """

    def __init__(self, interval: np.ndarray, d: np.ndarray, n_intervals: int) -> None:
        self.n = n_intervals
        # one slot per (interval, sign of d): negative, zero, positive
        slot = 3 * interval + 1 + np.sign(d).astype(np.int64)
        size = 3 * n_intervals
        count = np.bincount(slot, minlength=size).reshape(n_intervals, 3).T
        squares = np.bincount(slot, weights=d * d, minlength=size).reshape(n_intervals, 3).T
        self.values = np.array([count[0], squares[0], count[2], squares[2]], dtype=np.float64)

    def replace(self, interval: np.ndarray, old: np.ndarray, new: np.ndarray) -> None:
        """Members ``interval`` changed their ``d_r`` from ``old`` to ``new``."""
        neg_new, pos_new, neg_old, pos_old = new < 0, new > 0, old < 0, old > 0
        sq_new, sq_old = new * new, old * old
        rows = [
            neg_new.astype(float) - neg_old,
            np.where(neg_new, sq_new, 0.0) - np.where(neg_old, sq_old, 0.0),
            pos_new.astype(float) - pos_old,
            np.where(pos_new, sq_new, 0.0) - np.where(pos_old, sq_old, 0.0),
        ]
        for row, values in enumerate(rows):
            self.values[row] += np.bincount(interval, weights=values, minlength=self.n)

    def sigmas(self) -> tuple[np.ndarray, np.ndarray]:
        """σ_l and σ_r of every interval (eq 17–18)."""
        v = self.values
        n_neg, n_pos = np.rint(v[0]), np.rint(v[2])
        ss_neg, ss_pos = np.maximum(v[1], 0), np.maximum(v[3], 0)
        return side_sigmas(n_neg, ss_neg, n_pos, ss_pos)


@dataclass
class CutState:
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
    sums: SideSums
    w: np.ndarray
    b: float
    deposit: float
    linear: bool


def tail_thresholds(s_l: np.ndarray, s_r: np.ndarray, w: np.ndarray, b: float) -> np.ndarray:
    """Per interval: ``b·σ`` of the side that bounds the tail (eq 19–20: σ_l for ``w = +1``,
    σ_r for ``w = −1``)."""
    return b * np.where(w > 0, s_l, s_r)


#: the cut passes scan only members whose value exceeds this fraction of their interval's
#: threshold ``b·σ`` as it was when the candidates were listed (list again when a threshold falls
#: below it): the tail is then the same, and a pass no longer reads every member
CANDIDATE_FRACTION = 0.75


def cut_passes(s: CutState, op, max_passes: int):
    """G1/G2 (eq 19–20) re-applied with ``H`` and σ recomputed until no member is in its tail
    or ``max_passes`` ran.  Returns ``(passes, moved per pass, s_l, s_r)`` (σ of the last pass)."""
    is_member = s.position >= 0
    n = s.V.shape[0]
    history: list[int] = []
    floor = None
    for _ in range(max_passes):
        s_l, s_r = s.sums.sigmas()
        thr = tail_thresholds(s_l, s_r, s.w, s.b)
        if floor is None or np.any(thr < floor):
            # a member below its floor can reach its tail only if its d changes: those are
            # checked again below; NaN thresholds (no tail) list the whole interval
            floor = np.where(np.isnan(thr), -np.inf, CANDIDATE_FRACTION * thr)
            candidates = np.flatnonzero(s.value > floor[s.j])
            listed = np.zeros(s.value.size, dtype=bool)
            listed[candidates] = True
        tail = candidates[s.value[candidates] > thr[s.j[candidates]]]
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
        s.sums.replace(s.j[where], s.d[where], new)
        s.d[where] = new
        s.value[where] = value = new * s.wj[where]
        rising = where[(value > floor[s.j[where]]) & ~listed[where]]
        if rising.size:
            listed[rising] = True
            candidates = np.concatenate((candidates, rising))
    return len(history), history, s_l, s_r


def compiled_cut_passes(s: CutState, op, max_passes: int):
    """:func:`cut_passes` compiled (:mod:`meshmark.compiled.cut`): the same watermark bit for bit."""
    from ..compiled.cut import cut_passes as kernel

    Wt = op.radial_weights_t
    history = np.zeros(max(max_passes, 1), dtype=np.int64)
    passes, s_l, s_r = kernel(
        s.V, np.ascontiguousarray(s.anchor, dtype=np.float64),
        np.ascontiguousarray(s.frame.centre, dtype=np.float64), s.r, s.H, s.idx, s.position, s.j,
        s.wj, s.d, s.value, s.sums.values, s.w, float(s.b), float(s.deposit), Wt.indptr, Wt.indices,
        Wt.data, int(max_passes), history,
    )
    return int(passes), history[:passes].tolist(), s_l, s_r
