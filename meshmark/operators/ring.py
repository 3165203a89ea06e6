"""The paper's simple neighbourhood operators (Sec. 2.6): the mean of the ring-1 neighbours' ``r``
(eq 11), their median, and the mean over the ``k`` nearest vertices (no connectivity).

Examples
--------
>>> from meshmark import data
>>> from meshmark.operators import build_operator
>>> mesh = data.load("bunny-small")
>>> H = build_operator("mean", mesh.vertices, mesh.faces)
>>> h = H(mesh.vertices - mesh.vertices.mean(axis=0))
>>> h.shape == (mesh.n_vertices,)
True
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import compiled
from ..errors import ConfigError
from ..geometry import degrees, unique_edges, vertex_adjacency
from ..params import param
from .base import NeighbourhoodOperator, _radii, register_operator

if TYPE_CHECKING:  # imported where used: detection with the mean needs no scipy.sparse
    import scipy.sparse as sp


@register_operator("mean")
class MeanOperator(NeighbourhoodOperator):
    """Mean ``r`` of the ring-1 neighbours, the vertex itself excluded (eq 11).

    Kept as the edge list: ``H`` is two weighted bincounts over the edges, and the
    sparse matrices (``support``, ``radial_weights_t``) are built only if asked for
    (POA and embedding need them, detection does not).  While the compiled kernels are
    active (:mod:`meshmark.compiled`) the edges, the adjacency and ``H`` come from
    :mod:`meshmark.compiled.ring` instead: the same values, bit for bit.
    """

    uses_points = False
    #: below this the kernel's buckets lose to numpy's sort of the edge keys, which then fits in cache
    compiled_min_vertices = 100_000
    #: below ``compiled_min_vertices``, with numba loaded, numpy sorts the edge keys and a kernel
    #: does the rest
    edge_kernel_min_vertices = 1000

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        n = vertices.shape[0]
        self._n = n
        self._support: sp.csr_matrix | None = None
        self._weights_t: sp.csr_matrix | None = None
        self._kernel = None
        self._edge_kernel = None
        if compiled.active(n, min_vertices=self.compiled_min_vertices):
            import scipy.sparse as sp

            from ..compiled import ring as kernel

            self._kernel = kernel
            F = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
            indptr, indices, self._u, self._v = kernel.ring_one(F, n)
            if indptr[-1] < np.iinfo(np.int32).max:
                indptr = indptr.astype(np.int32)  # as scipy's own CSR
            ones = np.ones(indices.size, dtype=np.int8)
            self._support = sp.csr_matrix((ones, indices, indptr), shape=(n, n))
            deg = np.diff(indptr)
        elif compiled.active(n, min_vertices=self.edge_kernel_min_vertices) and n * n < 2**31:
            from ..compiled import ring as kernel

            # numpy's sort of the edge keys (it beats the buckets here), the rest compiled: the
            # same edges, degrees and H
            self._edge_kernel = kernel
            F = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
            keys = np.empty(3 * F.shape[0], dtype=np.int32)
            kernel.edge_keys(F, np.int32(n), keys)
            keys.sort()
            self._u, self._v, deg = kernel.edges_from_sorted_keys(keys, n)
        else:
            self._u, self._v = unique_edges(faces, n)
            deg = np.bincount(self._u, minlength=n) + np.bincount(self._v, minlength=n)
        self.valid = deg > 0
        with np.errstate(divide="ignore"):
            self._inv_degree = np.where(self.valid, 1.0 / np.maximum(deg, 1), np.nan)

    @property
    def inverse_degree(self) -> np.ndarray:
        """``1/deg`` per vertex (NaN where it has no neighbours): eq 11's weight."""
        return self._inv_degree

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """The undirected ring-1 edges ``(u, v)``, ``u < v``, sorted: the support without scipy."""
        return self._u, self._v

    @property
    def support(self) -> sp.csr_matrix:
        if self._support is None:
            import scipy.sparse as sp

            n = self._n
            # edges are sorted by (u, v): listing every (v, u) before every (u, v) gives each row
            # its columns in ascending order (lower ones < row < upper ones), so the linear-time
            # COO conversion yields a canonical CSR without sorting
            rows = np.concatenate((self._v, self._u)).astype(np.int32)
            cols = np.concatenate((self._u, self._v)).astype(np.int32)
            ones = np.ones(rows.size, dtype=np.int8)
            self._support = sp.coo_matrix((ones, (rows, cols)), shape=(n, n)).tocsr()
        return self._support

    @property
    def radial_weights_t(self) -> sp.csr_matrix:
        """``W.T`` for ``W = D⁻¹ A``; ``A`` is symmetric, so ``W.T[i, j] = A[i, j] / deg(j)``."""
        if self._weights_t is None:
            import scipy.sparse as sp

            A = self.support
            self._weights_t = sp.csr_matrix(
                (np.nan_to_num(self._inv_degree)[A.indices], A.indices, A.indptr), shape=A.shape
            )
        return self._weights_t

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.with_radii(points, _radii(points))

    def with_radii(self, points: np.ndarray | None, radii: np.ndarray) -> np.ndarray:
        r = radii
        if self._kernel is not None:
            A = self._support
            return self._kernel.ring_mean(A.indptr, A.indices, np.ascontiguousarray(r, dtype=np.float64),
                                          self._inv_degree)  # eq 11
        n, u, v = self._n, self._u, self._v
        if self._edge_kernel is not None:
            return self._edge_kernel.edge_mean(u, v, np.ascontiguousarray(r, dtype=np.float64),
                                               self._inv_degree)  # eq 11
        total = np.bincount(u, weights=r[v], minlength=n) + np.bincount(v, weights=r[u], minlength=n)
        return total * self._inv_degree  # eq 11


