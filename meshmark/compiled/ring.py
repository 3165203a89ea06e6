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


@njit(cache=True)
def edge_keys(faces, n, keys):
    """``keys`` filled with ``min·n + max`` of every face side, as
    :func:`meshmark.geometry.unique_edges` makes them (its order: sides a→b, then b→c, then c→a)."""
    m = faces.shape[0]
    for f in range(m):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        keys[f] = min(a, b) * n + max(a, b)
        keys[m + f] = min(b, c) * n + max(b, c)
        keys[2 * m + f] = min(c, a) * n + max(c, a)


@njit(cache=True)
def edges_from_sorted_keys(keys, n):
    """The distinct edges ``(u, v)``, ``u < v``, of sorted edge keys (self-loops of degenerate
    faces dropped) and each vertex's degree: :func:`meshmark.geometry.unique_edges` from its
    sort on, and the degrees the mean operator counts."""
    u = np.empty(keys.size, np.int64)
    v = np.empty(keys.size, np.int64)
    degree = np.zeros(n, np.int64)
    e = 0
    previous = -1
    for k in range(keys.size):
        key = keys[k]
        if key == previous:
            continue
        previous = key
        a = key // n
        b = key - a * n
        if a == b:
            continue
        u[e] = a
        v[e] = b
        degree[a] += 1
        degree[b] += 1
        e += 1
    return u[:e].copy(), v[:e].copy(), degree


@njit(cache=True)
def edge_mean(u, v, radii, inv_degree):
    """Eq 11 over the edge list in numpy's order: per vertex the sum over its higher neighbours
    (a bincount over ``u``) plus the sum over its lower ones (over ``v``), times 1/degree."""
    n = radii.size
    upper = np.zeros(n)
    lower = np.zeros(n)
    for e in range(u.size):
        upper[u[e]] += radii[v[e]]
        lower[v[e]] += radii[u[e]]
    H = np.empty(n)
    for i in range(n):
        H[i] = (upper[i] + lower[i]) * inv_degree[i]
    return H
