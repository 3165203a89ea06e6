"""The cotangent operator's per-mesh structures compiled with numba (see :mod:`meshmark.compiled`):
the edge pattern and the cotangent weights of :mod:`meshmark.geometry`, bit for bit (the same
operations in the same order; numpy still sorts the corner keys).

Imported only when :func:`meshmark.compiled.active` says so; the compiled code is cached on disk,
next to this file, after the first use.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def packed_corner_keys(faces, n, bits):
    """Per corner ``k`` of each face (face-major), the key ``min·n + max`` of the edge opposite it,
    shifted left by ``bits`` with the corner's position in the low bits."""
    m = faces.shape[0]
    out = np.empty(3 * m, np.int64)
    for f in range(m):
        for k in range(3):
            a = faces[f, (k + 1) % 3]
            b = faces[f, (k + 2) % 3]
            key = min(a, b) * n + max(a, b)
            out[3 * f + k] = (key << bits) | (3 * f + k)
    return out


@njit(cache=True)
def edges_of_sorted(packed, bits, n):
    """``(u, v, corner_edge)`` from the sorted packed corner keys: the distinct edges in order and,
    per corner, the index of its edge."""
    total = packed.size
    mask = (np.int64(1) << bits) - 1
    u = np.empty(total, np.int64)
    v = np.empty(total, np.int64)
    corner_edge = np.empty(total, np.int64)
    edge = -1
    previous = -1
    for i in range(total):
        key = packed[i] >> bits
        if key != previous:
            edge += 1
            u[edge] = key // n
            v[edge] = key % n
            previous = key
        corner_edge[packed[i] & mask] = edge
    return u[:edge + 1].copy(), v[:edge + 1].copy(), corner_edge


@njit(cache=True)
def cotangent_weights(V, faces, corner_edge, n_edges):
    """Per edge ``(cot α + cot β) / 2`` and per face its area, as
    :func:`meshmark.geometry.cotangent_weights` computes them."""
    m = faces.shape[0]
    summed = np.zeros(n_edges)
    area = np.empty(m)
    side = np.empty((3, 3))
    for f in range(m):
        for k in range(3):  # the side opposite corner k: corner k+2 minus corner k+1
            head, tail = faces[f, (k + 2) % 3], faces[f, (k + 1) % 3]
            for c in range(3):
                side[k, c] = V[head, c] - V[tail, c]
        a0, a1, a2 = side[2, 0], side[2, 1], side[2, 2]
        b0, b1, b2 = side[1, 0], side[1, 1], side[1, 2]
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        twice_area = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        inverse = 1.0 / twice_area if twice_area > 0 else 0.0
        for k in range(3):
            p, q = (k + 1) % 3, (k + 2) % 3
            dot = side[p, 0] * side[q, 0] + side[p, 1] * side[q, 1] + side[p, 2] * side[q, 2]
            summed[corner_edge[3 * f + k]] += -dot * inverse
        area[f] = 0.5 * twice_area
    return 0.5 * summed, area
