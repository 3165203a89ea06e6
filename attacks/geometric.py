"""Attacks that move, renumber or cut the mesh: ``similarity``, ``reorder``, ``crop``."""

from __future__ import annotations

from typing import Any

import numpy as np

from meshmark.mesh import Mesh
from meshmark.params import param

from .base import (
    RawResult,
    register_attack,
)
from .helpers import checksum, mean_centroid_distance, vector3

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def rotation_matrix(axis: np.ndarray, angle_deg: float) -> np.ndarray:
    """Right-handed rotation by ``angle_deg`` degrees about the unit vector ``axis`` (Rodrigues).

    Examples
    --------
    >>> R = rotation_matrix(np.array([0.0, 0.0, 1.0]), 90.0)
    >>> np.round(R @ [1.0, 0.0, 0.0], 12).tolist()
    [0.0, 1.0, 0.0]
    """
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    theta = np.radians(angle_deg)
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.cos(theta) * np.eye(3) + np.sin(theta) * cross + (1 - np.cos(theta)) * np.outer(k, k)


def _random_unit_vector(rng: np.random.Generator) -> np.ndarray:
    # A normalised isotropic Gaussian is uniform on the sphere.
    v = rng.standard_normal(3)
    while not np.linalg.norm(v) > 1e-12:  # pragma: no cover - probability ~0
        v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


@register_attack(
    "similarity", levels=[0.5, 2.0], level_range=(0.1, 10.0), level_unit="uniform scale factor",
    params=[
        param("axis", "vector", "rotation axis (normalised here); random if omitted", also=(None,)),
        param("angle_deg", "float", "rotation angle about the axis; random if omitted (0: no rotation)",
              unit="degrees", also=(None,)),
        param("translation", "vector", "translation in mesh units; random if omitted (0,0,0: none)",
              also=(None,)),
    ],
)
def similarity(
    mesh: Mesh,
    level: float,
    *,
    seed: int = 0,
    axis: Any = None,
    angle_deg: float | None = None,
    translation: Any = None,
) -> RawResult:
    """Similarity transform: rotation, uniform scale and translation.

    ``v' = c + level · R (v − c) + t`` with ``c`` the vertex mean, so ``t`` is exactly the
    displacement of the vertex mean.  Vertex count, order and faces are unchanged;
    pairwise distances all scale by ``level``.

    Parameters
    ----------
    mesh : Mesh
    level : float
        Uniform scale factor, 0.1..10 (dimensionless). Default levels 0.5 and 2.0.
    seed : int
        Draws the rotation axis (uniform on the sphere), the angle (uniform in
        [0°, 360°)) and the translation, in that order, whether or not they are given.
    axis : 3-vector, optional
        Rotation axis (normalised here); random if omitted.
    angle_deg : float, optional
        Rotation angle in degrees (right-handed about ``axis``); random if omitted.
        ``angle_deg=0`` disables the rotation.
    translation : 3-vector, optional
        Translation in mesh units; if omitted each component is uniform in ±5 × the mean
        vertex distance to the vertex mean. ``(0, 0, 0)`` disables it.

    Returns
    -------
    (Mesh, dict)
        Facts add ``axis``, ``angle_deg``, ``translation`` (as used) and
        ``reached`` = the scale factor.  ``axis_drift_deg`` shows the rotation's effect on
        the principal axis.

    Examples
    --------
    >>> import numpy as np
    >>> from meshmark.mesh import Mesh
    >>> mesh = Mesh(np.random.default_rng(0).normal(size=(30, 3)), np.zeros((0, 3)))
    >>> out, facts = similarity(mesh, 2.0, seed=1, translation=(0, 0, 0))
    >>> d0 = np.linalg.norm(mesh.vertices[0] - mesh.vertices[1])
    >>> d1 = np.linalg.norm(out.vertices[0] - out.vertices[1])
    >>> round(float(d1 / d0), 9)
    2.0
    """
    rng = np.random.default_rng(seed)
    V = mesh.vertices
    centre = V.mean(axis=0)
    drawn_axis = _random_unit_vector(rng)
    drawn_angle = float(rng.uniform(0.0, 360.0))
    spread = 5.0 * mean_centroid_distance(V)
    drawn_translation = rng.uniform(-spread, spread, size=3)

    rot_axis = drawn_axis if axis is None else vector3("similarity", "axis", axis, unit=True)
    angle = drawn_angle if angle_deg is None else float(angle_deg)
    shift = (
        drawn_translation
        if translation is None
        else vector3("similarity", "translation", translation)
    )
    R = rotation_matrix(rot_axis, angle)
    moved = centre + level * (V - centre) @ R.T + shift
    return moved, mesh.faces.copy(), {
        "reached": float(level),
        "reached_unit": "uniform scale factor",
        "axis": rot_axis.tolist(),
        "angle_deg": angle,
        "translation": shift.tolist(),
    }


