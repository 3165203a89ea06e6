"""Surface-fitting neighbourhood operators ``H`` (Sec. 2.6): ``quadric`` (eq 15) and
``bezier`` (eq 12–14).

Both fit a surface to a vertex's neighbours (the vertex itself excluded), intersect it
with the ray from the frame centre ``O = (0, 0, 0)`` through the vertex and return the
``r`` of the intersection.  All per-mesh work that does not depend on positions
(ring-k neighbour lists, chunks of rows) is done once in ``__init__``; ``__call__`` is
vectorised over all vertices (stacked small matrices, in row chunks of bounded size).

Only rotation-invariant constructions are used (frames built from the ray and from
the neighbours, norms invariant under rotation), and every length is measured in
units of the neighbourhood's own size, so eq 6, ``H(γ·points) = γ·H(points)``, holds
to rounding.  The fit never reads the vertex's own position: only its direction (the
ray) and, to choose between two intersections (Sec. 2.6: "the closest point"), its
``r``.  Moving a vertex radially therefore leaves its own ``H`` unchanged, as POA and
SPOA need (eq 4–5, 16), unless it switches which of two nearby intersections is
closer; ``QuadricOperator(root="centre")`` removes that dependence too.

Where a fit is ill-conditioned a vertex falls back to the ring-1 mean (eq 11); after
each call ``last_fitted`` marks the vertices whose ``H`` came from the surface, and
``last_fallbacks`` counts the valid others (both are in ``describe()``).

Examples
--------
>>> from meshmark import data
>>> from meshmark.operators import build_operator
>>> mesh = data.load("bunny-small")
>>> points = mesh.vertices - mesh.vertices.mean(axis=0)
>>> H = build_operator("quadric", mesh.vertices, mesh.faces)
>>> h = H(points)
>>> h.shape == (mesh.n_vertices,)
True
>>> H.describe()["last_fallbacks"] == H.last_fallbacks < mesh.n_vertices // 4
True
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from . import compiled
from .bezier_fit import mesh_axes, patch_rows
from .errors import ConfigError
from .neighbourhood import degrees, vertex_adjacency
from .operators import LinearisedOperator, MeanOperator, NeighbourhoodOperator, register_operator
from .rows import norms

#: neighbour slots (rows × padded width) handled per chunk: bounds the memory of a call
CHUNK_SLOTS = 1 << 18
_SQRT2 = np.sqrt(2.0)


def _ring_support(adjacency: sp.csr_matrix, depth: int) -> sp.csr_matrix:
    """Vertices within ``depth`` edges (itself excluded): the pattern of ``(A + I)^depth``.

    Same result as :func:`meshmark.neighbourhood.ring_adjacency`, but stays in CSR (no
    LIL round trip): for a 556k-vertex mesh at depth 3 about 1 s and 40 MB instead of
    8 s and 1.2 GB.
    """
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


def _row_chunks(counts: np.ndarray, rows: np.ndarray, budget: int | None = None) -> list:
    """Split ``rows`` into chunks of at most ``budget`` (default :data:`CHUNK_SLOTS`) padded
    neighbour slots.

    Rows are sorted by neighbour count first so that padding a chunk to its widest row
    wastes little memory.
    """
    budget = CHUNK_SLOTS if budget is None else budget
    rows = rows[np.argsort(counts[rows], kind="stable")]
    width = counts[rows]
    chunks = []
    start = 0
    while start < rows.size:
        stop_max = min(rows.size, start + max(1, budget // max(int(width[start]), 1)))
        stops = np.arange(start + 1, stop_max + 1)
        fits = (stops - start) * width[stops - 1] <= budget
        stop = int(stops[fits][-1]) if fits.any() else start + 1
        chunks.append(rows[start:stop])
        start = stop
    return chunks


def _padded_neighbours(support: sp.csr_matrix, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(idx, mask)``: neighbour indices of ``rows`` padded to the widest row."""
    starts = support.indptr[rows]
    counts = support.indptr[rows + 1] - starts
    width = int(counts.max()) if rows.size else 0
    slot = np.arange(width)
    mask = slot[None, :] < counts[:, None]
    pos = np.where(mask, starts[:, None] + slot[None, :], 0)
    idx = support.indices[pos] if support.indices.size else np.zeros(pos.shape, np.int64)
    return np.where(mask, idx, rows[:, None]), mask


