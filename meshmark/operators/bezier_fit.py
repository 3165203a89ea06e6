"""The least-squares Bezier patch of eq 12–14, vectorised over vertices (numpy).

For each vertex ``i`` the neighbours ``P_k`` (connectivity depth 3, the vertex excluded) are
expressed in the frame of the ray from the centre ``O`` through the vertex, direction ``u``, with
in-plane axes ``a, b``, in one of two charts:

* ``orthogonal`` (the default): ``(x_k, y_k) = (P_k·a, P_k·b)`` in the plane perpendicular to the
  ray and the height ``P_k·u`` along it; a patch in space, cut by the ray at its own foot.  Exact
  on a plane.
* ``central``: ``(x_k, y_k) = (P_k·a, P_k·b) / (P_k·u)``, the neighbours projected from ``O`` onto
  the plane at unit distance along the ray, and the height ``r_k = |P_k|``: the patch is ``r`` as a
  function of the direction around ``u``, and the ray is its origin.  Exact on a sphere about
  ``O``; the weights depend only on the neighbours' directions, which radial moves keep.

``X`` follows the mesh's principal axis projected onto the plane (the meridian; the paper orders
the control points in the ``(x, y)`` plane of the aligned object), in units of the neighbours' RMS
distance from the ray.  Over the box of the projected neighbours, a bicubic Bezier patch (eq 12,
Bernstein polynomials eq 13) has its 4×4 control points on a regular grid (the paper's ordering,
Fig. 2: by ``x`` into four sets of four, each by ``y``), and their heights are fitted to the
neighbours' by least squares.  The patch is a tensor-product cubic polynomial in ``(X, Y)``, so
the fit is computed in that power basis (the same 16-dimensional space; the control points are a
fixed linear map of its coefficients), with a small ridge on the cubic terms, which keeps the 16
coefficients determined where the neighbours leave part of the box empty and vanishes on
biquadratic patches.  The ray meets the patch at ``X = Y = 0``, and ``H`` is the patch's height
there: the ``r`` of the intersection (eq 14).

The heights enter linearly, so ``H = Σ_k g_k · height_k`` with weights ``g_k`` that depend only
on where the neighbours lie in the chart; :func:`patch_rows` returns them, so that an embedding,
which moves vertices radially by a relative 1e-6…1e-4, can keep them fixed.

Every sum runs over the neighbours in their order and every matrix step is written out, so
that the compiled twin (:mod:`meshmark.compiled.bezier`) repeats the same arithmetic and gives
the same bits.
"""

from __future__ import annotations

import numpy as np

#: control points per side (a bicubic patch, Fig. 2)
GRID = 4
#: the 16 coefficients of a bicubic patch
N_COEF = GRID * GRID
#: highest power in the normal equations' moments (3 + 3)
MOMENTS = 2 * GRID - 1
#: coefficient ``4a + b`` (of ``X^a Y^b``) carries the ridge when ``a`` or ``b`` is 3
RIDGED = np.array([a == GRID - 1 or b == GRID - 1 for a in range(GRID) for b in range(GRID)])


def _dot3(a0, a1, a2, b0, b1, b2):
    return (a0 * b0 + a1 * b1) + a2 * b2


def _in_plane_basis(u0, u1, u2):
    """Two unit vectors ``a, b`` perpendicular to the unit ``u`` and to each other: ``a`` is ``u``
    crossed with the coordinate axis of ``u``'s smallest component, ``b = u × a``."""
    ax, ay, az = np.abs(u0), np.abs(u1), np.abs(u2)
    pick_x = (ax <= ay) & (ax <= az)
    pick_y = ~pick_x & (ay <= az)
    zero = np.zeros_like(u0)
    a0 = np.where(pick_x, zero, np.where(pick_y, -u2, u1))
    a1 = np.where(pick_x, u2, np.where(pick_y, zero, -u0))
    a2 = np.where(pick_x, -u1, np.where(pick_y, u0, zero))
    norm = np.sqrt(_dot3(a0, a1, a2, a0, a1, a2))
    a0, a1, a2 = a0 / norm, a1 / norm, a2 / norm
    return (a0, a1, a2), (u1 * a2 - u2 * a1, u2 * a0 - u0 * a2, u0 * a1 - u1 * a0)


