"""The :class:`Mesh` container: plain ``(V, F)`` arrays plus provenance.

Embedding never changes ``F``, the vertex count or the vertex order, so a mesh is
just float64 vertex positions ``V`` (n×3) and int64 triangle indices ``F`` (m×3).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InvalidMeshError

if TYPE_CHECKING:
    from .io.source import SourceFile


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float64 array
    faces : (m, 3) int64 array of vertex indices (may be empty for a point cloud)
        Both are copied: later changes to the arrays given do not reach the mesh.  Do not change
        the mesh's own arrays in place (make a new mesh, e.g. :meth:`with_vertices`): schemes keep
        per-mesh structures built from them.
    name : str
        Where the mesh came from (a path or a shipped name); used in messages.
    notes : tuple of str
        What the loader did (dropped unreferenced vertices, decoded strips, ...).
    source : meshmark.io.source.SourceFile, optional
        What the file held besides positions and triangles (texture coordinates, normals,
        materials, colours, custom properties, polygons as given), set by
        :func:`meshmark.io.load` and kept by :meth:`with_vertices`, so that saving in the same
        format writes the same file with only the positions changed.  The schemes never read it.

    Examples
    --------
    >>> import numpy as np
    >>> m = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> m.n_vertices, m.n_faces
    (3, 1)
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "<array>"
    notes: tuple[str, ...] = field(default_factory=tuple)
    source: SourceFile | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        vertices, faces = validate_arrays(self.vertices, self.faces, self.name)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        if self.source is not None and self.source.rows.shape[0] != vertices.shape[0]:
            raise InvalidMeshError(
                f"{self.name}: the source file maps {self.source.rows.shape[0]} vertices, the mesh has "
                f"{vertices.shape[0]}"
            )

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def with_vertices(self, vertices: np.ndarray, note: str | None = None) -> Mesh:
        """Same faces, name and source file, new vertex positions (same count and order)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != self.vertices.shape:
            raise InvalidMeshError(
                f"{self.name}: new vertices have shape {vertices.shape}, "
                f"expected {self.vertices.shape}"
            )
        notes = self.notes + ((note,) if note else ())
        return Mesh(vertices, self.faces, self.name, notes, self.source)

    @classmethod
    def from_trimesh(cls, mesh: Any, name: str | None = None) -> Mesh:
        """A mesh of a ``trimesh.Trimesh`` (float64, vertex order kept; needs trimesh).

        Examples
        --------
        >>> import trimesh
        >>> box = trimesh.creation.box()
        >>> mesh = Mesh.from_trimesh(box)
        >>> mesh.n_vertices, mesh.n_faces
        (8, 12)
        >>> bool(np.array_equal(mesh.to_trimesh().vertices, mesh.vertices))
        True
        """
        from .convert import from_trimesh

        return from_trimesh(mesh, name)

    def to_trimesh(self) -> Any:
        """A ``trimesh.Trimesh`` of this mesh, no vertex merged or reordered (needs trimesh).

        Examples
        --------
        >>> Mesh(np.eye(3), np.array([[0, 1, 2]])).to_trimesh().faces.tolist()
        [[0, 1, 2]]
        """
        from .convert import to_trimesh

        return to_trimesh(self)

    @classmethod
    def from_open3d(cls, mesh: Any, name: str | None = None) -> Mesh:
        """A mesh of an ``open3d.geometry.TriangleMesh`` (needs open3d: ``pip install open3d``).

        Examples
        --------
        >>> mesh = Mesh(np.eye(3), np.array([[0, 1, 2]]))
        >>> try:
        ...     same = bool(np.array_equal(Mesh.from_open3d(mesh.to_open3d()).vertices, mesh.vertices))
        ... except ImportError:  # open3d is not installed: a one-line error names it
        ...     same = True
        >>> same
        True
        """
        from .convert import from_open3d

        return from_open3d(mesh, name)

    def to_open3d(self) -> Any:
        """An ``open3d.geometry.TriangleMesh`` of this mesh (needs open3d: ``pip install open3d``).

        Examples
        --------
        >>> try:
        ...     triangles = len(Mesh(np.eye(3), np.array([[0, 1, 2]])).to_open3d().triangles)
        ... except ImportError:  # open3d is not installed
        ...     triangles = 1
        >>> triangles
        1
        """
        from .convert import to_open3d

        return to_open3d(self)

    def referenced(self) -> np.ndarray:
        """Boolean mask of vertices used by at least one face."""
        used = np.zeros(self.n_vertices, dtype=bool)
        used[self.faces.ravel()] = True
        return used


