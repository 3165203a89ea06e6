"""Wavefront OBJ files: ``v`` and ``f`` lines (``f i/j/k`` corners read as their vertex index)."""

from __future__ import annotations

import re
from collections.abc import Callable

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
    _require_text,
    _tokens_per_row,
)

_OBJ_CORNER_TAIL = re.compile(rb"/\S*")  # "i/j/k", "i//k", "i/j" -> "i"


def _parse_obj(data: bytes, limits: Limits) -> tuple[np.ndarray, np.ndarray, list[str]]:
    _require_text(data, "OBJ")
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
