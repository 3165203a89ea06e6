"""``cotan``: ``H`` = ``r`` after one explicit step of heat flow over the surface (beyond the paper).

    H = r − τ M⁻¹ L r,        τ = (scale · √A)²,

with the cotangent Laplacian ``L``, the lumped (one-third ring) vertex areas ``M`` and the total
surface area ``A``: ``d_r = r − H = τ M⁻¹ L r`` is ``τ`` times the surface Laplacian of ``r``.  The
paper's operators average the ring-1 neighbours, whose distance is the mesh's edge length, so a
decimated mesh measures ``d_r`` against farther neighbours.  ``L`` and ``M`` are consistent
discretisations of the Laplace–Beltrami operator and of area, so ``M⁻¹ L r`` estimates the same
function of the surface at any resolution (``docs/robust.md``).  It is the first-order form of
:mod:`.heat`'s implicit step, and at the lengths that serve (a fraction of an edge) it reads the
same detail; unlike ``heat`` its weights are sparse (ring-1 and the vertex itself), so the scale
embedding solves a sparse system and detection needs no solve at all.

``τ`` only scales ``d_r``, so detection, which compares ``d_r`` with its own deviation, does not
depend on ``scale``; it keeps ``H`` close to ``r``.  ``H`` is linear in ``r`` (eq 6 holds: ``L``
is scale-free, ``M`` and ``τ`` scale alike) and rotation invariant.  The cotangent weights and
areas move with the vertices, so a marked mesh read with its own operator is not quite the mesh
that was embedded: ``spoa-robust``'s ``refresh`` corrects for it.  Vertices in no face of non-zero
area get NaN.

Examples
--------
>>> from meshmark import data
>>> from meshmark.operators import build_operator
>>> mesh = data.load("bunny-small")
>>> op = build_operator("cotan", mesh.vertices, mesh.faces)
>>> points = mesh.vertices - mesh.vertices.mean(axis=0)
>>> bool(abs(op(points) - op(2.0 * points) / 2.0).max() < 1e-12)  # eq 6
True
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InsufficientVerticesError
from ..geometry import cotangent_weights, edge_pattern
from ..params import param
from .base import NeighbourhoodOperator, _radii, check_length_share, register_operator

if TYPE_CHECKING:
    import scipy.sparse as sp

@register_operator("cotan")
class CotanOperator(NeighbourhoodOperator):
    """One explicit heat step, ``H = r − τ M⁻¹ L r`` with ``τ = (scale·√A)²`` (module notes).

    ``vertices`` and ``faces`` are a triangle mesh (faces are needed).  ``scale``, in (0, 1]
    (default 0.002), is the step's length as a share of √(surface area); it sets how far ``H``
    lies from ``r``, not what detection reads.
    """

    PARAMETERS = (param("scale", "float", "step length as a share of √(surface area); detection does "
                        "not depend on it", low=0, high=1, open_low=True),)
    uses_points = False
    local = False  # H of a vertex reads its own r

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, scale: float = 0.002) -> None:
        scale = check_length_share("cotan", scale)
        if faces.size == 0:
            raise InsufficientVerticesError("cotan operator: the mesh has no faces (a point cloud); use knn")
        n = vertices.shape[0]
        self._n = n
        self.scale = float(scale)
        self._u, self._v, corner_edge = edge_pattern(faces, n)
        self._w, face_area = cotangent_weights(vertices, faces, corner_edge, self._u.size)
        # one third of each face's area to each corner: the lumped mass
        mass = np.bincount(np.asarray(faces).ravel(), weights=np.repeat(face_area / 3.0, 3), minlength=n)
        self.valid = mass > 0
        self.tau = (self.scale * np.sqrt(float(mass.sum()))) ** 2
        with np.errstate(divide="ignore"):
            self._coef = np.where(self.valid, self.tau / np.where(self.valid, mass, 1.0), np.nan)
        self._support: sp.csr_matrix | None = None
        self._weights_t: sp.csr_matrix | None = None
        self._degree: np.ndarray | None = None

    @property
    def degree(self) -> np.ndarray:
        """``L``'s diagonal: per vertex the sum of its edges' cotangent weights."""
        if self._degree is None:
            n, u, v, w = self._n, self._u, self._v, self._w
            self._degree = np.bincount(u, weights=w, minlength=n) + np.bincount(v, weights=w, minlength=n)
        return self._degree

    @property
    def noise_gain(self) -> np.ndarray:
        """Per vertex, the standard deviation of ``d_r = τ M⁻¹ L r`` when ``r`` carries independent
        noise of unit variance: the 2-norm of row ``i`` of ``I − W``,
        ``τ/m_i · √((Σ_j w_ij)² + Σ_j w_ij²)`` (NaN where ``valid`` is False).

        Examples
        --------
        >>> from meshmark.operators import build_operator
        >>> tetrahedron = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        >>> op = build_operator("cotan", tetrahedron, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
        >>> W = op.radial_weights_t.T.toarray()  # H = W r
        >>> bool(np.allclose(op.noise_gain, np.linalg.norm(np.eye(4) - W, axis=1)))
        True
        """
        n, u, v, w = self._n, self._u, self._v, self._w
        squares = np.bincount(u, weights=w * w, minlength=n) + np.bincount(v, weights=w * w, minlength=n)
        return self._coef * np.sqrt(self.degree * self.degree + squares)

    def laplacian_of(self, radii: np.ndarray) -> np.ndarray:
        """``L r``: per vertex ``Σ_j w_ij (r_i − r_j)`` over its edges."""
        r = np.asarray(radii, dtype=np.float64)
        flow = self._w * (r[self._u] - r[self._v])
        return np.bincount(self._u, weights=flow, minlength=self._n) - np.bincount(
            self._v, weights=flow, minlength=self._n)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.with_radii(points, _radii(points))

    def with_radii(self, points: np.ndarray | None, radii: np.ndarray) -> np.ndarray:
        r = np.asarray(radii, dtype=np.float64)
        return r - self._coef * self.laplacian_of(r)  # H = r − τ M⁻¹ L r

    @property
    def support(self) -> sp.csr_matrix:
        """Ring-1 adjacency (``H`` also reads the vertex itself: ``local`` is False)."""
        if self._support is None:
            import scipy.sparse as sp

            rows = np.concatenate((self._u, self._v))
            cols = np.concatenate((self._v, self._u))
            ones = np.ones(rows.size, dtype=np.int8)
            self._support = sp.coo_matrix((ones, (rows, cols)), shape=(self._n, self._n)).tocsr()
        return self._support

    @property
    def radial_weights_t(self) -> sp.csr_matrix:
        """``W.T`` for ``H = W r``, ``W = I − τ M⁻¹ L`` (rows of vertices without area are 0)."""
        if self._weights_t is None:
            import scipy.sparse as sp

            n, u, v, w = self._n, self._u, self._v, self._w
            coef = np.nan_to_num(self._coef)
            diagonal = 1.0 - coef * self.degree
            diagonal[~self.valid] = 0.0
            index = np.arange(n)
            # W[i, j] = coef_i w_ij: listed as W.T, (column j, row i)
            rows = np.concatenate((index, v, u))
            cols = np.concatenate((index, u, v))
            data = np.concatenate((diagonal, coef[u] * w, coef[v] * w))
            self._weights_t = sp.coo_matrix((data, (rows, cols)), shape=(n, n)).tocsr()
        return self._weights_t

    def solve_side(self, side: np.ndarray, change: np.ndarray) -> np.ndarray:
        """``Δr`` on ``side`` with ``(I − W)_SS Δr = change``: ``(τ M⁻¹ L)_SS Δr = change``, i.e.
        ``L_SS Δr = change / (τ M⁻¹)_S``, a sparse symmetric solve (``L`` is positive
        semi-definite, a principal submatrix of it definite unless a whole component is on the
        side)."""
        import scipy.sparse as sp
        from scipy.sparse.linalg import spsolve

        n, m = self._n, side.size
        slot = np.full(n, -1, dtype=np.int64)
        slot[side] = np.arange(m)
        a, b = slot[self._u], slot[self._v]
        inner = (a >= 0) & (b >= 0)
        a, b, w = a[inner], b[inner], self._w[inner]
        index = np.arange(m)
        rows = np.concatenate((index, a, b))
        cols = np.concatenate((index, b, a))
        data = np.concatenate((self.degree[side], -w, -w))
        system = sp.csc_matrix((data, (rows, cols)), shape=(m, m))
        return spsolve(system, change / self._coef[side])

    def apply_linear(self, radii: np.ndarray) -> np.ndarray:
        """``W r`` (0 where ``H`` is undefined)."""
        return np.nan_to_num(self.with_radii(None, radii))

    def describe(self) -> dict:
        return {"operator": self.name, "scale": self.scale, "tau": self.tau}
