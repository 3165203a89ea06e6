"""``heat``: ``H`` = ``r`` smoothed by implicit heat flow over the surface (beyond the paper).

The paper's operators average a vertex's ring-1 neighbours, whose distance is the mesh's
edge length: after decimation a survivor's ``d_r`` is measured against farther neighbours
and changes.  Here ``H`` solves one implicit step of the heat equation on the surface,

    (M + τ L) H = M r,        τ = (scale · √A)²,

with the cotangent Laplacian ``L``, the lumped (one-third ring) vertex areas ``M`` and
the total surface area ``A``.  Both are consistent discretisations of the surface's
Laplace–Beltrami operator and area, so ``H`` estimates the same smooth function of the
surface at any resolution, and ``d_r = r − H`` is the detail of ``r`` below the length
``scale·√A`` (how it holds under decimation: ``docs/robust.md``).

The price: the cotangent weights and areas move with the vertices that embedding moves, so a
marked mesh read with its own operator is not quite the mesh that was embedded;
``spoa-robust``'s ``refresh`` corrects for it where the SNR target leaves room.

``H`` is linear in ``r`` (the factorised ``M + τL`` is built once per mesh), satisfies
eq 6 (``L`` is scale-free, ``M`` and ``τ`` scale alike) and is rotation invariant, but
its weights are dense: there is no sparse ``W``, so ``spoa-robust``'s scale embedding
solves for it iteratively.  Vertices in no face (or in faces of zero area only) get NaN.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ..errors import InsufficientVerticesError
from ..geometry import cotangent_laplacian, vertex_adjacency, vertex_areas
from ..params import param
from .base import NeighbourhoodOperator, _radii, check_length_share, register_operator


@register_operator("heat")
class HeatOperator(NeighbourhoodOperator):
    """``H`` = ``r`` after implicit heat flow for ``τ = (scale·√A)²`` (see the module notes).

    Parameters
    ----------
    vertices, faces : the mesh (a triangle mesh: the operator needs faces)
    scale : float
        Smoothing length as a share of √(surface area), in (0, 1]; default 0.015.

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = data.load("bunny-small")
    >>> op = HeatOperator(mesh.vertices, mesh.faces)
    >>> points = mesh.vertices - mesh.vertices.mean(axis=0)
    >>> bool(abs(op(points) - op(2.0 * points) / 2.0).max() < 1e-9)  # eq 6
    True
    """

    uses_points = False
    local = False  # every vertex's H reads every r, its own included
    PARAMETERS = (param("scale", "float", "smoothing length as a share of √(surface area)", low=0, high=1,
                        open_low=True),)

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, scale: float = 0.015) -> None:
        scale = check_length_share("heat", scale)
        if faces.size == 0:
            raise InsufficientVerticesError("heat operator: the mesh has no faces (a point cloud); use knn")
        n = vertices.shape[0]
        mass = vertex_areas(vertices, faces)
        self.valid = mass > 0
        self._index = np.flatnonzero(self.valid)
        area = float(mass.sum())
        self.scale = float(scale)
        self.tau = (self.scale * np.sqrt(area)) ** 2
        L = cotangent_laplacian(vertices, faces)[self._index][:, self._index]
        self._mass = mass[self._index]
        self._factor = splu((sp.diags(self._mass) + self.tau * L).tocsc())
        self._n = n
        self._faces = faces
        self._support: sp.csr_matrix | None = None

    @property
    def support(self) -> sp.csr_matrix:
        """Ring-1 adjacency: where ``H`` reads most (its weights reach every vertex, decaying;
        ``local`` is False)."""
        if self._support is None:
            self._support = vertex_adjacency(self._faces, self._n)
        return self._support

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.with_radii(points, _radii(points))

    def with_radii(self, points: np.ndarray | None, radii: np.ndarray) -> np.ndarray:
        out = np.full(self._n, np.nan)
        out[self._index] = self._factor.solve(self._mass * np.asarray(radii, dtype=np.float64)[self._index])
        return out

    def apply_linear(self, radii: np.ndarray) -> np.ndarray:
        """``S r`` for the linear map ``H = S r`` (0 where ``H`` is undefined)."""
        return np.nan_to_num(self.with_radii(None, radii))

    def describe(self) -> dict:
        return {"operator": self.name, "scale": self.scale, "tau": self.tau}
