"""Converters between :class:`~meshmark.mesh.Mesh` and the mesh types of trimesh and Open3D.

Each converter imports its library when called, and a missing library stops with one line naming
the package to install.  Vertex order and float64 positions are kept both ways (trimesh is told
not to merge or reorder vertices), so a watermark embedded on one side is read on the other.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InvalidMeshError, require
from .mesh import Mesh


def from_trimesh(mesh: Any, name: str | None = None) -> Mesh:
    """A :class:`Mesh` of a ``trimesh.Trimesh`` (positions as float64, vertex order kept).

    Examples
    --------
    >>> import trimesh
    >>> from_trimesh(trimesh.creation.icosahedron()).n_vertices
    12

    Raises
    ------
    MissingExtraError
        trimesh is not installed.
    InvalidMeshError
        ``mesh`` is not a ``trimesh.Trimesh`` (for a ``trimesh.Scene``, pass ``scene.to_geometry()``).
    """
    trimesh = require("trimesh", "Mesh.from_trimesh")
    if not isinstance(mesh, trimesh.Trimesh):
        raise InvalidMeshError(f"Mesh.from_trimesh needs a trimesh.Trimesh, got {type(mesh).__name__} "
                               "(for a trimesh.Scene pass scene.to_geometry())")
    label = name or str(getattr(mesh, "metadata", {}).get("file_name") or "<trimesh>")
    return Mesh(np.array(mesh.vertices, dtype=np.float64), np.array(mesh.faces, dtype=np.int64), name=label)


def to_trimesh(mesh: Mesh) -> Any:
    """A ``trimesh.Trimesh`` of ``mesh`` (``process=False``: no vertex merged or moved).

    Examples
    --------
    >>> import meshmark
    >>> to_trimesh(meshmark.data.load("bunny-small")).vertices.shape
    (3485, 3)
    """
    trimesh = require("trimesh", "Mesh.to_trimesh")
    return trimesh.Trimesh(vertices=mesh.vertices.copy(), faces=mesh.faces.copy(), process=False)


def from_open3d(mesh: Any, name: str | None = None) -> Mesh:
    """A :class:`Mesh` of an ``open3d.geometry.TriangleMesh``.

    Raises
    ------
    MissingExtraError
        open3d is not installed.
    InvalidMeshError
        ``mesh`` has no ``vertices`` and ``triangles``.
    """
    require("open3d", "Mesh.from_open3d")
    if not (hasattr(mesh, "vertices") and hasattr(mesh, "triangles")):
        raise InvalidMeshError(f"Mesh.from_open3d needs an open3d.geometry.TriangleMesh, got "
                               f"{type(mesh).__name__}")
    return Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.triangles, dtype=np.int64),
                name=name or "<open3d>")


def to_open3d(mesh: Mesh) -> Any:
    """An ``open3d.geometry.TriangleMesh`` of ``mesh`` (float64 positions, int32 triangles)."""
    o3d = require("open3d", "Mesh.to_open3d")
    if mesh.n_vertices > np.iinfo(np.int32).max:
        raise InvalidMeshError(f"{mesh.name}: too many vertices for Open3D's int32 triangle indices")
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices.copy()),
                                     o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))
