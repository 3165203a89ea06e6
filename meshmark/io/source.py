"""What a mesh file holds besides vertex positions and triangles, kept so that a watermarked mesh
is written back as the same file with only its positions changed.

:func:`meshmark.io.load` attaches a :class:`SourceFile` to the mesh (``mesh.source``) for OBJ, PLY,
OFF and glTF/GLB files: the file's bytes, where each vertex position (and normal) sits in them,
and which file vertex each mesh vertex is.  :meth:`Mesh.with_vertices` keeps it, and
:func:`meshmark.io.save` uses it when the mesh is written in the format it was read from: every
byte but the positions of the vertices that moved (and their normals, see below) is written as
read — texture coordinates, materials, groups, colours, custom properties, comments, and polygons
of any size as given.  The schemes never see any of it: they get ``mesh.vertices`` and the
triangles ``mesh.faces``.

Normals in the file are not positions, but they describe the surface, so by default
(``normals="recompute"``) the normals at the vertices whose surface moved are turned with it:
each is rotated by the rotation that takes its geometric normal (the area-weighted normal of the
faces that use it) before the change to the one after.  Normals elsewhere stay bit for bit, and an
authored normal keeps its authored direction relative to the surface.  ``normals="keep"`` writes
every normal as read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .parse import _WHITESPACE

NORMAL_MODES = ("recompute", "keep")


@dataclass(frozen=True, eq=False)
class SourceFile:
    """A mesh file as read, for writing it back with new positions.

    Parameters
    ----------
    format : str
        The extension of the format (``".obj"``, ``".ply"``, ``".off"``, ``".gltf"``, ``".glb"``).
    data : bytes
        The file's bytes (decompressed).
    rows : (n,) int64 array
        The file vertex of each mesh vertex (the file may hold unreferenced vertices the mesh
        dropped: they are written back as read).
    positions : (N, 3) float64 array
        The positions of all file vertices as read.
    layout : object
        Where the format keeps positions and normals (format-specific).
    kept : tuple of str
        What the file holds besides positions and triangles, in words, for reports.
    normals : int
        How many normals the file holds (0: none).
    faces : (m, 3) int64 array
        The triangles as loaded (mesh numbering): the file's faces are written back as given only
        for a mesh with these triangles.

    Examples
    --------
    >>> import meshmark
    >>> mesh = meshmark.data.load("spot")
    >>> mesh.source.format, mesh.source.rows.shape[0] == mesh.n_vertices
    ('.obj', True)
    """

    format: str
    data: bytes = field(repr=False)
    rows: np.ndarray = field(repr=False)
    positions: np.ndarray = field(repr=False)
    layout: Any = field(repr=False)
    kept: tuple[str, ...] = ()
    normals: int = 0
    faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64), repr=False)

    def same_faces(self, faces: np.ndarray) -> bool:
        """Whether ``faces`` are the triangles this file was read as."""
        return faces is self.faces or (faces.shape == self.faces.shape and np.array_equal(faces, self.faces))

    def file_positions(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All file positions with the mesh's ``vertices`` in their rows, and which rows moved."""
        positions = self.positions.copy()
        positions[self.rows] = vertices
        moved = np.zeros(positions.shape[0], dtype=bool)
        moved[self.rows] = np.any(vertices != self.positions[self.rows], axis=1)
        return positions, moved


def token_spans(data: bytes | memoryview, comments: bool = False,
                line_break: int = ord("\n")) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Byte offsets (start, end) of every whitespace-separated token, and the line of each.

    With ``comments`` a ``#`` and what follows it up to a line end (``\\r`` or ``\\n``, as the OFF
    reader strips comments) count as whitespace.

    Examples
    --------
    >>> starts, ends, lines = token_spans(b"OFF # c\\n3 1 0\\n", comments=True)
    >>> starts.tolist(), ends.tolist(), lines.tolist()
    ([0, 8, 10, 12], [3, 9, 11, 13], [0, 1, 1, 1])
    """
    codes = np.frombuffer(data, dtype=np.uint8)
    space = _WHITESPACE[codes]
    if comments and codes.size:
        index = np.arange(codes.size)
        last_hash = np.maximum.accumulate(np.where(codes == ord("#"), index, -1))
        ends_comment = (codes == ord("\n")) | (codes == ord("\r"))
        last_break = np.maximum.accumulate(np.where(ends_comment, index, -1))
        space = space | (last_hash > last_break)
    solid = ~space
    edges = np.diff(np.r_[False, solid, False].astype(np.int8))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    lines = np.cumsum(codes == line_break)[starts] if starts.size else np.zeros(0, dtype=np.int64)
    return starts, ends, lines


def parse_tokens(data: bytes | memoryview, starts: np.ndarray, ends: np.ndarray) -> np.ndarray | None:
    """The tokens at these spans as float64, or None if one is not a number."""
    raw = bytes(data)
    try:
        return np.array([float(raw[s:e]) for s, e in zip(starts.tolist(), ends.tolist(), strict=True)],
                        dtype=np.float64)
    except ValueError:
        return None


def splice(data: bytes, spans: np.ndarray, texts: list[bytes]) -> bytes:
    """``data`` with each byte range ``spans[k] = (start, end)`` (sorted, disjoint) replaced by
    ``texts[k]``.

    Examples
    --------
    >>> splice(b"v 1 2 3", np.array([[2, 3], [6, 7]]), [b"1.5", b"3.25"])
    b'v 1.5 2 3.25'
    """
    if not texts:
        return data
    pieces: list[bytes] = []
    last = 0
    for (start, end), text in zip(spans.tolist(), texts, strict=True):
        pieces.append(data[last:start])
        pieces.append(text)
        last = end
    pieces.append(data[last:])
    return b"".join(pieces)


def triangle_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted (unnormalised) normal of every triangle."""
    corners = vertices[faces]
    return np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])


