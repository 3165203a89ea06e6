"""fast-simplification's decimation read at any face target from one deeper run (numba).

Fast Quadric Mesh Simplification collapses edges in an order that does not depend on its face
target: it stops after the first collapse that brings the face count to the target or below.  A
run to a smaller target therefore passes through the state at which a run to a larger one stops,
and its list of collapses (``return_collapses``) starts with that run's.  These kernels replay a
prefix of the collapses in numpy's float64, with the library's own arithmetic in its own order
(the plane quadrics of its ``update_mesh``, the optimal point of its ``calculate_error``), so the
vertices and faces they give equal a direct call's bit for bit (tested; every replay is also
checked against the deep run's own output before it is used).

Imported only while numba is loaded (:func:`meshmark.compiled.active`); the compiled code is
cached on disk next to this file after its first use.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _det(m, a11, a12, a13, a21, a22, a23, a31, a32, a33):
    """``SymetricMatrix::det``: the 3×3 minor of the quadric ``m`` on the given entries."""
    return (m[a11] * m[a22] * m[a33] + m[a13] * m[a21] * m[a32] + m[a12] * m[a23] * m[a31]
            - m[a13] * m[a22] * m[a31] - m[a11] * m[a23] * m[a32] - m[a12] * m[a21] * m[a33])


@njit(cache=True)
def _vertex_error(q, x, y, z):
    """``vertex_error``: the quadric ``q`` at ``(x, y, z)``."""
    return (q[0] * x * x + 2 * q[1] * x * y + 2 * q[2] * x * z + 2 * q[3] * x + q[4] * y * y
            + 2 * q[5] * y * z + 2 * q[6] * y + q[7] * z * z + 2 * q[8] * z + q[9])


@njit(cache=True, error_model="numpy")
def collapse_positions(V, F, collapses, border):
    """The point each collapse ``(i0, i1)`` moves ``i0`` to, in order, shape ``(K, 3)``.

    The plane quadrics are summed per vertex in face order (``update_mesh`` at iteration 0), a
    collapse adds ``i1``'s quadric to ``i0``'s, and the point is the quadric's optimum, or the
    best of the two ends and their midpoint where the minor vanishes or both ends lie on a border
    (``calculate_error``).
    """
    n = V.shape[0]
    q = np.zeros((n, 10))
    plane = np.empty(10)
    for t in range(F.shape[0]):
        a, b, c = F[t, 0], F[t, 1], F[t, 2]
        ux, uy, uz = V[b, 0] - V[a, 0], V[b, 1] - V[a, 1], V[b, 2] - V[a, 2]
        vx, vy, vz = V[c, 0] - V[a, 0], V[c, 1] - V[a, 1], V[c, 2] - V[a, 2]
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        nx /= length
        ny /= length
        nz /= length
        d = -(V[a, 0] * nx + V[a, 1] * ny + V[a, 2] * nz)
        plane[0], plane[1], plane[2], plane[3] = nx * nx, nx * ny, nx * nz, nx * d
        plane[4], plane[5], plane[6] = ny * ny, ny * nz, ny * d
        plane[7], plane[8], plane[9] = nz * nz, nz * d, d * d
        for k in range(3):
            v = F[t, k]
            for i in range(10):
                q[v, i] = q[v, i] + plane[i]
    pos = V.copy()
    n_collapses = collapses.shape[0]
    points = np.empty((n_collapses, 3))
    merged = np.empty(10)
    for j in range(n_collapses):
        i0, i1 = collapses[j, 0], collapses[j, 1]
        for i in range(10):
            merged[i] = q[i0, i] + q[i1, i]
        det = _det(merged, 0, 1, 2, 1, 4, 5, 2, 5, 7)
        if det != 0 and not (border[i0] and border[i1]):
            px = -1 / det * _det(merged, 1, 2, 3, 4, 5, 6, 5, 7, 8)
            py = 1 / det * _det(merged, 0, 2, 3, 1, 5, 6, 2, 7, 8)
            pz = -1 / det * _det(merged, 0, 1, 3, 1, 4, 6, 2, 5, 8)
        else:
            x1, y1, z1 = pos[i0, 0], pos[i0, 1], pos[i0, 2]
            x2, y2, z2 = pos[i1, 0], pos[i1, 1], pos[i1, 2]
            x3, y3, z3 = (x1 + x2) / 2, (y1 + y2) / 2, (z1 + z2) / 2
            e1 = _vertex_error(merged, x1, y1, z1)
            e2 = _vertex_error(merged, x2, y2, z2)
            e3 = _vertex_error(merged, x3, y3, z3)
            least = min(e1, min(e2, e3))
            px, py, pz = x1, y1, z1  # the library leaves the point unset if no error is least (NaN)
            if e1 == least:
                px, py, pz = x1, y1, z1
            if e2 == least:  # the last end that is least wins, as in the library
                px, py, pz = x2, y2, z2
            if e3 == least:
                px, py, pz = x3, y3, z3
        pos[i0, 0], pos[i0, 1], pos[i0, 2] = px, py, pz
        points[j, 0], points[j, 1], points[j, 2] = px, py, pz
        for i in range(10):
            q[i0, i] = merged[i]
    return points


@njit(cache=True)
def collapse_forest(collapses, n):
    """Per vertex, the vertex it was collapsed into (itself if never) and the collapse's index
    (``len(collapses)`` if never)."""
    parent = np.arange(n)
    when = np.full(n, collapses.shape[0], np.int64)
    for j in range(collapses.shape[0]):
        parent[collapses[j, 1]] = collapses[j, 0]
        when[collapses[j, 1]] = j
    return parent, when


@njit(cache=True)
def face_deaths(F, parent, when, n_collapses):
    """Per face, the index of the collapse that deletes it (two of its corners become one
    vertex), or ``n_collapses`` if none does."""
    deaths = np.empty(F.shape[0], np.int64)
    for t in range(F.shape[0]):
        first = n_collapses
        for e in range(3):
            x, y = F[t, e], F[t, (e + 1) % 3]
            reached_x, reached_y = 0, 0
            # walk both corners forward in collapse order until they meet
            while x != y:
                next_x, next_y = when[x], when[y]
                if next_x == n_collapses and next_y == n_collapses:
                    break
                if next_x < next_y:
                    reached_x, x = next_x, parent[x]
                else:
                    reached_y, y = next_y, parent[y]
            if x == y:
                first = min(first, max(reached_x, reached_y))
        deaths[t] = first
    return deaths


@njit(cache=True)
def state_after(V, F, collapses, points, deaths, parent, when, k):
    """The mesh after the first ``k`` collapses as the library writes it out: the faces not
    deleted, in their order, on the vertices they use, in index order."""
    n = V.shape[0]
    pos = V.copy()
    for j in range(k):
        i0 = collapses[j, 0]
        pos[i0, 0], pos[i0, 1], pos[i0, 2] = points[j, 0], points[j, 1], points[j, 2]
    m = 0
    for t in range(F.shape[0]):
        if deaths[t] >= k:
            m += 1
    faces = np.empty((m, 3), np.int64)
    used = np.zeros(n, np.bool_)
    row = 0
    for t in range(F.shape[0]):
        if deaths[t] >= k:
            for e in range(3):
                x = F[t, e]
                while when[x] < k:
                    x = parent[x]
                faces[row, e] = x
                used[x] = True
            row += 1
    index = np.full(n, -1, np.int64)
    count = 0
    for v in range(n):
        if used[v]:
            index[v] = count
            count += 1
    vertices = np.empty((count, 3))
    for v in range(n):
        if used[v]:
            vertices[index[v]] = pos[v]
    for r in range(m):
        for e in range(3):
            faces[r, e] = index[faces[r, e]]
    return vertices, faces