def _ray(points_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(r, u)``: distance from the origin and unit direction of each vertex."""
    r = np.sqrt(np.einsum("ij,ij->i", points_rows, points_rows))
    with np.errstate(invalid="ignore", divide="ignore"):
        u = points_rows / r[:, None]
    return r, u


def _quadratic_roots(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Both real roots of ``a τ² + b τ + c = 0`` as ``(k, 2)`` (NaN where none).

    Cancellation-free form: ``q = -(b + sign(b)√D)/2``, roots ``q/a`` and ``c/q``; the
    second stays finite when ``a → 0`` (the quadric degenerates to a plane along the ray).
    """
    disc = b * b - 4.0 * a * c
    real = disc >= 0
    sign = np.where(b >= 0, 1.0, -1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = -0.5 * (b + sign * np.sqrt(np.where(real, disc, np.nan)))
        roots = np.stack([q / a, c / q], axis=1)
    roots[~np.isfinite(roots)] = np.nan
    return roots


def _nearest_root(roots: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The root nearest ``target`` per row (Sec. 2.6: "p is the closest point"), NaN if none."""
    gap = np.abs(roots - target[:, None])
    gap = np.where(np.isnan(gap), np.inf, gap)
    pick = np.argmin(gap, axis=1)
    return roots[np.arange(roots.shape[0]), pick]


class _FittedOperator(NeighbourhoodOperator):
    """Shared plumbing: ring-k support, row chunks, eq 11 fallback, fallback count."""

    min_neighbours: int

    def _setup(self, vertices: np.ndarray, faces: np.ndarray, depth: int) -> None:
        if not isinstance(depth, (int, np.integer)) or depth < 1:
            raise ConfigError(f"{self.name} operator: depth must be an integer >= 1, got {depth!r}")
        n = vertices.shape[0]
        ring1 = vertex_adjacency(faces, n)
        self._fallback = MeanOperator(vertices, faces)  # eq 11 where the fit is unusable
        self.support = _ring_support(ring1, int(depth))
        self.valid = self._fallback.valid.copy()
        self.depth = int(depth)
        counts = degrees(self.support)
        fit_rows = np.flatnonzero(self.valid & (counts >= self.min_neighbours))
        self._chunks = _row_chunks(counts, fit_rows)
        self.n_fit_candidates = int(fit_rows.size)
        self.last_fitted: np.ndarray | None = None
        self.last_fallbacks: int | None = None

    def _fit(self, points: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``H`` of every vertex from positions relative to the frame centre, (n,).

        NaN where a vertex has no neighbours; eq 11 where the fit is unusable.
        """
        points = np.asarray(points, dtype=np.float64)
        H = self._fallback(points)
        fitted = np.zeros(H.shape[0], dtype=bool)
        for rows in self._chunks:
            h, ok = self._fit(points, rows)
            H[rows[ok]] = h[ok]
            fitted[rows[ok]] = True
        self.last_fitted = fitted
        self.last_fallbacks = int(np.count_nonzero(self.valid & ~fitted))
        return H

    def describe(self) -> dict:
        n_valid = int(self.valid.sum())
        share = None
        if self.last_fallbacks is not None and n_valid:
            share = self.last_fallbacks / n_valid
        return {
            "operator": self.name,
            "depth": self.depth,
            "fit_candidates": self.n_fit_candidates,
            "last_fallbacks": self.last_fallbacks,
            "fallback_share": share,
        }


def _gradient_map() -> np.ndarray:
    """``(81, 16)`` map from the moments ``Σ p pᵀ`` of ``p = (x, y, z, 1)`` to the 9×9 gram
    ``Σ ∇m_a · ∇m_b`` of the gradients of the first nine eq 15 monomials of
    :meth:`QuadricOperator._implicit` (each gradient is linear in ``p``: ``∇m_a = C_a p``).
    """
    C = np.zeros((9, 3, 4))
    C[0, 0, 0] = C[1, 1, 1] = C[2, 2, 2] = 2.0  # x², y², z²
    C[3, 0, 1] = C[3, 1, 0] = _SQRT2  # √2·xy
    C[4, 0, 2] = C[4, 2, 0] = _SQRT2  # √2·xz
    C[5, 1, 2] = C[5, 2, 1] = _SQRT2  # √2·yz
    C[6, 0, 3] = C[7, 1, 3] = C[8, 2, 3] = 2.0  # 2x, 2y, 2z
    return np.einsum("adi,bdj->abij", C, C).reshape(81, 16)


_GRADIENT_MAP = _gradient_map()


def _lower_inverse(L: np.ndarray) -> np.ndarray:
    """Inverse of stacked lower-triangular matrices by forward substitution (a loop over the
    9 rows; much cheaper than a general batched inverse of many small matrices)."""
    k = L.shape[-1]
    inv = np.zeros_like(L)
    for i in range(k):
        row = -np.einsum("cj,cjm->cm", L[:, i, :i], inv[:, :i, :])
        row[:, i] += 1.0
        inv[:, i, :] = row / L[:, i, i, None]
    return inv


def _taubin(scatter: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Taubin fit from the 10×10 monomial scatter matrices: ``(eigenvalues (c, 9), coef (c, 10))``.

    Minimises ``cᵀ S c / cᵀ N c`` with ``N = Σ ∇m ∇mᵀ``.  The moments of ``p`` that
    ``N`` needs are already in ``S`` (its block of the monomials ``2x, 2y, 2z, 1``).
    """
    c = scatter.shape[0]
    undo = np.array([0.5, 0.5, 0.5, 1.0])  # the monomials are (2x, 2y, 2z, 1) = diag(2, 2, 2, 1) p
    moments = scatter[:, 6:10, 6:10] * undo[:, None] * undo[None, :]
    gram = (moments.reshape(c, 16) @ _GRADIENT_MAP.T).reshape(c, 9, 9)
    # exactly coplanar neighbours make the gram singular (z² has no gradient on z = 0):
    # a tiny rotation-invariant ridge keeps the Cholesky factor defined
    ridge = 1e-12 * np.trace(gram, axis1=1, axis2=2)
    gram = gram + ridge[:, None, None] * np.eye(9)
    # ρ enters f but not ∇f: eliminate it (Schur complement), then solve the generalised
    # problem  S' c = λ N c  through the Cholesky factor N = L Lᵀ
    s_rho = scatter[:, :9, 9]
    count = scatter[:, 9, 9]
    reduced = scatter[:, :9, :9] - s_rho[:, :, None] * s_rho[:, None, :] / count[:, None, None]
    L_inv = _lower_inverse(np.linalg.cholesky(gram))
    whitened = L_inv @ reduced @ L_inv.transpose(0, 2, 1)
    evals, evecs = np.linalg.eigh(0.5 * (whitened + whitened.transpose(0, 2, 1)))
    head = np.einsum("cba,cb->ca", L_inv, evecs[:, :, 0])  # c = L⁻ᵀ y
    rho = -np.einsum("ca,ca->c", s_rho, head) / count
    return evals, np.concatenate([head, rho[:, None]], axis=1)


def _tangent_frame(Q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(mean, normal, e1, e2)`` of the least-squares plane of the weighted points, (c, 3) each.

    The in-plane axes are not unique (nor are the signs); every use below gives the same
    result for any orthonormal in-plane basis (quadratic polynomials are closed under
    rotations and reflections of the plane), so the operators stay rotation invariant.
    """
    count = w.sum(axis=1)
    mean = np.einsum("ck,ckd->cd", w, Q) / count[:, None]
    centred = (Q - mean[:, None, :]) * w[..., None]
    _, frame = np.linalg.eigh(np.matmul(centred.transpose(0, 2, 1), centred))
    return mean, frame[:, :, 0], frame[:, :, 1], frame[:, :, 2]


@register_operator("quadric")
class QuadricOperator(_FittedOperator):
    """Least-squares quadric through the ring-``depth`` neighbours, cut by the ray (eq 15).

    The quadric ``α x² + β y² + γ z² + 2δ xy + 2ε xz + 2ζ yz + 2μ x + 2ν y + 2η z + ρ = 0``
    (eq 15; as printed it has ``2ζ·xy``, which must be ``2ζ·yz``) is fitted in local
    normalised coordinates (see :meth:`_local_frame`), and the ray ``τ·u`` gives the
    quadratic ``a τ² + b τ + c = 0``.

    Parameters
    ----------
    vertices, faces : arrays of the mesh.
    depth : int
        Connectivity depth of the neighbourhood (2: ring-2, the vertex excluded).
    form : {"implicit", "height"}
        ``"implicit"`` (default): the full 10-coefficient quadric of eq 15.
        ``"height"``: the quadric restricted to a height field
        ``z = a x² + b xy + c y² + d x + e y + f`` over the neighbours' least-squares
        tangent plane (6 coefficients; not exact on a sphere).
    fit : {"gradient", "taubin", "algebraic"}
        Implicit form only: how the least-squares problem, homogeneous in the 10
        coefficients, is normalised.  Nearly flat noisy patches are the hard case:
        the terms ``z², xz, yz`` of the tangent frame (``z`` along the normal) are then
        hardly determined by the data; fitted to noise they give double planes or a
        second sheet next to the patch (no real root, or two close roots).

        * ``"gradient"`` (default): ``∇f(0)·n = 1`` at the local centre, ``n`` the
          normal of the tangent plane; a linear least-squares problem in the other
          9 coefficients.  The three ``z`` terms are kept only where they cut the
          residual sum of squares of the height-field fit (``form="height"``) by the
          factor ``full_fit_ratio``: exact quadric data (a sphere) keep them, noise
          does not.
        * ``"taubin"``: minimise ``Σ f(w_i)² / Σ |∇f(w_i)|²`` (Taubin 1991, a
          generalised eigenproblem).
        * ``"algebraic"``: minimise ``Σ f(w_i)²`` with ``‖coefficients‖ = 1``, the
          eigenvector of the smallest eigenvalue of the 10×10 scatter matrix.
    full_fit_ratio : float
        ``fit="gradient"``: keep the ``z`` terms where ``RSS_full < full_fit_ratio ·
        RSS_height``.
    root : {"vertex", "centre"}
        Which of two intersections to keep.  ``"vertex"`` (default, Sec. 2.6: "p is
        the closest point"): the one nearest the vertex's own ``r``.  ``"centre"``: the
        one nearest the neighbourhood's centre on the ray; ``H`` then never depends on
        the vertex's own position.
    min_neighbours : int, optional
        Fewer neighbours fall back to eq 11 (default 9 for implicit, 6 for height).
    max_offset : float
        An intersection farther than this many mean neighbour distances from the
        neighbourhood's centre on the ray falls back to eq 11.
    min_incidence : float
        Fall back when the ray meets the fitted surface at a grazing angle,
        ``|cos(ray, surface normal)| < min_incidence`` (the error of ``H`` along the ray
        is the surface's normal error divided by that cosine).
    eigen_gap : float
        ``fit="taubin"`` or ``"algebraic"``: fall back unless ``λ1 <= eigen_gap · λ2``
        (the smallest eigenvalue well below the next one: a unique fit).

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = data.load("bunny-small")
    >>> H = QuadricOperator(mesh.vertices, mesh.faces)
    >>> h = H(mesh.vertices - mesh.vertices.mean(axis=0))
    >>> bool(np.isfinite(h[H.valid]).all()), H.describe()["form"]
    (True, 'implicit')
    """

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        depth: int = 2,
        form: str = "implicit",
        fit: str = "gradient",
        full_fit_ratio: float = 0.01,
        root: str = "vertex",
        min_neighbours: int | None = None,
        max_offset: float = 3.0,
        min_incidence: float = 0.2,
        eigen_gap: float = 0.5,
    ) -> None:
        choices = {"form": (form, ("implicit", "height")),
                   "fit": (fit, ("gradient", "taubin", "algebraic")),
                   "root": (root, ("vertex", "centre"))}
        for key, (value, allowed) in choices.items():
            if value not in allowed:
                raise ConfigError(
                    f"quadric operator: {key} must be one of {', '.join(allowed)}; got {value!r}"
                )
        floor = 9 if form == "implicit" else 6  # points needed to pin down 10 (6) coefficients
        self.min_neighbours = floor if min_neighbours is None else int(min_neighbours)
        if self.min_neighbours < floor:
            raise ConfigError(
                f"quadric operator: min_neighbours must be >= {floor} for form={form!r}, "
                f"got {min_neighbours!r}"
            )
        if not (max_offset > 0 and 0 <= min_incidence < 1 and 0 < eigen_gap <= 1
                and full_fit_ratio >= 0):
            raise ConfigError(
                "quadric operator: need max_offset > 0, 0 <= min_incidence < 1, "
                "0 < eigen_gap <= 1 and full_fit_ratio >= 0; got "
                f"{max_offset!r}, {min_incidence!r}, {eigen_gap!r}, {full_fit_ratio!r}"
            )
        self.form = form
        self.fit = fit if form == "implicit" else "gradient"
        self.full_fit_ratio = float(full_fit_ratio) if form == "implicit" else 0.0
        self.root = root
        self.max_offset = float(max_offset)
        self.min_incidence = float(min_incidence)
        self.eigen_gap = float(eigen_gap)
        self._setup(np.asarray(vertices, np.float64), faces, depth)

    def _local_frame(self, points: np.ndarray, rows: np.ndarray):
        """Neighbours in local normalised coordinates, for conditioning and eq 6.

        Centre: the point of the ray nearest the neighbours' centroid, so the ray
        passes through the local origin and the fit does not read the vertex's own
        position; unit: the mean neighbour distance from that centre.  Returns
        ``(Q, w, u, centre_t, scale, tau_vertex)``: a ray point ``t·u`` is the local
        point ``τ·u`` with ``t = centre_t + scale·τ``.
        """
        idx, mask = _padded_neighbours(self.support, rows)
        w = mask.astype(np.float64)
        count = w.sum(axis=1)
        P = points[idx]
        r, u = _ray(points[rows])
        centroid = np.einsum("ck,ckd->cd", w, P) / count[:, None]
        centre_t = np.einsum("cd,cd->c", centroid, u)
        D = P - (centre_t[:, None] * u)[:, None, :]
        scale = np.einsum("ck,ck->c", w, np.sqrt(np.einsum("ckd,ckd->ck", D, D))) / count
        with np.errstate(invalid="ignore", divide="ignore"):
            Q = D / scale[:, None, None]
            tau_vertex = (r - centre_t) / scale
        return Q, w, u, centre_t, scale, tau_vertex

    def _fit(self, points: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Q, w, u, centre_t, scale, tau_vertex = self._local_frame(points, rows)
        usable = np.isfinite(tau_vertex) & (scale > 0) & np.isfinite(u).all(axis=1)
        Q = np.where(usable[:, None, None], Q, 0.0)
        u = np.where(usable[:, None], u, 0.0)
        if self.fit == "gradient":
            coef = self._gradient_fit(Q, w)
            ok = np.isfinite(coef).all(axis=1)
        else:
            coef, ok = self._eigen_fit(Q, w)
        A = np.empty((coef.shape[0], 3, 3))
        A[:, [0, 1, 2], [0, 1, 2]] = coef[:, 0:3]
        A[:, [0, 0, 1], [1, 2, 2]] = A[:, [1, 2, 2], [0, 0, 1]] = coef[:, 3:6] / _SQRT2
        lin = coef[:, 6:9]
        # f(τu) = qᵀAq + 2bᵀq + ρ along the ray q = τu
        a = np.einsum("ci,cij,cj->c", u, A, u)
        b = 2 * np.einsum("cd,cd->c", lin, u)
        roots = _quadratic_roots(a, b, coef[:, 9])
        target = tau_vertex if self.root == "vertex" else np.zeros_like(tau_vertex)
        tau = _nearest_root(roots, np.where(usable, target, 0.0))
        ok &= usable & np.isfinite(tau) & (np.abs(tau) <= self.max_offset)
        if self.min_incidence > 0:
            # u·∇f at the root is the slope 2aτ + b of the ray quadratic
            tau0 = np.where(ok, tau, 0.0)
            grad = 2 * (np.einsum("cij,cj->ci", A, u) * tau0[:, None] + lin)
            with np.errstate(invalid="ignore", divide="ignore"):
                incidence = np.abs(2 * a * tau0 + b) / np.sqrt(np.einsum("cd,cd->c", grad, grad))
            ok &= incidence >= self.min_incidence
        return centre_t + scale * tau, ok

    def _gradient_fit(self, Q: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Eq 15 coefficients normalised by ``∇f(0)·n = 1`` (``fit="gradient"``), (c, 10).

        Works in the tangent frame ``(X, Y, Z)`` (``Z`` along the normal ``n``).  With
        ``b = n/2 + β1 e1 + β2 e2`` (``∇f(0) = 2b``), ``f(w_i) = 0`` becomes the linear
        least-squares problem ``Σ_j c_j m_j(w_i) = −Z_i`` in the 6 quadratic
        coefficients, ``β1, β2`` and ``ρ``.  A double plane through the centre has no
        gradient there, so this normalisation excludes it.
        """
        mean, normal, e1, e2 = _tangent_frame(Q, w)
        axes = np.stack([e1, e2, normal], axis=1)  # rows: the tangent-frame axes
        X, Y, Z = np.einsum("ckd,cad->cak", Q, axes).transpose(1, 0, 2)
        # columns: a height field (X², Y², √2·XY, 2X, 2Y, 1), then the Z terms
        design = np.stack(
            [X * X, Y * Y, _SQRT2 * X * Y, 2 * X, 2 * Y, np.ones_like(X),
             Z * Z, _SQRT2 * X * Z, _SQRT2 * Y * Z],
            axis=-1,
        ) * w[..., None]
        target = -Z * w
        gram = np.matmul(design.transpose(0, 2, 1), design)
        # a tiny ridge keeps the solve defined where the Z columns vanish (exactly flat
        # patches); a multiple of the identity commutes with rotations of the plane
        guard = 1e-12 * np.trace(gram[:, :6, :6], axis1=1, axis2=2) / 6
        gram = gram + guard[:, None, None] * np.eye(9)
        rhs = np.einsum("ckj,ck->cj", design, target)
        height = np.linalg.solve(gram[:, :6, :6], rhs[:, :6, None])[..., 0]
        sol = np.concatenate([height, np.zeros_like(height[:, :3])], axis=1)
        if self.full_fit_ratio > 0:
            full = np.linalg.solve(gram, rhs[..., None])[..., 0]
            rss_height = np.sum((np.einsum("ckj,cj->ck", design[..., :6], height) - target) ** 2, 1)
            rss_full = np.sum((np.einsum("ckj,cj->ck", design, full) - target) ** 2, 1)
            keep = rss_full < self.full_fit_ratio * rss_height
            sol = np.where(keep[:, None], full, sol)
        # back to the 10 eq 15 coefficients in the local (unrotated) coordinates
        A_frame = np.empty((sol.shape[0], 3, 3))
        A_frame[:, [0, 1, 2], [0, 1, 2]] = sol[:, [0, 1, 6]]
        A_frame[:, [0, 1], [1, 0]] = sol[:, 2:3] / _SQRT2
        A_frame[:, [0, 2], [2, 0]] = sol[:, 7:8] / _SQRT2
        A_frame[:, [1, 2], [2, 1]] = sol[:, 8:9] / _SQRT2
        A = axes.transpose(0, 2, 1) @ A_frame @ axes
        lin = 0.5 * normal + sol[:, 3:4] * e1 + sol[:, 4:5] * e2
        quad = np.concatenate(
            [A[:, [0, 1, 2], [0, 1, 2]], _SQRT2 * A[:, [0, 0, 1], [1, 2, 2]]], axis=1
        )
        return np.concatenate([quad, lin, sol[:, 5:6]], axis=1)

    def _eigen_fit(self, Q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq 15 coefficients of the Taubin or algebraic fit, (c, 10), and a uniqueness flag.

        The monomials carry √2 on the cross terms so that the coefficient norm
        ``‖A‖_F² + ‖b‖² + ρ²`` is rotation invariant (a plain ``‖(α..ρ)‖`` is not):
        the algebraic fit and the ridge of the Taubin fit then commute with rotations.
        """
        x, y, z = Q[..., 0], Q[..., 1], Q[..., 2]
        monomials = np.stack(
            [x * x, y * y, z * z, _SQRT2 * x * y, _SQRT2 * x * z, _SQRT2 * y * z,
             2 * x, 2 * y, 2 * z, np.ones_like(x)],
            axis=-1,
        ) * w[..., None]
        scatter = np.matmul(monomials.transpose(0, 2, 1), monomials)
        if self.fit == "algebraic":
            evals, evecs = np.linalg.eigh(scatter)
            coef = evecs[:, :, 0]
        else:
            evals, coef = _taubin(scatter)
        lam1 = np.maximum(evals[:, 0], 0.0)
        return coef, (evals[:, 1] > 0) & (lam1 <= self.eigen_gap * evals[:, 1])

    def describe(self) -> dict:
        out = super().describe()
        out.update(form=self.form, fit=self.fit, root=self.root, max_offset=self.max_offset,
                   min_incidence=self.min_incidence)
        if self.fit == "gradient":
            out["full_fit_ratio"] = self.full_fit_ratio
        else:
            out["eigen_gap"] = self.eigen_gap
        return out


def _bernstein3(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Bernstein polynomials (eq 13) and their derivatives, each ``(..., 4)``.

    Eq 13 as printed reads ``τ^k``; it must be ``τ^l``:
    ``b_{l,k}(τ) = C(k, l) τ^l (1 − τ)^(k−l)``, here with ``k = 3``.
    """
    s = 1.0 - tau
    value = np.stack([s**3, 3 * tau * s**2, 3 * tau**2 * s, tau**3], axis=-1)
    slope = np.stack(
        [-3 * s**2, 3 * s**2 - 6 * tau * s, 6 * tau * s - 3 * tau**2, 3 * tau**2], axis=-1
    )
    return value, slope


#: ``least-squares``: the patch fitted to the neighbours (the default); ``control-points``: the
#: neighbours themselves as control points, the paper's literal construction (biased inward)
BEZIER_FITS = ("least-squares", "control-points")


@register_operator("bezier")
class BezierOperator(NeighbourhoodOperator):
    """Tensor-product cubic Bezier patch over the depth-3 neighbourhood, cut by the ray (eq 12–14).

    Both readings build the patch in the frame of the ray from the centre through the vertex
    (the paper's "(x, y) plane" is taken as the plane perpendicular to the ray, the in-plane
    axes as the principal axes of the projected neighbours) with 4×4 control points ordered as
    Fig. 2 orders them, and return the ``r`` of the ray's intersection with the patch (eq 14).

    * ``fit="least-squares"`` (default): the control points lie on a regular 4×4 grid over the
      box of the projected neighbours and their heights along the ray are fitted to *all*
      the neighbours by least squares (:mod:`meshmark.bezier_fit`), with a small ridge on the
      patch's cubic terms.  The patch then passes through the neighbours' surface, so ``d_r``
      has no systematic sign, as SPOA's eq 19 assumes.  The ray meets the patch at its own
      foot, so ``H`` is a weighted sum of the neighbours' coordinates along the ray.
    * ``fit="control-points"``: the paper's literal construction.  The 16 neighbours nearest
      the ray are the control points; the intersection is found by Newton's method on
      ``(s, t)`` in ``[0, 1]²``, started from ``(½, ½)`` and from the parameters of the control
      point nearest the ray, keeping the root whose ``r`` is nearest the vertex's.  A Bezier
      patch does not pass through its interior control points: on a convex surface it lies
      inside them, and ``d_r`` is mostly positive (``docs/method.md``).

    Neither reads the vertex's own position beyond its direction (and, for
    ``control-points``, its ``r`` to choose a root), so a vertex moved along its ray keeps
    its ``H``.  Where the patch is undefined (fewer than 16 neighbours, the ray's foot outside
    their box, or no root) the vertex falls back to the ring-1 mean (eq 11).

    Embedding moves vertices by a relative 1e-6…1e-4 of ``r``, so it uses the patch's weights
    found once on the mesh to be marked (:meth:`linearised`); detection fits the suspect mesh.
    The least-squares fit runs compiled whenever numba can be imported (and
    ``MESHMARK_COMPILED`` is not ``never``).

    Parameters
    ----------
    vertices, faces : arrays of the mesh.
    depth : int
        Connectivity depth of the neighbourhood (3 as in the paper).
    fit : {"least-squares", "control-points"}
    ridge : float
        ``least-squares``: weight of the ridge on the cubic terms, relative to the mean
        diagonal of the normal equations (0 = none).
    max_iterations : int
        ``control-points``: Newton iterations per start.
    tolerance : float
        ``control-points``: convergence, the in-plane residual below ``tolerance`` × the RMS
        distance of the control points from the ray.

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = data.load("bunny-small")
    >>> H = BezierOperator(mesh.vertices, mesh.faces)
    >>> points = mesh.vertices - mesh.vertices.mean(axis=0)
    >>> h = H(points)
    >>> bool(np.isfinite(h[H.valid]).all()), H.last_fallbacks < mesh.n_vertices // 20
    (True, True)
    >>> W = H.linearised(points)  # eq 14's weights, fixed: H = W r
    >>> bool(np.abs(W.with_radii(None, np.linalg.norm(points, axis=1)) - h).max() < 1e-12)
    True
    """

    grid = 4  # 4×4 control points (Fig. 2)
    min_neighbours = 16
    linearises = True

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        depth: int = 3,
        fit: str = "least-squares",
        ridge: float = 1e-3,
        max_iterations: int = 30,
        tolerance: float = 1e-10,
    ) -> None:
        if fit not in BEZIER_FITS:
            raise ConfigError(f"bezier operator: fit must be one of {', '.join(BEZIER_FITS)}; got {fit!r}")
        if not isinstance(depth, (int, np.integer)) or isinstance(depth, bool) or depth < 1:
            raise ConfigError(f"bezier operator: depth must be an integer >= 1, got {depth!r}")
        if not _is_real(ridge) or not 0 <= ridge <= 1e3:
            raise ConfigError(f"bezier operator: ridge must be a number in [0, 1000], got {ridge!r}")
        if not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
            raise ConfigError(
                f"bezier operator: max_iterations must be an integer >= 1, got {max_iterations!r}"
            )
        if not _is_real(tolerance) or not 0 < tolerance < 1:
            raise ConfigError(f"bezier operator: tolerance must be in (0, 1), got {tolerance!r}")
        self.fit = fit
        self.depth = int(depth)
        self.ridge = float(ridge)
        self.max_iterations = int(max_iterations)
        self.tolerance = float(tolerance)
        vertices = np.asarray(vertices, np.float64)
        self._fallback = MeanOperator(vertices, faces)  # eq 11 where no patch
        self.valid = self._fallback.valid.copy()
        # the grid follows the mesh's principal axis (found here, once: H of a vertex then reads
        # only its neighbourhood)
        self.axes = mesh_axes(vertices - vertices.mean(axis=0))
        self._kernel = fit == "least-squares" and compiled.mode() != "never" and compiled.available()
        self._support: sp.csr_matrix | None = None
        self.last_fitted: np.ndarray | None = None
        self.last_fallbacks: int | None = None

    @property
    def support(self) -> sp.csr_matrix:
        """Vertices within ``depth`` edges (itself excluded), rows ascending."""
        if self._support is None:
            ring1 = self._fallback.support
            if self._kernel:
                from ._bezier_kernel import ring_support

                n = ring1.shape[0]
                indptr, indices = ring_support(ring1.indptr, ring1.indices, self.depth)
                S = sp.csr_matrix((np.ones(indices.size, np.int8), indices, indptr), shape=(n, n))
                S.has_sorted_indices = False
                S.sort_indices()
                self._support = S
            else:
                self._support = _ring_support(ring1, self.depth)
        return self._support

    @property
    def n_fit_candidates(self) -> int:
        """Vertices with enough neighbours for a patch."""
        return int(self._candidates().size)

    def _candidates(self) -> np.ndarray:
        """Valid vertices with enough neighbours for a patch, ascending."""
        counts = np.diff(self.support.indptr)
        return np.flatnonzero(self.valid & (counts >= self.min_neighbours))

    # ---- the patch of every row: H, and the weights of H = Σ g·along --------------------
    def _patches(self, points: np.ndarray, want_weights: bool = True):
        """``(rows, H, entries)`` for the rows whose patch is defined; ``entries`` =
        ``(row, neighbour, g, along)``, flat, for ``H[row] = Σ g·along`` (None without
        ``want_weights``)."""
        if self._kernel and not want_weights:
            from ._bezier_kernel import patch_rings

            ring1 = self._fallback.support
            H, ok = patch_rings(points, self.axes, ring1.indptr, ring1.indices, self.depth, self.ridge)
            rows = np.flatnonzero(ok & self.valid)
            return rows, H[rows], None
        rows_all = self._candidates()
        if self._kernel:
            from ._bezier_kernel import patch_csr

            S = self.support
            H, ok, weights, along = patch_csr(points, self.axes, S.indptr, S.indices, rows_all,
                                              self.ridge)
            sizes = np.diff(S.indptr)[rows_all]
            keep = np.repeat(ok, sizes)
            entries = (np.repeat(rows_all, sizes)[keep], _rows_members(S, rows_all)[keep],
                       weights[keep], along[keep])
            return rows_all[ok], H[ok], entries
        counts = np.diff(self.support.indptr)
        parts = [self._fit_rows(points, rows, self.axes) for rows in _row_chunks(counts, rows_all)]
        if not parts:
            none = np.zeros(0, np.int64)
            return none, np.zeros(0), (none, none, np.zeros(0), np.zeros(0))
        rows = np.concatenate([p[0] for p in parts])
        H = np.concatenate([p[1] for p in parts])
        entries = tuple(np.concatenate([p[2][k] for p in parts]) for k in range(4))
        return rows, H, entries

    def _fit_rows(self, points: np.ndarray, rows: np.ndarray, axes: np.ndarray):
        """One chunk of rows: ``(rows, H, entries)`` of those with a patch."""
        idx, mask = _padded_neighbours(self.support, rows)
        if self.fit == "least-squares":
            H, weights, along, ok = patch_rows(points, idx, mask, rows, self.ridge, axes)
            used = mask & ok[:, None]
        else:
            H, weights, along, used, ok = self._control_point_rows(points, idx, mask, rows)
            used = used & ok[:, None]
        row_of = np.broadcast_to(rows[:, None], idx.shape)
        return rows[ok], H[ok], (row_of[used], idx[used].astype(np.int64), weights[used], along[used])

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``H`` of every vertex from positions relative to the frame centre, (n,).

        NaN where a vertex has no neighbours; eq 11 where the patch is undefined.
        """
        points = np.asarray(points, dtype=np.float64)
        H = self._fallback(points)
        rows, h, _ = self._patches(points, want_weights=False)
        H[rows] = h
        self._record_fitted(rows, H.shape[0])
        return H

    def _record_fitted(self, rows: np.ndarray, n: int) -> np.ndarray:
        fitted = np.zeros(n, dtype=bool)
        fitted[rows] = True
        self.last_fitted = fitted
        self.last_fallbacks = int(np.count_nonzero(self.valid & ~fitted))
        return fitted

    def linearised(self, points: np.ndarray) -> NeighbourhoodOperator:
        """The operator ``H = W r`` with the patch weights found at ``points`` (eq 12–14), fixed.

        Row ``i`` of ``W`` holds ``g_k · along_k / r_k`` for the neighbours ``k`` of the patch
        of vertex ``i`` (``along_k = r_k (u_k · u_i)``: a neighbour's direction does not change
        when it moves along its ray, and its weight hardly does), or the ring-1 mean's
        ``1/deg`` where the vertex falls back to eq 11.  ``W r = H(points)`` at ``points``.
        """
        points = np.asarray(points, dtype=np.float64)
        rows, _, (row_of, neighbour, weights, along) = self._patches(points)
        n = points.shape[0]
        fitted = self._record_fitted(rows, n)
        falls = np.flatnonzero(self.valid & ~fitted)
        mean = self._fallback.radial_weights_t.T.tocsr()[falls].tocoo()  # eq 11 rows
        with np.errstate(invalid="ignore", divide="ignore"):
            data = weights * along / norms(points)[neighbour]
        W = sp.csr_matrix(
            (np.concatenate([data, mean.data]),
             (np.concatenate([row_of, falls[mean.row]]), np.concatenate([neighbour, mean.col]))),
            shape=(n, n),
        )
        return LinearisedOperator(W, self.support, self.valid, source=self.describe())

    def _control_point_rows(self, points: np.ndarray, idx: np.ndarray, mask: np.ndarray, rows: np.ndarray):
        """The literal patch (``fit="control-points"``) of each row: ``(H, weights, along, used, ok)``
        with the weights ``b_i(s) b_j(t)`` (eq 12) of the 16 control points at the intersection,
        on the slots of ``idx`` that they came from (``used``)."""
        g = self.grid
        c, K = idx.shape
        P = points[idx]
        r, u = _ray(points[rows])
        along_all = np.einsum("ckd,cd->ck", P, u)
        perp = P - along_all[..., None] * u[:, None, :]
        ray_distance = np.where(mask, np.einsum("ckd,ckd->ck", perp, perp), np.inf)
        if K < g * g:
            empty = np.zeros((c, K))
            return np.full(c, np.nan), empty, along_all, np.zeros((c, K), bool), np.zeros(c, bool)
        slot = np.argpartition(ray_distance, g * g - 1, axis=1)[:, : g * g]
        picked = np.take_along_axis(mask, slot, axis=1).all(axis=1)
        perp = np.take_along_axis(perp, slot[..., None], axis=1)
        along = np.take_along_axis(along_all, slot, axis=1)
        centred = perp - perp.mean(axis=1, keepdims=True)
        _, axes = np.linalg.eigh(np.matmul(centred.transpose(0, 2, 1), centred))
        # first axis: largest in-plane spread (the ray direction has none); reversing an axis
        # only reverses the grid, the same surface since b_{l,3}(1 − τ) = b_{3−l,3}(τ)
        e1 = axes[:, :, 2]
        e2 = np.cross(u, e1)
        X = np.einsum("ckd,cd->ck", perp, e1)
        Y = np.einsum("ckd,cd->ck", perp, e2)
        # Fig. 2's ordering: sort by x, split into 4 sets of 4, sort each set by y
        by_x = np.argsort(X, axis=1, kind="stable")
        X, Y, along, slot = (np.take_along_axis(v, by_x, axis=1).reshape(-1, g, g)
                             for v in (X, Y, along, slot))
        by_y = np.argsort(Y, axis=2, kind="stable")
        X, Y, along, slot = (np.take_along_axis(v, by_y, axis=2) for v in (X, Y, along, slot))
        XY = np.stack([X, Y], axis=1)
        tol = self.tolerance * np.sqrt(np.mean(X * X + Y * Y, axis=(1, 2)))
        nearest = np.argmin((X * X + Y * Y).reshape(c, -1), axis=1)
        greville = np.arange(g) / (g - 1)  # parameter at which control point i pulls most
        starts = [(np.full(c, 0.5), np.full(c, 0.5)), (greville[nearest // g], greville[nearest % g])]
        best = np.full(c, np.nan)
        best_gap = np.full(c, np.inf)
        best_w = np.zeros((c, g, g))
        for s0, t0 in starts:
            s, t, converged = self._newton(XY, s0, t0, tol)
            bs, _ = _bernstein3(s)
            bt, _ = _bernstein3(t)
            w = bs[:, :, None] * bt[:, None, :]
            h = np.einsum("cij,cij->c", w, along)  # eq 12 along the ray: r of the intersection (eq 14)
            gap = np.where(converged & (h > 0), np.abs(h - r), np.inf)
            better = gap < best_gap
            best = np.where(better, h, best)
            best_gap = np.where(better, gap, best_gap)
            best_w = np.where(better[:, None, None], w, best_w)
        ok = np.isfinite(best_gap) & picked
        weights = np.zeros((c, K))
        used = np.zeros((c, K), dtype=bool)
        flat_slot = slot.reshape(c, -1)
        np.put_along_axis(weights, flat_slot, best_w.reshape(c, -1), axis=1)
        np.put_along_axis(used, flat_slot, True, axis=1)
        return best, weights, along_all, used, ok

    def _newton(self, XY, s, t, tol):
        """Newton on ``(s, t)`` for ``Σ b_i(s) b_j(t) (X_ij, Y_ij) = 0``, clamped to [0, 1]².

        ``XY`` is ``(c, 2, 4, 4)``.  Returns the final ``(s, t)`` and which rows converged
        (in-plane residual ``<= tol``); rows that converged stop iterating.
        """
        s, t = s.copy(), t.copy()
        converged = np.zeros(s.shape[0], dtype=bool)
        active = np.arange(s.shape[0])
        for iteration in range(self.max_iterations + 1):
            bs, ds = _bernstein3(s[active])
            bt, dt = _bernstein3(t[active])
            net = XY[active]
            along_t = np.einsum("cxij,cj->cxi", net, bt)
            f = np.einsum("cxi,ci->cx", along_t, bs)
            done = np.einsum("cx,cx->c", f, f) <= tol[active] ** 2
            converged[active[done]] = True
            keep = ~done
            if not keep.any() or iteration == self.max_iterations:
                break
            active, f, bs, ds, bt, dt, net, along_t = (
                v[keep] for v in (active, f, bs, ds, bt, dt, net, along_t)
            )
            f_s = np.einsum("cxi,ci->cx", along_t, ds)
            f_t = np.einsum("cxij,ci,cj->cx", net, bs, dt)
            det = f_s[:, 0] * f_t[:, 1] - f_t[:, 0] * f_s[:, 1]
            with np.errstate(invalid="ignore", divide="ignore"):
                step_s = (f_t[:, 1] * f[:, 0] - f_t[:, 0] * f[:, 1]) / det
                step_t = (f_s[:, 0] * f[:, 1] - f_s[:, 1] * f[:, 0]) / det
            stuck = ~(np.isfinite(step_s) & np.isfinite(step_t))  # singular Jacobian
            s[active] = np.clip(s[active] - np.where(stuck, 0.0, step_s), 0.0, 1.0)
            t[active] = np.clip(t[active] - np.where(stuck, 0.0, step_t), 0.0, 1.0)
            active = active[~stuck]
            if active.size == 0:
                break
        return s, t, converged

    def describe(self) -> dict:
        n_valid = int(self.valid.sum())
        share = None
        if self.last_fallbacks is not None and n_valid:
            share = self.last_fallbacks / n_valid
        out = {"operator": self.name, "depth": self.depth, "last_fallbacks": self.last_fallbacks,
               "fallback_share": share, "control_points": self.grid * self.grid, "fit": self.fit}
        if self.fit == "least-squares":
            out["ridge"] = self.ridge
        else:
            out["max_iterations"] = self.max_iterations
        return out


def _rows_members(support: sp.csr_matrix, rows: np.ndarray) -> np.ndarray:
    """The neighbours of ``rows`` in one array, in CSR order."""
    lo, hi = support.indptr[rows], support.indptr[rows + 1]
    size = hi - lo
    flat = np.repeat(lo - np.cumsum(size) + size, size) + np.arange(int(size.sum()))
    return support.indices[flat].astype(np.int64)


def _is_real(value) -> bool:
    return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and math.isfinite(value)
