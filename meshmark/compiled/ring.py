"""The ring-1 neighbourhood compiled with numba (see :mod:`meshmark.compiled`): the same
edges, adjacency and mean operator (eq 11) as the numpy code in
:mod:`meshmark.geometry` and :class:`meshmark.operators.ring.MeanOperator`, bit for bit,
without sorting the mesh's 6·F half-edges (a bucket per vertex, then a counting sort).
Used from ``MeanOperator.compiled_min_vertices`` vertices on.

Imported only when :func:`meshmark.compiled.active` says so; the compiled code is cached
on disk, next to this file, after the first use.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def ring_one(faces, n):
    """Canonical CSR (``indptr``, ``indices`` int32, each row ascending, no diagonal) of the
    symmetric ring-1 adjacency, and its edges ``(u, v)``, ``u < v``, sorted, as
    :func:`meshmark.geometry.unique_edges` gives them."""
    m = faces.shape[0]
    start = np.zeros(n + 1, np.int64)
    for f in range(m):
        for c in range(3):
            start[faces[f, c] + 1] += 2
    for i in range(n):
        start[i + 1] += start[i]
    # each vertex's bucket: the other two corners of every face it is a corner of
    fill = start[:-1].copy()
    bucket = np.empty(6 * m, np.int32)
    for f in range(m):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        p = fill[a]
        bucket[p] = b
        bucket[p + 1] = c
        fill[a] = p + 2
        p = fill[b]
        bucket[p] = c
        bucket[p + 1] = a
        fill[b] = p + 2
        p = fill[c]
        bucket[p] = a
        bucket[p + 1] = b
        fill[c] = p + 2
    # each row's distinct neighbours, compacted in place (a row never outgrows its bucket)
    rowptr = np.zeros(n + 1, np.int64)
    seen = np.full(n, -1, np.int64)
    out = 0
    for i in range(n):
        seen[i] = i  # no self-loop from a degenerate face
        for q in range(start[i], start[i + 1]):
            a = bucket[q]
            if seen[a] != i:
                seen[a] = i
                bucket[out] = a
                out += 1
        rowptr[i + 1] = out
    # the adjacency is symmetric, so its transpose is itself; built row after row, the
    # transpose has every row in ascending order (a counting sort, no comparisons)
    fill = rowptr[:-1].copy()
    indices = np.empty(out, np.int32)
    for i in range(n):
        for q in range(rowptr[i], rowptr[i + 1]):
            a = bucket[q]
            indices[fill[a]] = i
            fill[a] += 1
    u = np.empty(out // 2, np.int64)
    v = np.empty(out // 2, np.int64)
    e = 0
    for i in range(n):
        for q in range(rowptr[i], rowptr[i + 1]):
            if indices[q] > i:
                u[e] = i
                v[e] = indices[q]
                e += 1
    return rowptr, indices, u, v


@njit(cache=True)
def ring_mean(indptr, indices, radii, inv_degree):
    """Mean ``r`` of the ring-1 neighbours (eq 11) in the numpy order: the sum over the
    higher neighbours, plus the sum over the lower ones (two bincounts over the edges)."""
    n = indptr.size - 1
    H = np.empty(n)
    for i in range(n):
        lower = 0.0
        upper = 0.0
        for q in range(indptr[i], indptr[i + 1]):
            j = indices[q]
            if j < i:
                lower += radii[j]
            else:
                upper += radii[j]
        H[i] = (upper + lower) * inv_degree[i]
    return H