def _row_medians(indptr: np.ndarray, indices: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Median of ``values[indices]`` per CSR row (NaN for empty rows), vectorised."""
    n = indptr.size - 1
    counts = np.diff(indptr)
    rows = np.repeat(np.arange(n), counts)
    v = values[indices]
    order = np.lexsort((v, rows))
    v = v[order]
    lo = indptr[:-1] + (counts - 1) // 2
    hi = indptr[:-1] + counts // 2
    out = np.full(n, np.nan)
    ok = counts > 0
    out[ok] = 0.5 * (v[lo[ok]] + v[hi[ok]])
    return out


@register_operator("median")
class MedianOperator(NeighbourhoodOperator):
    """Median ``r`` of the ring-1 neighbours (Sec. 2.6), the vertex itself excluded."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        A = vertex_adjacency(faces, vertices.shape[0])
        self.support = A
        self.valid = degrees(A) > 0

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return _row_medians(self.support.indptr, self.support.indices, _radii(points))


@register_operator("knn")
class KnnOperator(NeighbourhoodOperator):
    """Mean ``r`` of the ``k`` nearest vertices in space (no connectivity: point clouds).

    Neighbours are found once, when the operator is built for a mesh (Sec. 2.6).
    """

    needs_faces = False
    PARAMETERS = (param("k", "int", "how many of the nearest vertices (in space) have their r averaged",
                        low=1),)

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, k: int = 8) -> None:
        import scipy.sparse as sp
        from scipy.spatial import cKDTree

        n = vertices.shape[0]
        if not isinstance(k, (int, np.integer)) or not 1 <= k < n:
            raise ConfigError(f"knn operator: k must be an integer in 1..{n - 1}, got {k!r}")
        _, idx = cKDTree(vertices).query(vertices, k=k + 1)
        # drop the vertex itself (normally the first hit; duplicates may reorder it)
        idx = np.asarray(idx)
        own = idx == np.arange(n)[:, None]
        keep = ~own
        drop_last = ~own.any(axis=1)  # the vertex was not among the hits: drop the farthest
        keep[drop_last, -1] = False
        self._neighbours = idx[keep].reshape(n, k)
        rows = np.repeat(np.arange(n), k)
        S = sp.csr_matrix((np.ones(n * k, np.int8), (rows, self._neighbours.ravel())), shape=(n, n))
        S = S + S.T
        S.data[:] = 1
        self.support = S.astype(np.int8).tocsr()
        self.valid = np.ones(n, dtype=bool)
        self.k = int(k)
        weights = sp.csr_matrix((np.full(n * k, 1.0 / k), (rows, self._neighbours.ravel())), shape=(n, n))
        self.radial_weights_t = weights.T.tocsr()

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return _radii(points)[self._neighbours].mean(axis=1)

    def describe(self) -> dict:
        return {"operator": self.name, "k": self.k}
