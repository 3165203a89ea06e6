"""The least-squares Bezier patch of eq 12–14 compiled with numba (see :mod:`meshmark.compiled`):
the arithmetic of :func:`meshmark.operators.bezier_fit.patch_rows`, one vertex at a time, and the depth-k
neighbourhood as a breadth-first search.  The neighbours are read in the order the search finds
them, not ascending as the numpy code reads them, so the sums differ from numpy's in their last
bits (``H`` agrees to ~1e-15 relative; ``tests/test_surface_operators.py``).  That is why
:class:`meshmark.operators.bezier.BezierOperator` runs this kernel whenever numba can be
imported (not by the size rules of the other kernels): within one installation every embedding
gets the same weights.

Imported only when needed; the compiled code is cached on disk, next to this file, after the
first use.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..operators.bezier_fit import GRID, MOMENTS, N_COEF, POLE
from .normal_equations import first_column_of_inverse


@njit(cache=True)
def _ring(indptr, indices, i, depth, seen, queue):
    """Breadth-first search from ``i`` to ``depth`` edges: the vertices found (``i`` excluded) in
    ``queue[1:tail]``, in the order found; returns ``tail``.  ``seen`` holds, per vertex, the last
    search that found it; ``queue`` has room for one vertex more than the mesh."""
    seen[i] = i
    queue[0] = i
    head, tail = 0, 1
    for _ in range(depth):
        stop = tail  # expand this level only
        while head < stop:
            v = queue[head]
            head += 1
            for e in range(indptr[v], indptr[v + 1]):
                w = indices[e]
                # branch-free (a third faster: whether a vertex is new is unpredictable); a vertex
                # seen before is written past the tail and overwritten by the next new one
                fresh = seen[w] != i
                seen[w] = i
                queue[tail] = w
                tail += fresh
    return tail


@njit(cache=True)
def ring_support(indptr, indices, depth):
    """Vertices within ``depth`` edges of each vertex, itself excluded: CSR ``(indptr, indices)``,
    each row in the order the search finds it."""
    n = indptr.size - 1
    seen = np.full(n, -1, np.int64)
    queue = np.empty(n + 1, np.int64)
    out_ptr = np.zeros(n + 1, np.int64)
    capacity = max(16, 40 * n)
    out = np.empty(capacity, np.int32)
    used = 0
    for i in range(n):
        tail = _ring(indptr, indices, i, depth, seen, queue)
        if used + tail - 1 > capacity:
            capacity = 2 * (used + tail)
            grown = np.empty(capacity, np.int32)
            grown[:used] = out[:used]
            out = grown
        for a in range(1, tail):
            out[used] = queue[a]
            used += 1
        out_ptr[i + 1] = used
    return out_ptr, out[:used].copy()


@njit(cache=True)
def _dot3(a0, a1, a2, b0, b1, b2):
    return (a0 * b0 + a1 * b1) + a2 * b2


@njit(cache=True, error_model="numpy", inline="always")
def _fit(points, axes, i, nbr, m, ridge, central, want_weights, x, y, height, xp, yp, mom, coef, weights_out):
    """The patch of vertex ``i`` over its ``m`` neighbours ``nbr[:m]``: ``(ok, H)``; with
    ``want_weights`` the weights ``g_k`` of ``H = Σ g_k height_k`` go to ``weights_out[:m]``, and
    the heights (along the ray, or ``central``: the neighbours' ``r``) stay in ``height[:m]``."""
    if m < N_COEF:
        return False, 0.0
    p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
    r = np.sqrt(_dot3(p0, p1, p2, p0, p1, p2))
    if not (np.isfinite(r) and r > 0):
        return False, 0.0
    u0, u1, u2 = p0 / r, p1 / r, p2 / r
    ax, ay, az = abs(u0), abs(u1), abs(u2)
    if ax <= ay and ax <= az:
        a0, a1, a2 = 0.0, u2, -u1
    elif ay <= az:
        a0, a1, a2 = -u2, 0.0, u0
    else:
        a0, a1, a2 = u1, -u0, 0.0
    norm = np.sqrt(_dot3(a0, a1, a2, a0, a1, a2))
    a0, a1, a2 = a0 / norm, a1 / norm, a2 / norm
    b0 = u1 * a2 - u2 * a1
    b1 = u2 * a0 - u0 * a2
    b2 = u0 * a1 - u1 * a0
    spread = 0.0
    for k in range(m):
        j = nbr[k]
        P0, P1, P2 = points[j, 0], points[j, 1], points[j, 2]
        depth = _dot3(P0, P1, P2, u0, u1, u2)
        x[k] = _dot3(P0, P1, P2, a0, a1, a2)
        y[k] = _dot3(P0, P1, P2, b0, b1, b2)
        if central:
            if not depth > 0:  # behind the plane through O: no central projection
                return False, 0.0
            x[k] = x[k] / depth
            y[k] = y[k] / depth
            height[k] = np.sqrt(_dot3(P0, P1, P2, P0, P1, P2))
        else:
            height[k] = depth
        spread += x[k] * x[k] + y[k] * y[k]
    f0 = _dot3(a0, a1, a2, axes[0, 0], axes[0, 1], axes[0, 2])
    f1 = _dot3(b0, b1, b2, axes[0, 0], axes[0, 1], axes[0, 2])
    if not np.sqrt(f0 * f0 + f1 * f1) >= POLE:
        f0 = _dot3(a0, a1, a2, axes[1, 0], axes[1, 1], axes[1, 2])
        f1 = _dot3(b0, b1, b2, axes[1, 0], axes[1, 1], axes[1, 2])
    nv = np.sqrt(f0 * f0 + f1 * f1)
    cos, sin = f0 / nv, f1 / nv
    unit = 1.0 / np.sqrt(spread / m)
    x_lo = np.inf
    x_hi = -np.inf
    y_lo = np.inf
    y_hi = -np.inf
    for k in range(m):
        X = (cos * x[k] + sin * y[k]) * unit
        Y = (cos * y[k] - sin * x[k]) * unit
        x_lo = min(x_lo, X)
        x_hi = max(x_hi, X)
        y_lo = min(y_lo, Y)
        y_hi = max(y_hi, Y)
        X2 = X * X
        X3 = X2 * X
        Y2 = Y * Y
        Y3 = Y2 * Y
        xp[0, k], xp[1, k], xp[2, k], xp[3, k] = 1.0, X, X2, X3
        xp[4, k], xp[5, k], xp[6, k] = X2 * X2, X2 * X3, X3 * X3
        yp[0, k], yp[1, k], yp[2, k], yp[3, k] = 1.0, Y, Y2, Y3
        yp[4, k], yp[5, k], yp[6, k] = Y2 * Y2, Y2 * Y3, Y3 * Y3
    if not (x_lo < 0 and x_hi > 0 and y_lo < 0 and y_hi > 0):
        return False, 0.0
    # the moments Σ_k X^a Y^b, a row of seven independent sums at a time (3× faster than one
    # 7×7 update per neighbour; each sum still runs over k in order)
    for a in range(MOMENTS):
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = 0.0
        for k in range(m):
            xa = xp[a, k]
            s0 += xa * yp[0, k]
            s1 += xa * yp[1, k]
            s2 += xa * yp[2, k]
            s3 += xa * yp[3, k]
            s4 += xa * yp[4, k]
            s5 += xa * yp[5, k]
            s6 += xa * yp[6, k]
        mom[a, 0], mom[a, 1], mom[a, 2], mom[a, 3] = s0, s1, s2, s3
        mom[a, 4], mom[a, 5], mom[a, 6] = s4, s5, s6
    if not first_column_of_inverse(mom, ridge, coef):  # y = M⁻¹ e₀, unrolled
        return False, 0.0
    h = 0.0
    for k in range(m):
        g = 0.0
        for a in range(GRID):
            inner = 0.0
            for b in range(GRID):
                inner += yp[b, k] * coef[GRID * a + b]
            g += xp[a, k] * inner
        h += g * height[k]
        if want_weights:
            weights_out[k] = g
    return True, h


@njit(cache=True, error_model="numpy")
def _buffers(width):
    return (np.empty(width), np.empty(width), np.empty(width), np.empty((MOMENTS, width)),
            np.empty((MOMENTS, width)), np.empty((MOMENTS, MOMENTS)), np.empty(N_COEF))


@njit(cache=True, error_model="numpy")
def patch_csr(points, axes, indptr, indices, rows, ridge, central, want_weights=True):
    """The patch of each of ``rows`` over its CSR neighbours: ``(H, ok, weights, heights)``, the
    last two flat in the CSR order of ``rows``' neighbours (``indptr`` of ``rows`` in turn; empty
    without ``want_weights``, zero where a row has no patch)."""
    c = rows.size
    width = 1
    total = 0
    for q in range(c):
        size = indptr[rows[q] + 1] - indptr[rows[q]]
        width = max(width, size)
        total += size
    x, y, height, xp, yp, mom, coef = _buffers(width)
    H = np.zeros(c)
    ok = np.zeros(c, np.bool_)
    if not want_weights:
        total = 0
    weights = np.zeros(total)
    heights = np.zeros(total)
    base = 0
    for q in range(c):
        i = rows[q]
        lo = indptr[i]
        m = indptr[i + 1] - lo
        good, h = _fit(points, axes, i, indices[lo:lo + m], m, ridge, central, want_weights, x, y, height, xp,
                       yp, mom, coef, weights[base:base + m])
        if good:
            H[q] = h
            ok[q] = True
            if want_weights:
                heights[base:base + m] = height[:m]
        elif want_weights:
            weights[base:base + m] = 0.0
        if want_weights:
            base += m
    return H, ok, weights, heights


@njit(cache=True, error_model="numpy")
def patch_rings(points, axes, indptr, indices, depth, ridge, central):
    """``H`` of every vertex from the patch over its depth-``depth`` neighbours, searched from the
    ring-1 CSR: ``(H, ok)`` (no weights, no neighbour lists kept)."""
    n = indptr.size - 1
    seen = np.full(n, -1, np.int64)
    queue = np.empty(n + 1, np.int64)
    H = np.zeros(n)
    ok = np.zeros(n, np.bool_)
    width = 64
    x, y, height, xp, yp, mom, coef = _buffers(width)
    dummy = np.empty(0)
    for i in range(n):
        tail = _ring(indptr, indices, i, depth, seen, queue)
        m = tail - 1
        if m > width:
            width = 2 * m
            x, y, height, xp, yp, mom, coef = _buffers(width)
        good, h = _fit(points, axes, i, queue[1:tail], m, ridge, central, False, x, y, height, xp, yp, mom,
                       coef, dummy)
        H[i] = h
        ok[i] = good
    return H, ok


@njit(cache=True, error_model="numpy")
def linearised_csr(s_indptr, s_indices, rows, ok, weights, heights, radii, central, fall, a_indptr, a_indices,
                   inv_degree):
    """CSR of ``W`` (eq 14's patch weights held fixed): row ``rows[q]`` with ``ok[q]`` holds
    ``weights · heights / r`` (``central``: ``weights``, the heights being the ``r``) over its
    support row (``weights``, ``heights`` flat in the order of the support rows of ``rows``, as
    :func:`patch_csr` gives them), a row with ``fall`` the ring-1 mean's ``1/deg`` over its ring-1
    row, any other row nothing.  Columns ascend within rows where the support's and the ring-1
    rows do."""
    n = s_indptr.size - 1
    length = np.zeros(n + 1, np.int64)
    for q in range(rows.size):
        if ok[q]:
            i = rows[q]
            length[i + 1] = s_indptr[i + 1] - s_indptr[i]
    for i in range(n):
        if fall[i]:
            length[i + 1] = a_indptr[i + 1] - a_indptr[i]
    for i in range(n):
        length[i + 1] += length[i]
    indices = np.empty(length[n], np.int32)
    data = np.empty(length[n])
    base = 0
    for q in range(rows.size):
        i = rows[q]
        start = s_indptr[i]
        m = s_indptr[i + 1] - start
        if ok[q]:
            p = length[i]
            for k in range(m):
                j = s_indices[start + k]
                indices[p + k] = j
                if central:
                    data[p + k] = weights[base + k]
                else:
                    data[p + k] = weights[base + k] * heights[base + k] / radii[j]
        base += m
    for i in range(n):
        if fall[i]:
            p = length[i]
            for k in range(a_indptr[i], a_indptr[i + 1]):
                indices[p] = a_indices[k]
                data[p] = inv_degree[i]
                p += 1
    return length, indices, data