def require_mesh(mesh: Any, what: str) -> Mesh:
    """``mesh`` itself if it is a :class:`Mesh`; otherwise raise :class:`InvalidMeshError` naming
    what was given and how to make one (a file path needs :func:`meshmark.load` first).

    Examples
    --------
    >>> require_mesh("model.ply", "embed")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    meshmark.errors.InvalidMeshError: embed needs a meshmark Mesh, got the str 'model.ply'; load a file ...
    """
    if isinstance(mesh, Mesh):
        return mesh
    if isinstance(mesh, (str, os.PathLike)):
        raise InvalidMeshError(f"{what} needs a meshmark Mesh, got the {type(mesh).__name__} {str(mesh)!r}; "
                               f"load a file first: meshmark.load({str(mesh)!r})")
    raise InvalidMeshError(f"{what} needs a meshmark Mesh, got {type(mesh).__name__}; make one with "
                           "meshmark.Mesh(vertices, faces) or meshmark.load(path)")


def _numbers(values: Any, what: str, kinds: str, name: str) -> np.ndarray:
    """``values`` as a numpy array of real numbers (a numpy kind in ``kinds``), or the error."""
    try:
        array = np.asarray(values)
    except (ValueError, TypeError) as exc:  # ragged lists, objects numpy cannot stack
        raise InvalidMeshError(f"{name}: {what} must be an array of numbers ({exc})") from None
    if array.size and array.dtype.kind not in kinds:
        raise InvalidMeshError(f"{name}: {what} must be real numbers, got an array of {array.dtype} "
                               f"({np.ravel(array)[0]!r}, ...)")
    return array


def validate_arrays(vertices, faces, name: str = "<array>") -> tuple[np.ndarray, np.ndarray]:
    """Check and convert mesh arrays; raise :class:`InvalidMeshError` with a clear message.

    Examples
    --------
    >>> V, F = validate_arrays([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    >>> V.dtype, F.dtype
    (dtype('float64'), dtype('int64'))
    """
    V = _numbers(vertices, "vertices", "iuf", name)
    if V.ndim != 2 or V.shape[1] != 3:
        raise InvalidMeshError(f"{name}: vertices must be an (n, 3) array, got shape {V.shape}")
    if V.shape[0] == 0:
        raise InvalidMeshError(f"{name}: the mesh has no vertices")
    # a copy of its own: the caller's array may change later, the mesh (and the schemes' per-mesh
    # caches built on it) must not (not read-only: numba and fast-simplification take writable arrays)
    V = np.array(V, dtype=np.float64, order="C")
    if not np.isfinite(V).all():  # the flat test is ~10x faster than per row on (n, 3)
        bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
        raise InvalidMeshError(
            f"{name}: {bad.size} vertices have NaN or infinite coordinates "
            f"(first: vertex {bad[0]}); repair the file before watermarking"
        )
    F = _numbers(faces, "faces", "iuf", name)
    if F.size == 0:
        F = np.zeros((0, 3), dtype=np.int64)
    if F.ndim != 2:
        raise InvalidMeshError(f"{name}: faces must be an (m, 3) array, got shape {F.shape}")
    if F.shape[1] != 3:
        raise InvalidMeshError(
            f"{name}: faces have {F.shape[1]} corners; only triangles are supported "
            "(triangulate the mesh first)"
        )
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.isfinite(F)) or not np.all(np.equal(np.mod(F, 1), 0)):
            raise InvalidMeshError(f"{name}: face indices must be integers")
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):  # before the cast, which would wrap
        bad = int(np.flatnonzero((F < 0).any(axis=1) | (F >= V.shape[0]).any(axis=1))[0])
        shown = [int(i) if float(i).is_integer() and abs(i) < 2**63 else float(i) for i in F[bad]]
        raise InvalidMeshError(
            f"{name}: face {bad} has a vertex index out of range "
            f"(valid 0..{V.shape[0] - 1}, got {shown})"
        )
    F = np.array(F, dtype=np.int64, order="C")
    return V, F
