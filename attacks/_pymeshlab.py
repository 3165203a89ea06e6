"""Run one pymeshlab filter on ``(V, F)`` arrays and copy the result out.

pymeshlab is imported lazily (it is slow to import).  The MeshSet stays alive until the
arrays are copied: the matrices it returns are views into its memory.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from meshmark.errors import require

from .base import AttackFailedError


def run_filter(
    attack: str, vertices: np.ndarray, faces: np.ndarray, filter_name: str, **arguments: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Apply ``MeshSet.<filter_name>(**arguments)``; return copied float64 / int64 arrays.

    ``arguments`` may hold ``("percentage", x)`` tuples, turned into
    ``pymeshlab.PercentageValue(x)`` here so callers need not import pymeshlab.
    """
    pymeshlab = require("pymeshlab", f"attack {attack!r}")

    converted = {
        key: pymeshlab.PercentageValue(value[1])
        if isinstance(value, tuple) and value and value[0] == "percentage"
        else value
        for key, value in arguments.items()
    }
    mesh_set = pymeshlab.MeshSet()
    mesh_set.add_mesh(
        pymeshlab.Mesh(
            np.ascontiguousarray(vertices, dtype=np.float64),
            np.ascontiguousarray(faces, dtype=np.int32),
        )
    )
    try:
        getattr(mesh_set, filter_name)(**converted)
    except pymeshlab.PyMeshLabException as error:
        message = " ".join(str(error).split())
        raise AttackFailedError(
            f"attack {attack!r}: pymeshlab {filter_name} failed: {message}"
        ) from None
    result = mesh_set.current_mesh()
    out_vertices = np.array(result.vertex_matrix(), dtype=np.float64, copy=True)
    out_faces = np.array(result.face_matrix(), dtype=np.int64, copy=True)
    del result, mesh_set
    return out_vertices, out_faces