def accumulate(targets: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``out[t] = sum of values[i] with targets[i] == t`` for (m, 3) values."""
    return np.stack([np.bincount(targets, weights=values[:, axis], minlength=n) for axis in range(3)],
                    axis=1)


def turned_normals(normals: np.ndarray, before: np.ndarray, after: np.ndarray,
                   affected: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``normals`` turned, where ``affected``, by the rotation taking ``before`` to ``after``.

    ``before``/``after`` are the geometric normals (any length) at the same places; where either is
    zero, or they are opposite, or a normal is zero, the normal is left as it is.  Returns the
    normals and the mask of those changed.

    Examples
    --------
    >>> n = np.array([[0.0, 0.6, 0.8]])
    >>> up, side = np.array([[0.0, 0, 1]]), np.array([[0.0, 1, 0]])
    >>> turned, changed = turned_normals(n, up, side, np.array([True]))
    >>> np.round(turned, 6).tolist(), changed.tolist()
    ([[0.0, 0.8, -0.6]], [True])
    """
    out = np.array(normals, dtype=np.float64, copy=True)
    a_len = np.linalg.norm(before, axis=1)
    b_len = np.linalg.norm(after, axis=1)
    ok = affected & (a_len > 0) & (b_len > 0) & (np.linalg.norm(out, axis=1) > 0)
    a = before[ok] / a_len[ok, None]
    b = after[ok] / b_len[ok, None]
    c = np.einsum("ij,ij->i", a, b)
    v = np.cross(a, b)
    fine = c > -1 + 1e-12  # opposite normals: no unique rotation, leave the normal
    n = out[ok]
    # Rodrigues: R n = c n + v × n + v (v·n) / (1 + c)
    rotated = (c[:, None] * n + np.cross(v, n)
               + v * (np.einsum("ij,ij->i", v, n) / np.where(fine, 1 + c, 1.0))[:, None])
    rotated = np.where(fine[:, None], rotated, n)
    changed = np.zeros(out.shape[0], dtype=bool)
    where = np.flatnonzero(ok)
    differs = np.any(rotated != n, axis=1)
    out[where] = rotated
    changed[where[differs]] = True
    return out, changed


def vertex_geometric_normals(positions: np.ndarray, rows: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted normal at every file vertex from the mesh's triangles (mesh numbering)."""
    per_triangle = triangle_normals(positions[rows], faces)
    return accumulate(rows[faces].ravel(), np.repeat(per_triangle, 3, axis=0), positions.shape[0])


def turned_vertex_normals(source: SourceFile, faces: np.ndarray, new: np.ndarray, moved: np.ndarray,
                          normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex normals (PLY, OFF) turned with the surface where a face moved."""
    affected_faces = moved[source.rows[faces]].any(axis=1)
    affected = np.zeros(new.shape[0], dtype=bool)
    affected[source.rows[faces[affected_faces]].ravel()] = True
    before = vertex_geometric_normals(source.positions, source.rows, faces)
    after = vertex_geometric_normals(new, source.rows, faces)
    return turned_normals(normals, before, after, affected)


def format_float(value: float, dtype: str = "f8") -> bytes:
    """Shortest text that reads back as ``value`` in the file's type (double or float)."""
    if dtype == "f4":
        return str(np.float32(value)).encode("ascii")
    return repr(float(value)).encode("ascii")