@register_attack(
    "reorder",
    levels=[0],
    level_range=(0, 0),
    level_unit="ignored",
    keeps_vertex_order=False,
)
def reorder(mesh: Mesh, level: float = 0, *, seed: int = 0) -> RawResult:
    """Random permutation of the vertex order and of the face order (faces remapped).

    Geometry and connectivity are unchanged: output vertex ``i`` is input vertex
    ``vertex_perm[i]`` and output face ``j`` is input face ``face_perm[j]`` written with
    the new vertex indices (corner order within a face kept, so orientation is kept).

    Parameters
    ----------
    mesh : Mesh
    level : 0 or None
        Ignored (the attack has no strength).
    seed : int
        Draws the vertex permutation, then the face permutation.

    Returns
    -------
    (Mesh, dict)
        Facts add ``vertex_permutation_sha256`` and ``face_permutation_sha256`` (16-hex
        digests of the int64 permutation arrays; the arrays themselves are too large) and
        ``reached`` = share of vertices whose index changed.  ``snr_db`` is NaN: the
        vertex order is not kept.

    Examples
    --------
    >>> import numpy as np
    >>> from meshmark.mesh import Mesh
    >>> mesh = Mesh(np.eye(3), [[0, 1, 2]])
    >>> out, facts = reorder(mesh, seed=4)
    >>> sorted(map(tuple, out.vertices.tolist())) == sorted(map(tuple, mesh.vertices.tolist()))
    True
    """
    rng = np.random.default_rng(seed)
    vertex_perm = rng.permutation(mesh.n_vertices)
    face_perm = rng.permutation(mesh.n_faces)
    new_index = np.empty_like(vertex_perm)
    new_index[vertex_perm] = np.arange(mesh.n_vertices)
    faces = new_index[mesh.faces][face_perm]
    moved_share = float(np.mean(vertex_perm != np.arange(mesh.n_vertices)))
    return mesh.vertices[vertex_perm], faces, {
        "reached": moved_share,
        "reached_unit": "share of vertices renumbered",
        "vertex_permutation_sha256": checksum(vertex_perm),
        "face_permutation_sha256": checksum(face_perm),
    }


@register_attack(
    "crop",
    levels=[0.1, 0.2, 0.3],
    level_range=(0.0, 0.9),
    level_unit="share of vertices removed",
    keeps_vertex_order=False,
    params=[param("axis", "vector", "the plane's normal, pointing into the removed part; random if omitted",
                  choices=tuple(f"{sign}{axis}" for sign in ("", "-", "+") for axis in _AXES), also=(None,))],
)
def crop(mesh: Mesh, level: float, *, seed: int = 0, axis: Any = None) -> RawResult:
    """Cut away the part of the mesh beyond a plane.

    The ``round(level · n)`` vertices with the largest projections on the plane normal
    are removed (ties broken by vertex index), with every face touching them; vertices
    that thereby lose all their faces are dropped too (vertices that had no face in the
    input, e.g. a point cloud, are kept).  Survivors keep their relative order.

    Parameters
    ----------
    mesh : Mesh
    level : float
        Share of vertices removed, 0..0.9 (dimensionless). Default levels 0.1, 0.2, 0.3.
    seed : int
        Draws the plane normal (uniform on the sphere) when ``axis`` is not given.
    axis : {"x", "y", "z", "-x", "-y", "-z"} or 3-vector, optional
        Plane normal pointing into the removed part; random if omitted.

    Returns
    -------
    (Mesh, dict)
        Facts add ``normal``, ``plane_offset`` (projection of the cutting plane relative to
        the vertex mean, mesh units), ``n_orphans_dropped`` and ``reached`` = share of
        vertices actually removed (at least ``level``; orphans add to it).

    Examples
    --------
    >>> import numpy as np
    >>> from meshmark.mesh import Mesh
    >>> mesh = Mesh(np.random.default_rng(0).normal(size=(100, 3)), np.zeros((0, 3)))
    >>> out, facts = crop(mesh, 0.25, axis="z")
    >>> out.n_vertices, bool(out.vertices[:, 2].max() <= np.sort(mesh.vertices[:, 2])[74])
    (75, True)
    """
    rng = np.random.default_rng(seed)
    drawn = _random_unit_vector(rng)
    if axis is None:
        normal = drawn
    elif isinstance(axis, str) and axis.lower().lstrip("+-") in _AXES:
        sign = -1.0 if axis.startswith("-") else 1.0
        normal = sign * np.array(_AXES[axis.lower().lstrip("+-")])
    else:
        normal = vector3("crop", "axis", axis, unit=True)
    V, F = mesh.vertices, mesh.faces
    n = mesh.n_vertices
    n_remove = int(round(level * n))
    projection = (V - V.mean(axis=0)) @ normal
    order = np.argsort(-projection, kind="stable")
    removed = np.zeros(n, dtype=bool)
    removed[order[:n_remove]] = True
    offset = float(projection[order[n_remove]]) if n_remove < n else float("nan")

    was_used = mesh.referenced()
    faces = F[~removed[F].any(axis=1)]
    still_used = np.zeros(n, dtype=bool)
    still_used[faces.ravel()] = True
    orphans = was_used & ~still_used & ~removed
    keep = ~removed & ~orphans
    new_index = np.cumsum(keep) - 1
    return V[keep], new_index[faces], {
        "reached": float(1.0 - keep.sum() / n),
        "reached_unit": "share of vertices removed",
        "normal": normal.tolist(),
        "plane_offset": offset,
        "n_orphans_dropped": int(orphans.sum()),
        "vertex_order_kept": bool(n_remove == 0 and not orphans.any()),
    }
