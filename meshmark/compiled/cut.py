"""SPOA's cut passes (eq 16–20) and each round's interval membership compiled with numba: the
same arithmetic as the numpy loop in :meth:`meshmark.schemes.spoa.SPOA.embed`, in the same
order, so the watermark is the same bit for bit; each pass costs time in proportion to the
vertices it moves, not to the mesh.

Imported only when an embedding uses it; the compiled code
is cached on disk, next to this file, after the first use.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def _sigmas(sums, s_l, s_r):
    """One-sided deviations per interval (eq 17–18), as ``SideSums.sigmas``."""
    for m in range(sums.shape[1]):
        n_neg = np.rint(sums[0, m])
        n_pos = np.rint(sums[2, m])
        ss_neg = 0.0 if sums[1, m] < 0.0 else sums[1, m]  # np.maximum(x, 0): NaN stays NaN
        ss_pos = 0.0 if sums[3, m] < 0.0 else sums[3, m]
        s_l[m] = np.sqrt(ss_neg / (n_neg - 1.0))
        s_r[m] = np.sqrt(ss_pos / (n_pos - 1.0))


@njit(cache=True)
def _dot(a0, a1, a2, b0, b1, b2):
    # np.einsum("ij,ij->i") on three columns adds the first and last product first
    return (a0 * b0 + a2 * b2) + a1 * b1


@njit(cache=True, error_model="numpy")
def _member_neighbours(idx, position, Wt_indptr, Wt_indices, Wt_data):
    """Rows of ``W.T`` for the members, in member order, with targets renumbered to member
    slots (−1 for a vertex outside the intervals: it never reads its ``H``).  Their lengths
    stay whole: numpy's choice between bincount and ``np.add.at`` counts every target."""
    n_members = idx.size
    row_start = np.empty(n_members + 1, dtype=np.int64)
    row_start[0] = 0
    for k in range(n_members):
        i = idx[k]
        row_start[k + 1] = row_start[k] + Wt_indptr[i + 1] - Wt_indptr[i]
    slot = np.empty(row_start[n_members], dtype=np.int32)
    weight = np.empty(row_start[n_members])
    for k in range(n_members):
        i = idx[k]
        out = row_start[k]
        for e in range(Wt_indptr[i], Wt_indptr[i + 1]):
            slot[out] = position[Wt_indices[e]]
            weight[out] = Wt_data[e]
            out += 1
    return row_start, slot, weight


