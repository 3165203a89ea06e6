"""Geometry and connectivity of a triangle mesh, as plain arrays: edges, ring-k adjacency,
degrees, vertex areas and the cotangent Laplacian.  Used by the neighbourhood operators, the
schemes and the command line."""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # imported where used: a detection with the ring-1 mean needs no scipy.sparse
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


def _sorted_edge_sides(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The key ``min·n + max`` of every face side, sorted, and where each run of equal keys (one
    undirected edge) starts, with ``len(keys)`` appended."""
    kind = np.int32 if n * n < 2**31 else np.int64  # 32-bit keys sort ~1.5x faster
    F = np.asarray(faces, dtype=kind).reshape(-1, 3)
    first = F.ravel()
    second = F[:, [1, 2, 0]].ravel()
    keys = np.minimum(first, second) * kind(n) + np.maximum(first, second)  # one key per edge side
    keys.sort()  # sort + run lengths: np.unique(axis=0) is ~20x slower
    return keys, np.flatnonzero(np.concatenate(([True], keys[1:] != keys[:-1], [True])))


def edge_face_counts(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """How many faces share each undirected edge (1: a boundary edge, 2: a manifold edge, more:
    a non-manifold one), one count per edge, in the order of :func:`unique_edges`.

    Examples
    --------
    >>> import numpy as np
    >>> edge_face_counts(np.array([[0, 1, 2], [2, 1, 3]]), 4).tolist()  # edge (1, 2) is shared
    [1, 1, 2, 1, 1]
    """
    if np.asarray(faces).size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.diff(_sorted_edge_sides(faces, int(n_vertices))[1])


def boundary_vertices(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Per vertex, whether it ends an edge that one face alone uses (a boundary edge).

    Examples
    --------
    >>> import numpy as np
    >>> boundary_vertices(np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 4]]), 6).tolist()
    [False, True, True, True, True, False]
    """
    n = int(n_vertices)
    border = np.zeros(n, dtype=bool)
    if np.asarray(faces).size == 0:
        return border
    keys, starts = _sorted_edge_sides(faces, n)
    single = keys[starts[:-1][np.diff(starts) == 1]].astype(np.int64)
    border[single // n] = True
    border[single % n] = True
    return border


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Symmetric ring-1 adjacency (CSR, int8 ones, empty diagonal) from triangle faces.

    Examples
    --------
    >>> import numpy as np
    >>> A = vertex_adjacency(np.array([[0, 1, 2]]), 4)
    >>> A.sum(axis=1).A1.tolist()
    [2, 2, 2, 0]
    """
    import scipy.sparse as sp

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
    """Vertices within ``depth`` edges of each vertex (itself excluded), as a 0/1 int8 CSR matrix
    with ascending rows: the pattern of ``(A + I)^depth`` without its diagonal.

    Stays in CSR throughout, so that large meshes need little memory.

    Examples
    --------
    >>> import numpy as np
    >>> A = vertex_adjacency(np.array([[0, 1, 2], [2, 1, 3]]), 5)
    >>> ring_adjacency(A, 2).sum(axis=1).A1.tolist()  # vertex 4 is in no face
    [3, 3, 3, 3, 0]
    """
    import scipy.sparse as sp

    n = adjacency.shape[0]
    step = (adjacency.astype(np.int32) + sp.identity(n, dtype=np.int32, format="csr")).tocsr()
    reach = step
    for _ in range(depth - 1):
        reach = reach @ step
        reach.data[:] = 1  # path counts are not needed, only the pattern
    reach.setdiag(0)
    reach.eliminate_zeros()
    reach.sort_indices()
    return sp.csr_matrix((np.ones(reach.nnz, np.int8), reach.indices, reach.indptr), shape=(n, n))


def degrees(adjacency: sp.csr_matrix) -> np.ndarray:
    """Number of neighbours of each vertex."""
    return np.diff(adjacency.indptr).astype(np.int64)


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """One third of the area of the faces around each vertex (the lumped mass; 1 for a point
    cloud).

    Examples
    --------
    >>> import numpy as np
    >>> vertex_areas(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])).tolist()
    [0.16666666666666666, 0.16666666666666666, 0.16666666666666666]
    """
    if faces.size == 0:
        return np.ones(vertices.shape[0])
    a, b, c = (np.take(vertices, faces[:, k], axis=0) for k in range(3))  # take: ~3x faster than V[idx]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1) / 3.0
    return np.bincount(faces.ravel(), weights=np.repeat(area, 3), minlength=vertices.shape[0])


#: faces array id -> (weak reference to it, its edge pattern): the pattern depends on the faces
#: only, and an operator is often built again on the same faces with moved vertices
_EDGE_PATTERNS: dict[int, tuple[weakref.ref, tuple]] = {}


#: with numba loaded, the edge pattern and cotangent weights run compiled from this many vertices
COTAN_KERNEL_MIN_VERTICES = 1000


def _cotan_kernel(n_vertices: int) -> bool:
    from . import compiled

    return compiled.active(n_vertices, COTAN_KERNEL_MIN_VERTICES)


def packed_bits(major_bound: int, minor_bound: int) -> int | None:
    """The low bits that pairs ``(major, minor)`` below these bounds give ``minor`` when packed in
    one signed 64-bit integer, or None where both do not fit."""
    minor_bits = max(1, (int(minor_bound) - 1).bit_length())
    return None if max(1, (int(major_bound) - 1).bit_length()) + minor_bits > 63 else minor_bits


def sorted_pairs(major: np.ndarray, major_bound: int, minor: np.ndarray,
                 minor_bound: int) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``(major, minor)`` (non-negative integers below their bounds) in lexicographic
    order: one sort of plain integers with each pair packed in one, where the bits fit (3.5x faster
    than a stable argsort on a mesh's corners), else ``np.lexsort``.

    Examples
    --------
    >>> sorted_pairs(np.array([2, 0, 2]), 3, np.array([1, 5, 0]), 6)
    (array([0, 2, 2]), array([5, 0, 1]))
    """
    major, minor = np.asarray(major, dtype=np.int64), np.asarray(minor, dtype=np.int64)
    minor_bits = packed_bits(major_bound, minor_bound)
    if minor_bits is None:
        order = np.lexsort((minor, major))
        return major[order], minor[order]
    packed = (major << minor_bits) | minor
    packed.sort()
    return packed >> minor_bits, packed & ((1 << minor_bits) - 1)


