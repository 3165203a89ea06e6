"""The Bezier operator, eq 12–14: a tensor-product cubic Bezier patch over the depth-3
neighbourhood, cut by the ray from the centre through the vertex.

The default fits the patch to the neighbours by least squares (:mod:`.bezier_fit`); the paper's
literal construction, the neighbours as control points, is ``fit="control-points"``.  How the
paper is read, and why the default departs from the literal reading, is in ``docs/method.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from .. import compiled
from ..errors import ConfigError
from ..geometry import ring_adjacency
from ..params import param
from ..rows import norms
from .base import LinearisedOperator, NeighbourhoodOperator, register_operator
from .bezier_fit import mesh_axes, patch_rows
from .ring import MeanOperator
from .surface import _padded_neighbours, _ray, _row_chunks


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
#: the least-squares patch's chart: heights along the ray over the orthogonal projection (the
#: default), or ``r`` over the central projection from the frame's centre
BEZIER_PROJECTIONS = ("orthogonal", "central")


@register_operator("bezier")
class BezierOperator(NeighbourhoodOperator):
    """Tensor-product cubic Bezier patch over the depth-3 neighbourhood, cut by the ray (eq 12–14).

    Both readings build the patch in the frame of the ray from the centre through the vertex
    (the paper's "(x, y) plane" is taken as the plane perpendicular to the ray, the in-plane
    axes as the principal axes of the projected neighbours) with 4×4 control points ordered as
    Fig. 2 orders them, and return the ``r`` of the ray's intersection with the patch (eq 14).

    * ``fit="least-squares"`` (default): the control points lie on a regular 4×4 grid over the
      box of the projected neighbours and their heights are fitted to *all* the neighbours by
      least squares (:mod:`meshmark.operators.bezier_fit`), with a small ridge on the patch's
      cubic terms.  The patch then passes through the neighbours' surface, so ``d_r`` has no
      systematic sign, as SPOA's eq 19 assumes.  The ray meets the patch at the grid's origin,
      so ``H`` is a weighted sum of the neighbours' heights.  ``projection="orthogonal"``
      (default): heights along the ray over the plane perpendicular to it, exact on a plane;
      ``projection="central"``: the neighbours' ``r`` over their projection from the centre,
      exact on a sphere about the centre, with weights that only the neighbours' directions set
      (the sign balance and the two projections' Table 2 are compared in ``docs/method.md``).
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

    Embedding moves vertices along their rays by a relative 1e-6…1e-4, so it uses the patch's
    weights found on the mesh to be marked (:meth:`linearised`; exact for the central projection
    while the frame's centre stays), read anew where the vertices have moved; detection fits the
    suspect mesh.
    The least-squares fit runs compiled whenever numba can be imported (and
    ``MESHMARK_COMPILED`` is not ``never``).

    Parameters
    ----------
    vertices, faces : arrays of the mesh.
    depth : int
        Connectivity depth of the neighbourhood (3 as in the paper).
    fit : {"least-squares", "control-points"}
    projection : {"orthogonal", "central"}
        ``least-squares``: the chart the patch is fitted in.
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
    PARAMETERS = (
        param("depth", "int", "connectivity depth of the neighbours the patch is fitted to (3 in the paper)",
              low=1),
        param("fit", "str", "least-squares: the patch fitted to the neighbours; control-points: the paper's "
              "literal construction", choices=BEZIER_FITS),
        param("projection", "str", "least-squares: orthogonal: heights along the ray over the plane "
              "perpendicular to it; central: r over the neighbours' projection from the centre",
              choices=BEZIER_PROJECTIONS),
        param("ridge", "float", "least-squares: weight of the ridge on the cubic terms (0: none)", low=0,
              high=1000),
        param("max_iterations", "int", "control-points: Newton iterations per start", low=1),
        param("tolerance", "float", "control-points: convergence, relative to the control points' RMS "
              "distance from the ray", low=0, high=1, open_low=True, open_high=True),
    )

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        depth: int = 3,
        fit: str = "least-squares",
        projection: str = "orthogonal",
        ridge: float = 1e-3,
        max_iterations: int = 30,
        tolerance: float = 1e-10,
    ) -> None:
        if fit not in BEZIER_FITS:
            raise ConfigError(f"bezier operator: fit must be one of {', '.join(BEZIER_FITS)}; got {fit!r}")
        if projection not in BEZIER_PROJECTIONS:
            raise ConfigError(f"bezier operator: projection must be one of {', '.join(BEZIER_PROJECTIONS)}; "
                              f"got {projection!r}")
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
        self.projection = projection
        self.central = projection == "central"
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
                from ..compiled.bezier import ring_support

                n = ring1.shape[0]
                indptr, indices = ring_support(ring1.indptr, ring1.indices, self.depth)
                S = sp.csr_matrix((np.ones(indices.size, np.int8), indices, indptr), shape=(n, n))
                S.has_sorted_indices = False
                S.sort_indices()
                self._support = S
            else:
                self._support = ring_adjacency(ring1, self.depth)
        return self._support

    @property
    def n_fit_candidates(self) -> int:
        """Vertices with enough neighbours for a patch."""
        return int(self._candidates().size)

    def _candidates(self) -> np.ndarray:
        """Valid vertices with enough neighbours for a patch, ascending."""
        counts = np.diff(self.support.indptr)
        return np.flatnonzero(self.valid & (counts >= self.min_neighbours))

    # ---- the patch of every row: H, and its weights on the neighbours' r ----------------
    def _patches(self, points: np.ndarray, want_weights: bool = True):
        """``(rows, H, entries)`` for the rows whose patch is defined; ``entries`` =
        ``(row, neighbour, coefficient)``, flat, for ``H[row] = Σ coefficient · r[neighbour]``
        (None without ``want_weights``)."""
        if self._kernel and not want_weights:
            from ..compiled.bezier import patch_rings

            ring1 = self._fallback.support
            H, ok = patch_rings(points, self.axes, ring1.indptr, ring1.indices, self.depth, self.ridge,
                                self.central)
            rows = np.flatnonzero(ok & self.valid)
            return rows, H[rows], None
        rows_all = self._candidates()  # numpy; the compiled weights are :meth:`_linearised_compiled`'s
        counts = np.diff(self.support.indptr)
        parts = [self._fit_rows(points, rows, self.axes) for rows in _row_chunks(counts, rows_all)]
        if not parts:
            none = np.zeros(0, np.int64)
            return none, np.zeros(0), (none, none, np.zeros(0))
        rows = np.concatenate([p[0] for p in parts])
        H = np.concatenate([p[1] for p in parts])
        entries = tuple(np.concatenate([p[2][k] for p in parts]) for k in range(3))
        return rows, H, entries

    def _fit_rows(self, points: np.ndarray, rows: np.ndarray, axes: np.ndarray):
        """One chunk of rows: ``(rows, H, entries)`` of those with a patch."""
        idx, mask = _padded_neighbours(self.support, rows)
        if self.fit == "least-squares":
            H, weights, heights, ok = patch_rows(points, idx, mask, rows, self.ridge, axes, self.central)
            used = mask & ok[:, None]
            if self.central:  # H = Σ g r
                coefficients = weights
            else:  # H = Σ g·along = Σ (g·along/r) r
                with np.errstate(invalid="ignore", divide="ignore"):
                    coefficients = weights * heights / norms(points)[idx]
        else:
            H, weights, along, used, ok = self._control_point_rows(points, idx, mask, rows)
            used = used & ok[:, None]
            with np.errstate(invalid="ignore", divide="ignore"):  # H = Σ w·along = Σ (w·along/r) r
                coefficients = weights * along / norms(points)[idx]
        row_of = np.broadcast_to(rows[:, None], idx.shape)
        return rows[ok], H[ok], (row_of[used], idx[used].astype(np.int64), coefficients[used])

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
        when it moves along its ray, and its weight hardly does; ``projection="central"``:
        ``g_k`` itself, which only the directions set), or the ring-1 mean's ``1/deg`` where the
        vertex falls back to eq 11.  ``W r = H(points)`` at ``points``.
        """
        points = np.asarray(points, dtype=np.float64)
        if self._kernel:
            return self._linearised_compiled(points)
        rows, _, entries = self._patches(points)
        return self._linearised_from(points, rows, entries)

    def _linearised_from(self, points: np.ndarray, rows: np.ndarray, entries: tuple) -> NeighbourhoodOperator:
        """:meth:`linearised` from the numpy patches' rows and ``(row, neighbour, coefficient)``."""
        row_of, neighbour, data = entries
        n = points.shape[0]
        fitted = self._record_fitted(rows, n)
        falls = np.flatnonzero(self.valid & ~fitted)
        mean = self._fallback.radial_weights_t.T.tocsr()[falls].tocoo()  # eq 11 rows
        W = sp.csr_matrix(
            (np.concatenate([data, mean.data]),
             (np.concatenate([row_of, falls[mean.row]]), np.concatenate([neighbour, mean.col]))),
            shape=(n, n),
        )
        return LinearisedOperator(W, self.support, self.valid, source=self.describe())

    def values_then_linearised(
        self, points: np.ndarray
    ) -> tuple[np.ndarray, Callable[[], NeighbourhoodOperator]]:
        """``H`` at ``points`` as :meth:`linearised` at ``points`` gives it (``W r`` there, to
        rounding; the patch over the support of every vertex, eq 11 where it falls back), and a
        function returning that operator from the same fit: the weights are kept (a few percent
        more than the values alone), so that a second round of an embedding fits no patch again."""
        points = np.asarray(points, dtype=np.float64)
        H = self._fallback(points)
        if self._kernel:
            rows_all, h, ok, weights, heights = self._compiled_fit(points)
            H[rows_all[ok]] = h[ok]
            self._record_fitted(rows_all[ok], H.shape[0])
            return H, lambda: self._assembled(points, rows_all, ok, weights, heights)
        rows, h, entries = self._patches(points)
        H[rows] = h
        self._record_fitted(rows, H.shape[0])
        return H, lambda: self._linearised_from(points, rows, entries)

    def _compiled_fit(self, points: np.ndarray):
        """The compiled patch of every candidate over its support: ``(rows, H, ok, weights,
        heights)`` (:func:`meshmark.compiled.bezier.patch_csr`)."""
        from ..compiled.bezier import patch_csr

        rows_all = self._candidates()
        S = self.support
        h, ok, weights, heights = patch_csr(points, self.axes, S.indptr, S.indices, rows_all, self.ridge,
                                            self.central)
        return rows_all, h, ok, weights, heights

    def _linearised_compiled(self, points: np.ndarray) -> NeighbourhoodOperator:
        """:meth:`linearised` with the compiled patch, ``W`` assembled as CSR by a kernel (the
        same matrix, entry for entry, without the COO round trip and the ring-1 transposes)."""
        rows_all, _, ok, weights, heights = self._compiled_fit(points)
        return self._assembled(points, rows_all, ok, weights, heights)

    def _assembled(self, points: np.ndarray, rows_all: np.ndarray, ok: np.ndarray, weights: np.ndarray,
                   heights: np.ndarray) -> NeighbourhoodOperator:
        """``W`` of :meth:`linearised` from the compiled patches of ``rows_all``."""
        from ..compiled.bezier import linearised_csr

        S = self.support
        n = points.shape[0]
        fitted = self._record_fitted(rows_all[ok], n)
        ring1 = self._fallback.support
        indptr, indices, data = linearised_csr(
            S.indptr, S.indices, rows_all, ok, weights, heights, norms(points), self.central,
            self.valid & ~fitted, ring1.indptr, ring1.indices, self._fallback.inverse_degree,
        )
        if indptr[-1] < np.iinfo(np.int32).max:
            indptr = indptr.astype(np.int32)  # as scipy's own CSR
        W = sp.csr_matrix((data, indices, indptr), shape=(n, n))
        W.has_sorted_indices = True  # the support's and the ring-1 rows ascend
        return LinearisedOperator(W, S, self.valid, source=self.describe())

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
            out["projection"] = self.projection
        else:
            out["max_iterations"] = self.max_iterations
        return out


def _is_real(value) -> bool:
    return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and math.isfinite(value)
