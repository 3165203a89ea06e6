"""Canonical frame of a mesh (Sec. 2.1): centre, principal axis, spherical coordinates.

The paper's frame (``kind="vertex"``) is the vertex mean (eq 1) and the eigenvector of
the largest eigenvalue of the vertex covariance.  Beyond the paper (Sec. 5 suggests a
frame of the solid): ``kind="area"`` uses area-weighted surface moments and
``kind="volume"`` the solid moments of a closed mesh; both depend on the surface, not
on how densely it is sampled.

Only ``r`` is ever changed, so a watermarked vertex is ``c + (r'/r)(v - c)``; the
rotation is needed only to read ``θ`` (rotation about the axis does not matter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, DegenerateFrameError
from .rows import norms, offsets

FRAME_KINDS = ("vertex", "area", "volume")


@dataclass(frozen=True)
class Frame:
    """A canonical frame.

    Attributes
    ----------
    centre : (3,) array
        Origin of the spherical coordinates (eq 1 for ``kind="vertex"``).
    axes : (3, 3) array
        Rows are the principal directions, largest eigenvalue first; row 0 is the
        principal axis (the paper's z axis), its sign fixed by a positive third moment.
    eigenvalues : (3,) array
        Eigenvalues of the covariance, descending.
    kind : str
        ``"vertex"``, ``"area"`` or ``"volume"``.
    """

    centre: np.ndarray
    axes: np.ndarray
    eigenvalues: np.ndarray
    kind: str = "vertex"

    @property
    def principal_axis(self) -> np.ndarray:
        return self.axes[0]

    @property
    def eigengap(self) -> float:
        """Relative gap ``(λ1 - λ2) / λ1`` of the top two eigenvalues."""
        lam = self.eigenvalues
        return float((lam[0] - lam[1]) / lam[0]) if lam[0] > 0 else 0.0

    def polar(self, vertices: np.ndarray, flip: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(r, θ)`` of :meth:`spherical` without the azimuth (SPOA needs no φ)."""
        d = offsets(np.asarray(vertices, dtype=np.float64), self.centre)
        z = d @ self.axes[0]
        if flip:
            z = -z
        r = norms(d)
        with np.errstate(invalid="ignore", divide="ignore"):
            theta = np.arccos(np.clip(z / r, -1.0, 1.0))  # eq 2
        theta[r == 0] = np.nan
        return r, theta

    def spherical(self, vertices: np.ndarray, flip: bool = False):
        """Spherical coordinates ``(r, θ, φ)`` of ``vertices`` in this frame (eq 2).

        ``flip=True`` reads the principal axis as −z (the second detection pass of
        Sec. 2.5); it maps θ to π − θ.  A vertex at the centre gets θ = NaN.
        """
        d = offsets(np.asarray(vertices, dtype=np.float64), self.centre)
        local = d @ self.axes.T  # columns: along axis 0 (z), axis 1 (x), axis 2 (y)
        z = -local[:, 0] if flip else local[:, 0]
        r = norms(d)
        with np.errstate(invalid="ignore", divide="ignore"):
            theta = np.arccos(np.clip(z / r, -1.0, 1.0))  # eq 2
        theta[r == 0] = np.nan
        phi = np.arctan2(local[:, 2], local[:, 1])
        return r, theta, phi


def axis_angle_deg(a: Frame | np.ndarray, b: Frame | np.ndarray) -> float:
    """Angle in degrees between two principal axes, sign ignored."""
    u = a.principal_axis if isinstance(a, Frame) else np.asarray(a, float)
    v = b.principal_axis if isinstance(b, Frame) else np.asarray(b, float)
    c = abs(float(u @ v) / (np.linalg.norm(u) * np.linalg.norm(v)))
    return float(np.degrees(np.arccos(min(1.0, c))))


def _moments(vertices: np.ndarray, faces: np.ndarray, kind: str, name: str):
    """Centre and covariance for a frame kind (computed about a shift for accuracy)."""
    n = vertices.shape[0]
    shift = np.ones(n) @ vertices / n  # BLAS; much faster than mean(axis=0)
    V = offsets(vertices, shift)
    if kind == "vertex":
        centre = np.ones(n) @ V / n  # eq 1 (about the shift, for accuracy)
        # V is centred to rounding already, so no second centred copy is needed
        return centre + shift, V.T @ V / n - np.outer(centre, centre)
    if faces.shape[0] == 0:
        raise ConfigError(f"{name}: frame kind {kind!r} needs faces; use frame='vertex'")
    if kind == "area":
        centre, cov = _area_moments(V, faces, name)
        return centre + shift, cov
    a, b, c = (np.take(V, faces[:, k], axis=0) for k in range(3))  # take: ~3x faster than V[idx]
    s = a + b + c
    if kind == "volume":
        _require_closed(faces, name)
        w = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0  # signed tetra volumes
        total = w.sum()
        if abs(total) <= 0:
            raise DegenerateFrameError(f"{name}: the enclosed volume is zero")
        centre = w @ s / (4.0 * total)
        divisor = 20.0
    else:
        raise ConfigError(f"unknown frame kind {kind!r}; choose one of {', '.join(FRAME_KINDS)}")
    # Σ_f w_f/divisor · (a aᵀ + b bᵀ + c cᵀ + s sᵀ), as one BLAS product (3-operand einsum is slow)
    corners = np.concatenate((a, b, c, s))
    second = (corners * np.tile(w / divisor, 4)[:, None]).T @ corners
    cov = second / total - np.outer(centre, centre)
    return centre + shift, cov


def _area_moments(V: np.ndarray, faces: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Centre and covariance of the surface, area-weighted (``kind="area"``), about the origin of
    ``V``: per face of area ``w`` and corners ``a, b, c`` (``s = a + b + c``), the centroid
    ``s/3`` and the second moment ``w (a aᵀ + b bᵀ + c cᵀ + s sᵀ) / 12``, summed column by column
    (2.6× faster than the (m, 3) products on the Bunny)."""
    columns = [np.ascontiguousarray(V[:, k]) for k in range(3)]
    corners = [[column[faces[:, j]] for j in range(3)] for column in columns]
    e1 = [c[1] - c[0] for c in corners]
    e2 = [c[2] - c[0] for c in corners]
    cx = e1[1] * e2[2] - e1[2] * e2[1]
    cy = e1[2] * e2[0] - e1[0] * e2[2]
    cz = e1[0] * e2[1] - e1[1] * e2[0]
    w = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
    total = w.sum()
    if total <= 0:
        raise DegenerateFrameError(f"{name}: all faces have zero area")
    sums = [c[0] + c[1] + c[2] for c in corners]
    centre = np.array([w @ sums[k] for k in range(3)]) / (3.0 * total)
    second = np.empty((3, 3))
    for p in range(3):
        for q in range(p, 3):
            a, b = corners[p], corners[q]
            products = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + sums[p] * sums[q]
            second[p, q] = second[q, p] = w @ products / 12.0
    return centre, second / total - np.outer(centre, centre)


def _require_closed(faces: np.ndarray, name: str) -> None:
    from .geometry import edge_face_counts

    F = np.asarray(faces, dtype=np.int64)
    counts = edge_face_counts(F, int(F.max()) + 1 if F.size else 0)
    if np.any(counts != 2):
        raise ConfigError(
            f"{name}: frame='volume' needs a closed mesh, but {int(np.sum(counts != 2))} edges "
            "are not shared by exactly two faces; use frame='area'"
        )


#: the largest coordinate magnitude a frame is computed for: the second moments stay finite
MAX_COORDINATE = 1e100


def canonical_frame(
    vertices: np.ndarray,
    faces: np.ndarray | None = None,
    kind: str = "vertex",
    min_eigengap: float = 1e-3,
    name: str = "<mesh>",
) -> Frame:
    """Compute the canonical frame of Sec. 2.1.

    Parameters
    ----------
    vertices : (n, 3) array
    faces : (m, 3) int array, optional (needed by ``kind="area"`` and ``"volume"``)
    kind : {"vertex", "area", "volume"}
        ``"vertex"`` is the paper's (eq 1 and the vertex covariance).
    min_eigengap : float
        Smallest accepted relative gap ``(λ1 − λ2)/λ1``; below it the principal axis is
        ill-defined (a sphere, Sec. 5) and :class:`DegenerateFrameError` is raised.
    name : str
        Used in error messages.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> V = rng.normal(size=(500, 3)) * [1.0, 2.0, 5.0]
    >>> frame = canonical_frame(V)
    >>> bool(abs(frame.principal_axis[2]) > 0.99)
    True
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.zeros((0, 3), dtype=np.int64) if faces is None else np.asarray(faces)
    if V.shape[0] < 4:
        raise DegenerateFrameError(f"{name}: {V.shape[0]} vertices cannot define a frame")
    largest = float(np.abs(V).max())
    if largest > MAX_COORDINATE:  # the moments' squares would overflow
        raise DegenerateFrameError(f"{name}: a coordinate of magnitude {largest:.3g} is beyond "
                                   f"{MAX_COORDINATE:g}, where the frame's squared moments overflow; rescale "
                                   "the mesh")
    centre, cov = _moments(V, F, kind, name)
    lam, vec = np.linalg.eigh(cov)
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order].T.copy()
    if not lam[0] > 0:
        raise DegenerateFrameError(f"{name}: all vertices coincide; no frame can be defined")
    if lam[1] <= 1e-12 * lam[0]:
        raise DegenerateFrameError(
            f"{name}: the vertices are collinear (eigenvalues {lam.tolist()}); "
            "θ would take only the values 0 and π"
        )
    if lam[2] <= 1e-12 * lam[0]:
        raise DegenerateFrameError(
            f"{name}: the vertices are coplanar (smallest eigenvalue {lam[2]:.3g} of {lam[0]:.3g}): a "
            "flat mesh has no third axis to orient the frame, so these schemes cannot mark it"
        )
    gap = (lam[0] - lam[1]) / lam[0]
    if gap < min_eigengap:
        raise DegenerateFrameError(
            f"{name}: the two largest covariance eigenvalues are nearly equal "
            f"(relative gap {gap:.2e} < {min_eigengap:g}): the principal axis is ill-defined "
            "(a near-spherical object, Sec. 5); lower min_eigengap to proceed at your own risk"
        )
    # Deterministic sign: positive third moment along the axis (detection tries both).
    along = V @ vec[0] - centre @ vec[0]
    if np.dot(along * along, along) < 0:
        vec[0] = -vec[0]
    vec[2] = np.cross(vec[0], vec[1])  # right-handed
    return Frame(centre=centre, axes=vec, eigenvalues=lam, kind=kind)
