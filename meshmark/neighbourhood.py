"""Mesh connectivity as sparse matrices: ring-k adjacency, degrees, isolated vertices."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def unique_edges(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """The mesh's undirected edges ``(u, v)`` with ``u < v``, each once, sorted.

    Degenerate faces (a repeated vertex) add no self-loop.

    Examples
    --------
    >>> import numpy as np
    >>> u, v = unique_edges(np.array([[0, 1, 2], [2, 1, 3]]), 4)
    >>> list(zip(u.tolist(), v.tolist()))
    [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)]
    """
    n = int(n_vertices)
    kind = np.int32 if n * n < 2**31 else np.int64  # 32-bit keys sort ~1.5x faster
    F = np.asarray(faces, dtype=kind).reshape(-1, 3)
    if F.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    first = np.concatenate((a, b, c))
    second = np.concatenate((b, c, a))
    keys = np.minimum(first, second) * kind(n) + np.maximum(first, second)
    keys.sort()  # np.unique is several times slower than sort + mask on numpy 2.x
    keep = np.empty(keys.size, dtype=bool)
    keep[0] = True
    np.not_equal(keys[1:], keys[:-1], out=keep[1:])
    # np.compress, not keys[keep]: the mask alternates (most edges come twice), which makes
    # boolean indexing ~3x slower (1.4 against 0.4 ms on the Bunny)
    keys = np.compress(keep, keys)
    u = keys // kind(n)
    v = keys - u * kind(n)
    proper = u != v
    if not proper.all():
        u, v = np.compress(proper, u), np.compress(proper, v)
    return u.astype(np.int64), v.astype(np.int64)


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Symmetric ring-1 adjacency (CSR, int8 ones, empty diagonal) from triangle faces.

    Examples
    --------
    >>> import numpy as np
    >>> A = vertex_adjacency(np.array([[0, 1, 2]]), 4)
    >>> A.sum(axis=1).A1.tolist()
    [2, 2, 2, 0]
    """
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = int(n_vertices)
    if F.size == 0:
        return sp.csr_matrix((n, n), dtype=np.int8)
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    # Directed pairs row·n + col, sorted and deduplicated: that is CSR order already.
    # (np.unique is several times slower than sort + mask on numpy 2.x.)
    keys = np.concatenate((a * n + b, b * n + a, b * n + c, c * n + b, c * n + a, a * n + c))
    keys.sort()
    first = np.empty(keys.size, dtype=bool)
    first[0] = True
    np.not_equal(keys[1:], keys[:-1], out=first[1:])
    keys = np.compress(first, keys)  # faster than keys[first] for this alternating mask
    rows = keys // n
    cols = keys - rows * n
    off_diagonal = rows != cols  # degenerate faces repeat a vertex
    rows, cols = rows[off_diagonal], cols[off_diagonal]
    indptr = np.searchsorted(rows, np.arange(n + 1))
    return sp.csr_matrix(
        (np.ones(rows.size, dtype=np.int8), cols.astype(np.int32), indptr.astype(np.int32)),
        shape=(n, n),
    )


def ring_adjacency(adjacency: sp.csr_matrix, depth: int) -> sp.csr_matrix:
    """Vertices within ``depth`` edges of each vertex (itself excluded), as a 0/1 CSR matrix."""
    A = adjacency.astype(np.int32)
    reach = A.copy()
    frontier = A.copy()
    for _ in range(depth - 1):
        frontier = frontier @ A
        frontier.data[:] = 1
        reach = reach + frontier
        reach.data[:] = 1
    reach = reach.tolil()
    reach.setdiag(0)
    reach = reach.tocsr()
    reach.eliminate_zeros()
    reach.data = np.ones_like(reach.data, dtype=np.int8)
    return reach.astype(np.int8)


def degrees(adjacency: sp.csr_matrix) -> np.ndarray:
    """Number of neighbours of each vertex."""
    return np.diff(adjacency.indptr).astype(np.int64)
