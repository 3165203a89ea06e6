"""Read and write triangle meshes without losing a bit of the float64 vertex positions.

The watermark is a relative radial change of about 1e-6 in float64 coordinates, so
every reader here keeps the file's vertex order and values exactly (decimal text is
parsed with correctly rounded double precision) and every lossless writer writes
doubles (binary PLY) or shortest round-trip decimals (``repr``: ASCII PLY, OFF,
OBJ).  Formats that store float32 (STL, glTF/GLB, ``float32=True`` PLY) are refused unless the
caller passes ``allow_lossy=True``.

A mesh read from an OBJ, PLY, OFF or glTF/GLB file keeps the rest of the file in ``mesh.source``
(:mod:`.source`): written in the same format, it is the same file with only the moved positions
(and the normals at them) changed.

Readers never merge or reorder vertices; the only exceptions are spelled out in
``mesh.notes``: unreferenced vertices are dropped by default (the order of the others
is kept) and STL corners with bit-identical coordinates are merged.

All parsers are written with numpy (glTF's JSON is modelled by pygltflib), check every count
in a header against the limits and against the file size *before* allocating, and
turn every failure into a one-line :class:`~meshmark.errors.MeshFormatError` or
:class:`~meshmark.errors.InvalidMeshError` that starts with the file path.

Files are hostile until parsed: only regular files are opened (never blocking on a
FIFO), text is screened chunk by chunk for NUL bytes and over-long lines before it is
kept, binary PLY/STL are read no further than their headers allow, ``.gz`` and
``.npz`` payloads are bounded while they are decompressed, and the limits
(:class:`meshmark.limits.Limits`, also from ``MESHMARK_*`` variables) raise a
:class:`~meshmark.limits.MeshLimitError`.

The guarded reader is :mod:`.reader`, each format has a module (:mod:`.off`, :mod:`.obj`,
:mod:`.ply`, :mod:`.stl`, :mod:`.npz`, :mod:`.gltf`) and the writers are in :mod:`.write`.

Examples
--------
>>> import os, tempfile
>>> import numpy as np
>>> from meshmark.mesh import Mesh
>>> mesh = Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1 / 3, 0]]), np.array([[0, 1, 2]]))
>>> path = os.path.join(tempfile.mkdtemp(), "triangle.ply")
>>> save(mesh, path)
[]
>>> again = load(path)
>>> bool(np.array_equal(again.vertices, mesh.vertices))
True
"""

from .reader import SUPPORTED_READ, load
from .write import SUPPORTED_WRITE, check_target, save

__all__ = ["SUPPORTED_READ", "SUPPORTED_WRITE", "check_target", "load", "save"]