#: below this share of its length left in the plane of a ray, the principal axis gives way to the
#: second one as the grid's first direction (a ray within ~6° of the axis)
POLE = 0.1


def mesh_axes(points: np.ndarray) -> np.ndarray:
    """The first two principal axes of ``points`` (rows of a (2, 3) array): the eigenvectors of
    the two largest eigenvalues of ``Σ p pᵀ``.  For points relative to the vertex mean they are
    the frame's principal axis and the next (Sec. 2.1)."""
    _, vectors = np.linalg.eigh(points.T @ points)
    return np.ascontiguousarray(vectors[:, ::-1][:, :2].T)


def _grid_direction(axes, a, b):
    """Cosine and sine, in the basis ``a, b`` of the plane of each ray, of the grid's first
    direction: the principal axis projected onto the plane (the meridian), or the second axis
    near the poles."""
    first = [_dot3(*a, *axes[0]), _dot3(*b, *axes[0])]
    second = [_dot3(*a, *axes[1]), _dot3(*b, *axes[1])]
    length = np.sqrt(first[0] * first[0] + first[1] * first[1])
    polar = ~(length >= POLE)
    v0 = np.where(polar, second[0], first[0])
    v1 = np.where(polar, second[1], first[1])
    norm = np.sqrt(v0 * v0 + v1 * v1)
    return v0 / norm, v1 / norm


def _powers(v):
    """``v^0 … v^6``, each product as the compiled twin forms it."""
    v2 = v * v
    v3 = v2 * v
    return [np.ones_like(v), v, v2, v3, v2 * v2, v2 * v3, v3 * v3]