def row_pointers(rows: np.ndarray, n: int) -> np.ndarray:
    """CSR ``indptr`` (length ``n + 1``) of entries whose sorted row indices are ``rows``."""
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    return indptr


def edge_pattern(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(u, v, corner_edge)``: the undirected edges ``u < v`` and, for each face's edge opposite
    its corner ``k`` (flattened face-major, ``3·F`` entries), the index of that edge.

    Examples
    --------
    >>> u, v, corner_edge = edge_pattern(np.array([[0, 1, 2], [0, 2, 3]]), 4)
    >>> u.tolist(), v.tolist(), corner_edge.tolist()
    ([0, 0, 0, 1, 2], [1, 2, 3, 2, 3], [3, 1, 0, 4, 2, 1])
    """
    entry = _EDGE_PATTERNS.get(id(faces))
    if entry is not None and entry[0]() is faces:
        return entry[1]
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    bits = packed_bits(n * n, 3 * F.shape[0])
    if bits is not None and _cotan_kernel(n):
        # numba is loaded: the keys packed and decoded compiled, numpy's sort between (the same arrays)
        from .compiled import cotan as kernel

        packed = kernel.packed_corner_keys(np.ascontiguousarray(F), n, bits)
        packed.sort()
        pattern = kernel.edges_of_sorted(packed, bits, n)
    else:
        first = F[:, [1, 2, 0]].ravel()  # the edge opposite corner k joins corners k+1 and k+2
        second = F[:, [2, 0, 1]].ravel()
        keys = np.minimum(first, second) * n + np.maximum(first, second)
        # each key with its position: sorted, the pairs give the stable argsort
        ordered, order = sorted_pairs(keys, n * n, np.arange(keys.size), keys.size)
        new = np.concatenate(([True], ordered[1:] != ordered[:-1]))
        corner_edge = np.empty(keys.size, dtype=np.int64)
        corner_edge[order] = np.cumsum(new) - 1
        edges = ordered[new]
        pattern = (edges // n, edges % n, corner_edge)
    if len(_EDGE_PATTERNS) > 64:
        _EDGE_PATTERNS.clear()
    try:
        _EDGE_PATTERNS[id(faces)] = (weakref.ref(faces), pattern)
    except TypeError:  # not weak-referenceable: not cached
        pass
    return pattern


def cotangent_weights(vertices: np.ndarray, faces: np.ndarray, corner_edge: np.ndarray,
                      n_edges: int) -> tuple[np.ndarray, np.ndarray]:
    """Per edge, ``(cot α + cot β) / 2`` over the angles opposite it (``−L[i, j]``; one angle on a
    boundary edge, 0 for faces of zero area), and per face its area; edges and corners as
    :func:`edge_pattern` gives them.

    Examples
    --------
    >>> V, F = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])
    >>> u, v, corner_edge = edge_pattern(F, 3)
    >>> weights, area = cotangent_weights(V, F, corner_edge, u.size)
    >>> weights.round(3).tolist(), area.tolist()  # edge 0-1 faces the 45° angle at vertex 2
    ([0.5, 0.5, 0.0], [0.5])
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if _cotan_kernel(V.shape[0]):  # numba is loaded: one pass over the faces, the same bits
        from .compiled import cotan as kernel

        return kernel.cotangent_weights(np.ascontiguousarray(V), np.ascontiguousarray(F),
                                        np.ascontiguousarray(corner_edge, dtype=np.int64), int(n_edges))
    corners = [np.take(V, F[:, k], axis=0) for k in range(3)]  # take: ~3x faster than V[idx] rows
    # the sides opposite corners 0, 1, 2, column by column (faster than (m, 3) broadcasting)
    side = [[corners[(k + 2) % 3][:, c] - corners[(k + 1) % 3][:, c] for c in range(3)] for k in range(3)]
    a, b = side[2], side[1]  # corner 0 sits between sides 2 (0→1) and 1 (2→0)
    cross = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    twice_area = np.sqrt(cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2])
    cot = np.empty((F.shape[0], 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        inverse = np.where(twice_area > 0, 1.0 / twice_area, 0.0)
        for k in range(3):
            # the angle at corner k lies between the two sides that meet there
            p, q = side[(k + 1) % 3], side[(k + 2) % 3]
            cot[:, k] = -(p[0] * q[0] + p[1] * q[1] + p[2] * q[2]) * inverse
    return 0.5 * np.bincount(corner_edge, weights=cot.ravel(), minlength=n_edges), 0.5 * twice_area


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """The cotangent Laplacian ``L`` (positive semi-definite, rows sum to 0).

    ``L[i, j] = −(cot α + cot β) / 2`` over the two angles opposite edge ``ij``.

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> L = cotangent_laplacian(V, np.array([[0, 1, 2]]))
    >>> bool(np.allclose(L.sum(axis=1), 0)), float(L[0, 1])  # the 45° angle at vertex 2: −cot/2
    (True, -0.5)
    """
    import scipy.sparse as sp

    n = vertices.shape[0]
    u, v, corner_edge = edge_pattern(faces, n)
    w, _ = cotangent_weights(vertices, faces, corner_edge, u.size)
    off = sp.coo_matrix((np.concatenate((w, w)), (np.concatenate((u, v)), np.concatenate((v, u)))),
                        shape=(n, n)).tocsr()
    return (sp.diags(np.asarray(off.sum(axis=1)).ravel()) - off).tocsr()