@njit(cache=True, error_model="numpy")
def cut_passes(
    V, anchor, centre, r, H, idx, position, j, wj, d, value, sums,
    w, b, deposit, Wt_indptr, Wt_indices, Wt_data, max_passes, history,
):
    """Run cut passes on one round's frozen membership until none moves or ``max_passes`` ran.

    Updates ``V``, ``r``, ``d``, ``value`` (``d·w_j``), ``sums`` (the rows of
    ``SideSums.values``) and the members' ``H`` in place (a non-member's ``H`` is left as
    it was: nothing reads it) and writes the number moved per pass into ``history``.
    Returns ``(passes, s_l, s_r)``: the σ of the last pass.

    The members are copied into member order (grouped by interval, so nearly in θ order)
    and worked on there: neighbours are then close in memory.  Per interval, member order
    is ascending vertex order, so every sum is taken in numpy's order.
    """
    n = V.shape[0]
    n_members = idx.size
    n_intervals = w.size
    row_start, slot, weight = _member_neighbours(idx, position, Wt_indptr, Wt_indices, Wt_data)
    Vm = np.empty((n_members, 3))
    rm = np.empty(n_members)
    Hm = np.empty(n_members)
    for k in range(n_members):
        i = idx[k]
        Vm[k, 0], Vm[k, 1], Vm[k, 2] = V[i, 0], V[i, 1], V[i, 2]
        rm[k] = r[i]
        Hm[k] = H[i]
    s_l = np.empty(n_intervals)
    s_r = np.empty(n_intervals)
    thr = np.empty(n_intervals)
    n_rows = sums.shape[0]
    interval_delta = np.zeros((n_rows, n_intervals))
    scratch = np.zeros(n_members)  # per-member accumulator of H changes (numpy's bincount)
    flag = np.zeros(n_members, dtype=np.bool_)
    tail = np.empty(n_members, dtype=np.int64)
    touched = np.empty(n_members, dtype=np.int64)
    changed = np.empty(n_members, dtype=np.int64)
    passes = 0
    while passes < max_passes:
        _sigmas(sums, s_l, s_r)
        for m in range(n_intervals):
            thr[m] = b * (s_l[m] if w[m] > 0 else s_r[m])
        # the tail of every labelled interval (eq 19–20): value > bσ, in member order
        n_tail = 0
        for k in range(n_members):
            if value[k] > thr[j[k]]:
                tail[n_tail] = k
                n_tail += 1
        history[passes] = n_tail
        passes += 1
        if n_tail == 0:
            break
        # move each tail vertex along its ray from the anchor to land inside (0, bσ)
        n_targets = 0
        for t in range(n_tail):
            k = tail[t]
            target = Hm[k] + wj[k] * deposit * thr[j[k]]
            v0, v1, v2 = Vm[k, 0], Vm[k, 1], Vm[k, 2]
            ray0, ray1, ray2 = v0 - anchor[0], v1 - anchor[1], v2 - anchor[2]
            ray_len = np.sqrt(_dot(ray0, ray1, ray2, ray0, ray1, ray2))
            u0, u1, u2 = ray0 / ray_len, ray1 / ray_len, ray2 / ray_len
            rel0, rel1, rel2 = v0 - centre[0], v1 - centre[1], v2 - centre[2]
            r_now = np.sqrt(_dot(rel0, rel1, rel2, rel0, rel1, rel2))
            cosine = _dot(u0, u1, u2, rel0, rel1, rel2) / r_now
            step = (target - r_now) / cosine
            length = ray_len + step
            Vm[k, 0] = anchor[0] + u0 * length
            Vm[k, 1] = anchor[1] + u1 * length
            Vm[k, 2] = anchor[2] + u2 * length
            m0, m1, m2 = Vm[k, 0] - centre[0], Vm[k, 1] - centre[1], Vm[k, 2] - centre[2]
            r_new = np.sqrt(_dot(m0, m1, m2, m0, m1, m2))
            value[k] = r_new - rm[k]  # the change of r, kept here until H is updated
            rm[k] = r_new
            n_targets += row_start[k + 1] - row_start[k]
        # H of the neighbours: numpy adds one bincount when many change, else np.add.at
        many = n_targets > n // 16
        n_touched = 0
        for t in range(n_tail):
            k = tail[t]
            delta = value[k]
            for e in range(row_start[k], row_start[k + 1]):
                target_slot = slot[e]
                if target_slot < 0:
                    continue
                change = weight[e] * delta
                if many:
                    scratch[target_slot] += change
                else:
                    Hm[target_slot] += change
                if not flag[target_slot]:
                    flag[target_slot] = True
                    touched[n_touched] = target_slot
                    n_touched += 1
        if many:
            for t in range(n_touched):
                k = touched[t]
                Hm[k] += scratch[k]
                scratch[k] = 0.0
        for t in range(n_tail):
            k = tail[t]
            if not flag[k]:
                flag[k] = True
                touched[n_touched] = k
                n_touched += 1
        # members whose d changed, in member order: sorted if few, else read off the flags
        if 16 * n_touched < n_members:
            changed[:n_touched] = np.sort(touched[:n_touched])
            for t in range(n_touched):
                flag[changed[t]] = False
        else:
            count = 0
            for k in range(n_members):
                if flag[k]:
                    changed[count] = k
                    count += 1
                    flag[k] = False
        # side sums (eq 17–18): members come grouped by interval, so each interval's change
        # is summed in order from zero, as numpy's bincount does, then added
        interval_delta[:, :] = 0.0
        t = 0
        while t < n_touched:
            m = j[changed[t]]
            a0 = a1 = a2 = a3 = 0.0
            while t < n_touched and j[changed[t]] == m:
                k = changed[t]
                old = d[k]
                new = rm[k] - Hm[k]  # eq 16
                sq_new = new * new
                sq_old = old * old
                neg_new, pos_new, neg_old, pos_old = new < 0, new > 0, old < 0, old > 0
                a0 += (1.0 if neg_new else 0.0) - (1.0 if neg_old else 0.0)
                a1 += (sq_new if neg_new else 0.0) - (sq_old if neg_old else 0.0)
                a2 += (1.0 if pos_new else 0.0) - (1.0 if pos_old else 0.0)
                a3 += (sq_new if pos_new else 0.0) - (sq_old if pos_old else 0.0)
                d[k] = new
                value[k] = new * wj[k]  # movers' value held their Δr until here
                t += 1
            interval_delta[0, m], interval_delta[1, m] = a0, a1
            interval_delta[2, m], interval_delta[3, m] = a2, a3
        for row in range(n_rows):
            for m in range(n_intervals):
                sums[row, m] += interval_delta[row, m]
    for k in range(n_members):
        i = idx[k]
        V[i, 0], V[i, 1], V[i, 2] = Vm[k, 0], Vm[k, 1], Vm[k, 2]
        r[i] = rm[k]
        H[i] = Hm[k]
    return passes, s_l, s_r


@njit(cache=True, error_model="numpy")
def membership(theta, d, valid, bounds, w, t, table, min_count):
    """:func:`meshmark.schemes.spoa_tails.membership` in two passes over the vertices: each
    vertex's labelled interval (its cell of width ``t`` in ``table``, then the next start; both
    from :func:`~meshmark.schemes.spoa_tails.interval_bounds`) and the counts of negative and
    positive ``d`` per interval, then −1 outside usable intervals.  Branch-free where the outcome
    is random."""
    n = theta.size
    n_intervals = bounds.size - 2  # bounds[j + 1] = starts[j]; −inf before, +inf after
    n_cells = table.size - 1  # one entry per cell edge; θ/t is clipped to the last
    member = np.empty(n, dtype=np.int64)
    tallies = np.zeros((n_intervals + 1, 3), dtype=np.int64)  # row j + 1: count, d < 0, d > 0
    for i in range(n):
        th, di = theta[i], d[i]
        ok = valid[i] and np.isfinite(th) and np.isfinite(di)
        x = th if ok else 0.0
        row = table[min(int(x / t), n_cells)]
        row += bounds[row + 1] <= x
        row = row if ok and x < bounds[row] + t else 0  # row 0: outside every interval
        tallies[row, 0] += 1
        tallies[row, 1] += di < 0
        tallies[row, 2] += di > 0
        member[i] = row - 1
    for i in range(n):  # spoa_tails.usable: enough members, and two on the side that σ is taken from
        j = member[i]
        if j >= 0:
            side = tallies[j + 1, 1] if w[j] > 0 else tallies[j + 1, 2]
            if tallies[j + 1, 0] < min_count or side < 2:
                member[i] = -1
    return member
