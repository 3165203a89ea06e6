"""Wavefront OBJ files: ``v`` and ``f`` lines (``f i/j/k`` corners read as their vertex index)."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..limits import Limits
from .parse import (
    _COMMENT,
    _WHITESPACE,
    _check_count,
    _faces_from_polygons,
    _FileProblem,
    _float_rows,
    _int_token,
    _int_tokens,
    _loadtxt,
    _require_text,
    _tokens_per_row,
)
from .source import accumulate, format_float, splice, triangle_normals, turned_normals

_OBJ_CORNER_TAIL = re.compile(rb"/\S*")  # "i/j/k", "i//k", "i/j" -> "i"


def _normalise(data: bytes) -> tuple[bytes, np.ndarray, np.ndarray]:
    """Statements one per line, without comments or indentation: (text, codes, line starts)."""
    if b"\\" in data:  # a trailing backslash continues a statement on the next line
        data = re.sub(rb"\\[ \t]*\r?\n", b" ", data)
    if b"\r" in data and b"\n" not in data:  # classic Mac line ends
        data = data.replace(b"\r", b"\n")
    if b"#" in data:
        data = _COMMENT.sub(b"", data)  # keeps every line, so line numbers stay right
    codes = np.frombuffer(data + b"\0\0", dtype=np.uint8)
    newlines = np.flatnonzero(codes == ord("\n"))
    starts = np.r_[0, newlines + 1]
    if np.any(_WHITESPACE[codes[starts]] & (codes[starts] != ord("\n"))):
        data = re.sub(rb"(?m)^[ \t\f\v]+", b"", data)  # indented statements
        codes = np.frombuffer(data + b"\0\0", dtype=np.uint8)
        newlines = np.flatnonzero(codes == ord("\n"))
        starts = np.r_[0, newlines + 1]
    return data, codes, starts


def _parse_obj(data: bytes, limits: Limits) -> tuple[np.ndarray, np.ndarray, list[str]]:
    _require_text(data, "OBJ")
    data, codes, starts = _normalise(data)
    newlines = starts[1:] - 1
    ends = np.r_[newlines, len(data)]
    # A statement is its first word: only "v x y z [w]" and "f ..." carry geometry
    # (vt, vn, vp, usemtl, mtllib, o, g, s, l, p: nothing to keep).
    first, second = codes[starts], codes[starts + 1]
    separated = (second == ord(" ")) | (second == ord("\t"))
    vertex_lines = np.flatnonzero((first == ord("v")) & separated)
    face_lines = np.flatnonzero((first == ord("f")) & separated)
    if vertex_lines.size == 0:
        raise _FileProblem("has no vertex ('v') lines: not an OBJ mesh")
    source = "the file has"
    _check_count(vertex_lines.size, limits.max_vertices, "vertices", "max_vertices", source)
    _check_count(face_lines.size, limits.max_faces, "faces", "max_faces", source)
    vertices = _float_rows(
        _lines_block(data, starts, ends, vertex_lines), vertex_lines.size, 1,
        lambda k: f"vertex {k + 1} (line {vertex_lines[k] + 1})",
    )

    def locate(k: int) -> str:
        return f"face {k + 1} (line {face_lines[k] + 1})"

    block = b"\n" + _lines_block(data, starts, ends, face_lines)
    block = block.replace(b"\nf", b"\n")[1:]  # drop the "f" of every line
    raw, sizes = _obj_polygons(block, face_lines.size, locate)
    if raw.size and np.any(raw == 0):
        corner = int(np.flatnonzero(raw == 0)[0])
        k = int(np.searchsorted(np.cumsum(sizes), corner, side="right"))
        raise _FileProblem(f"{locate(k)} uses vertex index 0; OBJ indices start at 1")
    # OBJ: i > 0 is 1-based; i < 0 counts back from the last vertex defined so far.
    flat = raw - 1
    if np.any(raw < 0):
        is_vertex = np.zeros(len(starts), dtype=bool)
        is_vertex[vertex_lines] = True
        defined_before = np.cumsum(is_vertex)[face_lines]
        flat = np.where(raw > 0, raw - 1, np.repeat(defined_before, sizes) + raw)
    faces, notes = _faces_from_polygons(flat, sizes, vertices.shape[0], locate, limits, shown=raw)
    return vertices, faces, notes


def _lines_block(data: bytes, starts: np.ndarray, ends: np.ndarray, lines: np.ndarray) -> bytes:
    """The given lines joined by newlines (one slice when they are consecutive)."""
    if lines.size == 0:
        return b""
    if lines[-1] - lines[0] + 1 == lines.size:
        return data[starts[lines[0]]:ends[lines[-1]]]
    return b"\n".join([data[s:e] for s, e in zip(starts[lines].tolist(), ends[lines].tolist(),
                                                   strict=True)])


def _obj_polygons(
    block: bytes, n_rows: int, locate: Callable[[int], str]
) -> tuple[np.ndarray, np.ndarray]:
    """OBJ face rows ('i', 'i/j', 'i//k', 'i/j/k' corners) -> (raw indices, sizes)."""
    if n_rows == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if b"/" in block:
        block = _OBJ_CORNER_TAIL.sub(b"", block)
    values = _int_tokens(block)
    if values is not None:
        per_row = _tokens_per_row(block, n_rows, values.size)
        if per_row is not None:
            return values, per_row
    flat: list[int] = []
    sizes = np.empty(n_rows, dtype=np.int64)
    for r, row in enumerate(block.split(b"\n")):
        corners = row.split()
        for corner in corners:
            flat.append(_int_token(corner, lambda r=r: f"{locate(r)}: vertex index"))
        sizes[r] = len(corners)
    return np.array(flat, dtype=np.int64), sizes


# ---- writing the file back (see meshmark.io.source) ---------------------------------------------
#: a ``v`` or ``vn`` statement at the start of a line of the file as it is: its x y z
_XYZ = re.compile(rb"(?:(?<=\n)|(?<=\r)|\A)[ \t\f\v]*(vn?)[ \t]+(\S+[ \t]+\S+[ \t]+\S+)")
_KINDS = {b"vt": "texture coordinates (vt)", b"vn": "normals (vn)", b"vp": "parameter-space vertices (vp)",
          b"mtllib": "material libraries (mtllib)", b"usemtl": "materials (usemtl)", b"g": "groups (g)",
          b"o": "objects (o)", b"s": "smoothing groups (s)", b"l": "lines (l)", b"p": "points (p)"}


@dataclass(frozen=True, eq=False)
class _ObjLayout:
    v_spans: np.ndarray  # (file vertices, 2): bytes of "x y z" of each v statement
    vn_spans: np.ndarray  # (normals, 2): bytes of "x y z" of each vn statement
    vn_values: np.ndarray  # (normals, 3)
    corner_vn: np.ndarray | None  # the normal of every face corner (-1: none); None: not mapped
    sizes: np.ndarray | None  # corners of every face, in file order

    @property
    def n_normals(self) -> int:
        return int(self.vn_spans.shape[0])


def _obj_layout(original: bytes, vertices: np.ndarray, n_triangles: int
                ) -> tuple[_ObjLayout, tuple[str, ...], list[str]]:
    """Where the positions and normals of an OBJ file sit, what else it holds, and notes.

    Raises ``_FileProblem`` (caught by the reader: the mesh then has no source) when the
    statements found in the file as it is do not give back exactly the parsed positions.
    """
    matches = list(_XYZ.finditer(original))
    v = [m for m in matches if m.group(1) == b"v"]
    vn = [m for m in matches if m.group(1) == b"vn"]
    if len(v) != vertices.shape[0]:
        raise _FileProblem(f"found {len(v)} of the {vertices.shape[0]} vertex lines as written")
    values = _xyz(b"\n".join(m.group(2) for m in v))
    if values is None or not np.array_equal(values, vertices, equal_nan=True):
        raise _FileProblem("the vertex lines as written do not give back the positions read")
    text, codes, starts = _normalise(original)
    words = Counter(re.findall(rb"(?m)^([A-Za-z_]+)[ \t]", text))
    kept = [f"{what}: {words[word]:,}" for word, what in _KINDS.items() if words[word]]
    if words[b"f"] and n_triangles != words[b"f"]:
        kept.append(f"{words[b'f']:,} faces as given (polygons; the schemes see {n_triangles:,} triangles)")
    notes: list[str] = []
    vn_values = _xyz(b"\n".join(m.group(2) for m in vn)) if vn else np.zeros((0, 3))
    corner_vn = sizes = None
    if vn and vn_values is not None and words[b"vn"] == len(vn):
        corner_vn, sizes = _corner_normals(text, len(vn))
        if corner_vn is None or int((sizes - 2).sum()) != n_triangles:
            corner_vn = sizes = None
    if vn and corner_vn is None:
        notes.append("the faces' normal indices could not be mapped: normals will be written as read")
    if vn_values is None:
        vn_values = np.zeros((len(vn), 3))
    layout = _ObjLayout(np.array([m.span(2) for m in v], dtype=np.int64).reshape(-1, 2),
                        np.array([m.span(2) for m in vn], dtype=np.int64).reshape(-1, 2),
                        vn_values, corner_vn, sizes)
    return layout, tuple(kept), notes


def _xyz(block: bytes) -> np.ndarray | None:
    try:
        values = _loadtxt(block, np.float64)
    except ValueError:
        return None
    return values if values.ndim == 2 and values.shape[1] == 3 else None


def _corner_normals(text: bytes, n_normals: int) -> tuple[np.ndarray | None, np.ndarray]:
    """The normal index of every face corner (``i/j/k``: k; -1 for none) and the face sizes."""
    corner: list[int] = []
    sizes: list[int] = []
    defined = 0
    for line in text.split(b"\n"):
        head = line[:3]
        if head.startswith(b"vn") and head[2:3] in (b" ", b"\t"):
            defined += 1
        elif head[:1] == b"f" and head[1:2] in (b" ", b"\t"):
            tokens = line[1:].split()
            sizes.append(len(tokens))
            for token in tokens:
                parts = token.split(b"/")
                try:  # the parser reads only the vertex index of a corner: the rest may be junk
                    k = int(parts[2]) if len(parts) > 2 and parts[2] else 0
                except ValueError:
                    return None, np.zeros(0, dtype=np.int64)
                corner.append(k - 1 if k > 0 else defined + k if k < 0 else -1)
    try:
        corners = np.array(corner, dtype=np.int64)
    except OverflowError:
        return None, np.zeros(0, dtype=np.int64)
    if corners.size and (corners.max() >= n_normals or corners.min() < -1):
        return None, np.array(sizes, dtype=np.int64)
    return corners, np.array(sizes, dtype=np.int64)


def _write_obj_source(source, vertices: np.ndarray, faces: np.ndarray, normals: str) -> tuple[bytes, int]:
    """The OBJ file as read with the moved vertices' positions (and normals) rewritten; the count
    of normals turned."""
    layout: _ObjLayout = source.layout
    positions, moved = source.file_positions(vertices)
    rows = np.flatnonzero(moved)
    spans = [layout.v_spans[rows]]
    texts = [b"%r %r %r" % tuple(p) for p in positions[rows].tolist()]
    turned = 0
    if normals == "recompute" and layout.corner_vn is not None and rows.size:
        new_normals, changed = _turned_corner_normals(source, layout, faces, positions, moved)
        turned = int(changed.sum())
        spans.append(layout.vn_spans[changed])
        texts += [b" ".join(format_float(x, "f4") for x in n) for n in new_normals[changed].tolist()]
    every = np.concatenate(spans)
    order = np.argsort(every[:, 0], kind="stable")
    return splice(source.data, every[order], [texts[i] for i in order.tolist()]), turned


def _turned_corner_normals(source, layout: _ObjLayout, faces: np.ndarray, positions: np.ndarray,
                           moved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each ``vn`` turned with the faces that use it (area-weighted), where one of them moved."""
    sizes, corner_vn = layout.sizes, layout.corner_vn
    n_faces, n_normals = sizes.size, layout.vn_values.shape[0]
    face_of_triangle = np.repeat(np.arange(n_faces), sizes - 2)
    face_of_corner = np.repeat(np.arange(n_faces), sizes)
    used = corner_vn >= 0
    geometric = []
    for where in (source.positions, positions):
        per_face = accumulate(face_of_triangle, triangle_normals(where[source.rows], faces), n_faces)
        geometric.append(accumulate(corner_vn[used], per_face[face_of_corner[used]], n_normals))
    face_moved = np.bincount(face_of_triangle, weights=moved[source.rows[faces]].any(axis=1),
                             minlength=n_faces) > 0
    affected = np.zeros(n_normals, dtype=bool)
    affected[corner_vn[used & face_moved[face_of_corner]]] = True
    return turned_normals(layout.vn_values, geometric[0], geometric[1], affected)