def patch_rows(points: np.ndarray, idx: np.ndarray, mask: np.ndarray, rows: np.ndarray, ridge: float,
               axes: np.ndarray, central: bool = False):
    """The least-squares patch of each row (eq 12–14).

    Parameters
    ----------
    points : (n, 3) float64
        Positions relative to the frame centre ``O``.
    idx, mask : (c, K)
        Each row's neighbours (ascending), padded; ``mask`` marks the real ones.
    rows : (c,)
        The vertices.
    ridge : float
        Weight of the ridge on the cubic terms, relative to the mean diagonal of the normal
        equations.
    axes : (2, 3)
        The mesh's first two principal axes (:func:`mesh_axes`): the grid's ``x`` follows the
        first, projected onto the plane of the ray (the second near the poles).

    central : bool
        ``False`` (``projection="orthogonal"``): the neighbours' heights along the ray over their
        orthogonal projection onto the plane; ``True`` (``"central"``): their ``r`` over their
        central projection.

    Returns
    -------
    H : (c,)
        ``r`` of the ray's intersection with the patch (eq 14); meaningless where not ``ok``.
    weights : (c, K)
        ``g_k``: ``H = Σ_k g_k · heights_k``.
    heights : (c, K)
        The neighbours' heights: along the ray, or their ``r``.
    ok : (c,) bool
        Rows whose patch is defined: at least 16 neighbours (``central``: all in front of the
        plane through ``O`` perpendicular to the ray), the ray's foot strictly inside their box,
        and positive-definite normal equations.
    """
    c, K = idx.shape
    p = points[rows]
    r = np.sqrt(_dot3(p[:, 0], p[:, 1], p[:, 2], p[:, 0], p[:, 1], p[:, 2]))
    with np.errstate(invalid="ignore", divide="ignore"):
        u0, u1, u2 = p[:, 0] / r, p[:, 1] / r, p[:, 2] / r
        (a0, a1, a2), (b0, b1, b2) = _in_plane_basis(u0, u1, u2)
    live = mask.astype(np.float64)
    P = np.where(mask[..., None], points[idx], 0.0)
    P0, P1, P2 = P[..., 0], P[..., 1], P[..., 2]
    depth = _dot3(P0, P1, P2, u0[:, None], u1[:, None], u2[:, None])  # along the ray
    x = _dot3(P0, P1, P2, a0[:, None], a1[:, None], a2[:, None])
    y = _dot3(P0, P1, P2, b0[:, None], b1[:, None], b2[:, None])
    if central:
        # the central projection onto the plane at unit distance along the ray, and each
        # neighbour's r: the patch is r over the directions around u
        ahead = np.where(mask, depth > 0, True).all(axis=1)
        depth_or_one = np.where(mask, depth, 1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            x = x / depth_or_one
            y = y / depth_or_one
        heights = np.sqrt(_dot3(P0, P1, P2, P0, P1, P2))
    else:
        ahead = np.ones(c, dtype=bool)
        heights = depth
    count = mask.sum(axis=1).astype(np.float64)
    cos, sin = _grid_direction(axes, (a0, a1, a2), (b0, b1, b2))
    spread = np.zeros(c)
    for k in range(K):
        spread = spread + (x[:, k] * x[:, k] + y[:, k] * y[:, k])
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = 1.0 / np.sqrt(spread / count)  # the neighbours' RMS distance from the ray: eq 6
    X = (cos[:, None] * x + sin[:, None] * y) * unit[:, None]
    Y = (cos[:, None] * y - sin[:, None] * x) * unit[:, None]
    inside = ((np.where(mask, X, np.inf).min(axis=1) < 0) & (np.where(mask, X, -np.inf).max(axis=1) > 0)
              & (np.where(mask, Y, np.inf).min(axis=1) < 0) & (np.where(mask, Y, -np.inf).max(axis=1) > 0))
    ok = (count >= N_COEF) & inside & ahead & np.isfinite(r) & (r > 0) & np.isfinite(unit)
    X = np.where(mask & ok[:, None], X, 0.0)
    Y = np.where(mask & ok[:, None], Y, 0.0)
    xs = [v * live for v in _powers(X)]
    ys = _powers(Y)
    # normal equations of the power basis X^a Y^b: moments Σ_k X^(a+a') Y^(b+b')
    moments = np.zeros((c, MOMENTS, MOMENTS))
    for k in range(K):
        moments = moments + (np.stack([v[:, k] for v in xs], axis=1)[:, :, None]
                             * np.stack([v[:, k] for v in ys], axis=1)[:, None, :])
    a, b = np.divmod(np.arange(N_COEF), GRID)
    M = moments[:, a[:, None] + a[None, :], b[:, None] + b[None, :]]
    trace = np.zeros(c)
    for i in range(N_COEF):
        trace = trace + M[:, i, i]
    lam = ridge * (trace / N_COEF)
    for i in np.flatnonzero(RIDGED):
        M[:, i, i] = M[:, i, i] + lam
    coef, solved = _first_column_of_inverse(M)
    ok &= solved
    # g_k = Σ_a X_k^a Σ_b Y_k^b y_ab, y = M⁻¹ e₀ (H = the constant term of the fit)
    weights = np.zeros((c, K))
    for i in range(GRID):
        inner = np.zeros((c, K))
        for j in range(GRID):
            inner = inner + ys[j] * coef[:, None, GRID * i + j]
        weights = weights + xs[i] * inner
    H = np.zeros(c)
    for k in range(K):
        H = H + weights[:, k] * heights[:, k]
    return H, weights, heights, ok


def _first_column_of_inverse(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``y = M⁻¹ e₀`` for stacked symmetric positive-definite ``M`` (c, 16, 16) by Cholesky,
    each step written out; returns ``(y, ok)``, ``ok`` False where a pivot is not positive."""
    c, m = M.shape[0], M.shape[1]
    L = np.zeros((c, m, m))
    inverse = np.zeros((c, m))
    ok = np.ones(c, dtype=bool)
    for j in range(m):
        d = M[:, j, j]
        for q in range(j):
            d = d - L[:, j, q] * L[:, j, q]
        ok &= d > 0
        pivot = np.sqrt(np.where(d > 0, d, 1.0))
        L[:, j, j] = pivot
        inverse[:, j] = 1.0 / pivot
        for i in range(j + 1, m):
            v = M[:, i, j]
            for q in range(j):
                v = v - L[:, i, q] * L[:, j, q]
            L[:, i, j] = v * inverse[:, j]
    z = np.zeros((c, m))
    for j in range(m):
        v = np.full(c, 1.0 if j == 0 else 0.0)
        for q in range(j):
            v = v - L[:, j, q] * z[:, q]
        z[:, j] = v * inverse[:, j]
    y = np.zeros((c, m))
    for j in range(m - 1, -1, -1):
        v = z[:, j]
        for q in range(j + 1, m):
            v = v - L[:, q, j] * y[:, q]
        y[:, j] = v * inverse[:, j]
    return y, ok
