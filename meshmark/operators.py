"""Neighbourhood operators ``H`` (Sec. 2.6): a prediction of a vertex's ``r`` from its
neighbours.

Every operator is built once per mesh (connectivity, neighbour lists) and then applied
to vertex positions as often as needed: SPOA's embedding moves vertices and
recomputes ``H`` many times.  Positions are given relative to the frame centre, so an
operator sees only rotation-invariant quantities and satisfies eq 6,
``H(γ·mesh) = γ·H(mesh)``.  A vertex without a neighbourhood gets ``NaN`` and takes no
part in embedding or detection.

Registered names: ``mean`` (eq 11), ``median``, ``knn``, and — in
:mod:`meshmark.surface_operators` — ``quadric`` (eq 15) and ``bezier`` (eq 12–14); beyond the
paper, ``ball-plane`` and ``ball-mean`` (:mod:`meshmark.ball_operators`) and ``heat``
(:mod:`meshmark.heat_operator`).

Examples
--------
>>> from meshmark import data
>>> mesh = data.load("bunny-small")
>>> H = build_operator("mean", mesh.vertices, mesh.faces)
>>> points = mesh.vertices - mesh.vertices.mean(axis=0)
>>> h = H(points)
>>> h.shape == (mesh.n_vertices,)
True
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from . import compiled
from .errors import ConfigError
from .neighbourhood import degrees, unique_edges, vertex_adjacency
from .registry import class_registrar
from .rows import norms

_OPERATORS: dict[str, type[NeighbourhoodOperator]] = {}


def register_operator(name: str) -> Callable[[type], type]:
    """Class decorator: make an operator available to :func:`build_operator` by name."""
    return class_registrar(_OPERATORS, name)


#: built-in operators registered by other modules, imported only when named: a default
#: embedding (``mean``) then never loads scipy.spatial (~0.2 s of a command-line call)
_BUILTIN_MODULES = {
    "quadric": "surface_operators",
    "bezier": "surface_operators",
    "ball-mean": "ball_operators",
    "ball-plane": "ball_operators",
    "heat": "heat_operator",
}


def operator_names() -> list[str]:
    for module in set(_BUILTIN_MODULES.values()):
        _load_builtin(module)
    return sorted(_OPERATORS)


def _load_builtin(module: str) -> None:
    """Import a module of :data:`_BUILTIN_MODULES`, which registers its operators."""
    importlib.import_module(f"{__package__}.{module}")


def build_operator(name: str, vertices: np.ndarray, faces: np.ndarray, **params) -> NeighbourhoodOperator:
    """Build a registered operator for one mesh.

    Parameters
    ----------
    name : str
        ``"mean"``, ``"median"``, ``"knn"``, ``"quadric"`` or ``"bezier"``.
    vertices, faces : arrays of the mesh (faces may be empty for ``knn``).
    **params : operator options (e.g. ``k`` for ``knn``).
    """
    if name not in _OPERATORS and name in _BUILTIN_MODULES:
        _load_builtin(_BUILTIN_MODULES[name])
    if name not in _OPERATORS:
        raise ConfigError(f"unknown operator {name!r}; choose one of {', '.join(operator_names())}")
    try:
        return _OPERATORS[name](np.asarray(vertices, np.float64), np.asarray(faces), **params)
    except TypeError as exc:
        raise ConfigError(f"operator {name!r}: {exc}") from None


class NeighbourhoodOperator(ABC):
    """Base class: ``H(points) -> (n,)`` with NaN where a vertex has no neighbourhood.

    Attributes
    ----------
    support : (n, n) CSR 0/1 matrix
        Symmetric: which vertices ``H`` of each vertex reads.  POA labels a marked
        vertex's support 2 so that its ``H`` stays exactly as embedded.
    valid : (n,) bool
        Vertices with a neighbourhood.
    """

    name: str = "base"
    support: sp.csr_matrix
    valid: np.ndarray
    #: for operators linear in ``r`` (``H = W @ r``): ``W.T`` as CSR, so that a change of
    #: a few radii updates ``H`` in time proportional to their neighbourhoods; else None
    radial_weights_t: sp.csr_matrix | None = None

    @abstractmethod
    def __call__(self, points: np.ndarray) -> np.ndarray: ...

    def describe(self) -> dict:
        return {"operator": self.name}

    #: False when ``H`` depends on the radii alone, so that :meth:`with_radii` takes
    #: ``points=None``
    uses_points: bool = True

    #: True when ``H`` of a vertex reads only its ``support`` and not its own ``r`` (POA needs
    #: that); False for operators whose weights reach every vertex (``heat``)
    local: bool = True

    def with_radii(self, points: np.ndarray | None, radii: np.ndarray) -> np.ndarray:
        """``H(points)`` when the caller already has ``radii = |points|`` (same result);
        ``points`` may be None if :attr:`uses_points` is False."""
        return self(points)

    #: True when :meth:`linearised` builds a new, linear operator (else it returns the operator)
    linearises: bool = False

    def linearised(self, points: np.ndarray) -> NeighbourhoodOperator:
        """The operator an embedding uses on the mesh at ``points``: the operator itself, or, for
        one that is not linear in ``r`` (``bezier``), a linear one with its weights found at
        ``points`` and kept fixed (embedding moves vertices by a relative 1e-6…1e-4)."""
        return self

    def update(self, H: np.ndarray, points: np.ndarray, moved: np.ndarray, delta_r: np.ndarray) -> np.ndarray:
        """``H`` after the radii of ``moved`` changed by ``delta_r``, and the vertices it changed
        (possibly repeated).

        Linear operators update in place in time proportional to the moved vertices'
        neighbourhoods; the others recompute ``H`` from ``points`` (already moved).
        """
        Wt = self.radial_weights_t
        if Wt is None:
            return self(points), np.arange(H.size)
        lo, hi = Wt.indptr[moved], Wt.indptr[moved + 1]
        counts = hi - lo
        flat = np.repeat(lo - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
        targets = Wt.indices[flat]
        change = Wt.data[flat] * np.repeat(delta_r, counts)
        if targets.size > H.size // 16:  # many moves: one bincount beats np.add.at
            H += np.bincount(targets, weights=change, minlength=H.size)
        else:
            np.add.at(H, targets, change)
        return H, targets


class LinearisedOperator(NeighbourhoodOperator):
    """``H = W r`` with a fixed sparse ``W``: a surface operator's weights found once on a mesh.

    Parameters
    ----------
    W : (n, n) sparse
        Row ``i`` holds the weights of the radii that ``H`` of vertex ``i`` reads.
    support : (n, n) CSR 0/1
        The operator's neighbourhoods (the source operator's ``support``).
    valid : (n,) bool
    source : dict
        The source operator's :meth:`describe`.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> W = sp.csr_matrix(np.array([[0.0, 1.0], [0.5, 0.0]]))
    >>> op = LinearisedOperator(W, (W != 0).astype(np.int8), np.array([True, True]), {"operator": "x"})
    >>> op.with_radii(None, np.array([2.0, 4.0])).tolist()
    [4.0, 1.0]
    """

    uses_points = False

    def __init__(self, W: sp.spmatrix, support: sp.csr_matrix, valid: np.ndarray, source: dict) -> None:
        self.W = sp.csr_matrix(W)
        self.W.sort_indices()
        self.radial_weights_t = self.W.T.tocsr()
        self.support = support
        self.valid = np.asarray(valid, dtype=bool)
        self.name = source.get("operator", "linearised")
        self._source = dict(source)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.with_radii(points, _radii(points))

    def with_radii(self, points: np.ndarray | None, radii: np.ndarray) -> np.ndarray:
        return np.where(self.valid, self.W @ np.asarray(radii, dtype=np.float64), np.nan)

    def describe(self) -> dict:
        return {**self._source, "linearised": True}


def _radii(points: np.ndarray) -> np.ndarray:
    return norms(points)


@register_operator("mean")
class MeanOperator(NeighbourhoodOperator):
    """Mean ``r`` of the ring-1 neighbours, the vertex itself excluded (eq 11).

    Kept as the edge list: ``H`` is two weighted bincounts over the edges, and the
    sparse matrices (``support``, ``radial_weights_t``) are built only if asked for
    (POA and embedding need them, detection does not).  While the compiled kernels are
    active (:mod:`meshmark.compiled`) the edges, the adjacency and ``H`` come from
    :mod:`meshmark._ring_kernel` instead: the same values, bit for bit.
    """

    uses_points = False
    #: below this the kernel's buckets lose to numpy's sort of the edge keys, which then fits
    #: in cache (measured: 4.8 against 3.4 ms on the Bunny, 18 against 31 ms at 139k vertices)
    compiled_min_vertices = 100_000

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        n = vertices.shape[0]
        self._n = n
        self._support: sp.csr_matrix | None = None
        self._weights_t: sp.csr_matrix | None = None
        self._kernel = None
        if compiled.active(n, min_vertices=self.compiled_min_vertices):
            from . import _ring_kernel

            self._kernel = _ring_kernel
            F = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
            indptr, indices, self._u, self._v = _ring_kernel.ring_one(F, n)
            if indptr[-1] < np.iinfo(np.int32).max:
                indptr = indptr.astype(np.int32)  # as scipy's own CSR
            ones = np.ones(indices.size, dtype=np.int8)
            self._support = sp.csr_matrix((ones, indices, indptr), shape=(n, n))
            deg = np.diff(indptr)
        else:
            self._u, self._v = unique_edges(faces, n)
            deg = np.bincount(self._u, minlength=n) + np.bincount(self._v, minlength=n)
        self.valid = deg > 0
        with np.errstate(divide="ignore"):
            self._inv_degree = np.where(self.valid, 1.0 / np.maximum(deg, 1), np.nan)

    @property
    def support(self) -> sp.csr_matrix:
        if self._support is None:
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

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, k: int = 8) -> None:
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
