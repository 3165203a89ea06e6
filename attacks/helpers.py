"""What several attacks share: parameter and mesh checks, the mesh's scale, reindexing."""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from meshmark.errors import ConfigError, InvalidMeshError
from meshmark.mesh import Mesh
from meshmark.params import show


def vector3(attack: str, param: str, value: Any, *, unit: bool = False) -> np.ndarray:
    """Validate a 3-vector parameter (``unit=True``: nonzero, returned normalised)."""
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or (unit and not np.linalg.norm(v) > 0):
        need = "a nonzero 3-vector" if unit else "a 3-vector of finite numbers"
        raise ConfigError(f"attack {attack!r}: {param} = {show(value)} is not valid; need {need}; "
                          f"see meshmark attacks {attack}")
    return v / np.linalg.norm(v) if unit else v


def require_faces(attack: str, mesh: Mesh) -> None:
    """Surface attacks need triangles; point clouds are refused with a clear message."""
    if mesh.n_faces == 0:
        raise InvalidMeshError(
            f"attack {attack!r} needs a triangle mesh, but {mesh.name} has no faces"
        )


def mean_centroid_distance(vertices: np.ndarray) -> float:
    """Mean distance of the vertices to their mean (the scale unit of several attacks)."""
    return float(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1).mean())


def drop_unreferenced(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Remove vertices no face uses; survivors keep their relative order.

    Examples
    --------
    >>> V = np.arange(12.0).reshape(4, 3)
    >>> drop_unreferenced(V, np.array([[0, 2, 3]]))[1].tolist()
    [[0, 1, 2]]
    """
    used = np.zeros(vertices.shape[0], dtype=bool)
    used[faces.ravel()] = True
    new_index = np.cumsum(used) - 1
    return vertices[used], new_index[faces]


def checksum(array: np.ndarray) -> str:
    """Short SHA-256 hex digest of an integer array (stands in for a permutation in facts)."""
    return hashlib.sha256(np.ascontiguousarray(array, dtype=np.int64).tobytes()).hexdigest()[:16]
