"""The quadric operator (eq 15) and the plumbing shared with the Bezier operator (eq 12–14).

A surface is fitted to a vertex's neighbours (the vertex itself excluded) and intersected
with the ray from the frame centre ``O = (0, 0, 0)`` through the vertex; ``H`` is the ``r``
of the intersection.  All per-mesh work that does not depend on positions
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

import numpy as np
import scipy.sparse as sp

from ..errors import ConfigError
from ..geometry import degrees, ring_adjacency, vertex_adjacency
from ..params import param
from .base import NeighbourhoodOperator, register_operator
from .ring import MeanOperator

#: neighbour slots (rows × padded width) handled per chunk: bounds the memory of a call
CHUNK_SLOTS = 1 << 18
_SQRT2 = np.sqrt(2.0)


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
        self.support = ring_adjacency(ring1, int(depth))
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

    PARAMETERS = (
        param("depth", "int", "connectivity depth of the neighbourhood (2: ring-2, the vertex excluded)",
              low=1),
        param("form", "str", "implicit: eq 15's ten coefficients; height: a height field over the tangent "
              "plane", choices=("implicit", "height")),
        param("fit", "str", "form=implicit: how the least-squares problem is normalised",
              choices=("gradient", "taubin", "algebraic")),
        param("full_fit_ratio", "float", "fit=gradient: keep the z terms where they cut the residual by this "
              "factor", low=0),
        param("root", "str", "which intersection: the one nearest the vertex's r, or nearest the "
              "neighbourhood's centre", choices=("vertex", "centre")),
        param("min_neighbours", "int", "fewer neighbours fall back to eq 11 (default 9 for implicit, 6 for "
              "height)", low=6, also=(None,)),
        param("max_offset", "float", "an intersection farther than this many mean neighbour distances "
              "falls back to eq 11", low=0, open_low=True),
        param("min_incidence", "float", "fall back where the ray meets the surface at |cos| below this",
              low=0, high=1, open_high=True),
        param("eigen_gap", "float", "fit=taubin or algebraic: fall back unless λ1 ≤ eigen_gap·λ2", low=0,
              high=1, open_low=True),
    )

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
