"""OFF files (``OFF``, ``COFF``, ``NOFF``, ``STOFF`` headers): vertices, then polygons."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..limits import Limits
from .parse import (
    _check_count,
    _check_fits,
    _faces_from_polygons,
    _FileProblem,
    _float_rows,
    _gather,
    _int_token,
    _int_tokens,
    _require_text,
    _show,
    _TextLines,
    _tokens_per_row,
)
from .source import format_float, parse_tokens, splice, token_spans, turned_vertex_normals

_OFF_KEYWORD = re.compile(rb"(ST)?C?N?OFF", re.IGNORECASE)


def _parse_off(data: bytes, limits: Limits) -> tuple[np.ndarray, np.ndarray, list[str]]:
    _require_text(data, "OFF")
    text = _TextLines(data)
    if text.count == 0:
        raise _FileProblem("contains only comments or blanks: not an OFF file")
    head = text.line(0).split()
    keyword = head[0]
    if not _OFF_KEYWORD.fullmatch(keyword):
        if keyword.upper().endswith(b"OFF"):
            raise _FileProblem(f"{_show(keyword)} OFF files (4D/nD) are not supported; only 3D OFF")
        raise _FileProblem(
            f"not an OFF file: the first line starts with {_show(keyword)}, expected 'OFF'"
        )
    count_tokens, first = head[1:], 1
    if count_tokens and count_tokens[0].upper() == b"BINARY":
        raise _FileProblem("binary OFF is not supported; convert it to ASCII OFF or PLY")
    if not count_tokens:
        if text.count < 2:
            raise _FileProblem("the file ends before the vertex/face counts line")
        count_tokens, first = text.line(1).split(), 2
    if len(count_tokens) < 2:
        raise _FileProblem(
            f"line {text.line_number(first - 1)} should give 'vertices faces [edges]' counts"
        )
    n_vertices = _int_token(
        count_tokens[0], lambda: f"line {text.line_number(first - 1)} (vertex count)"
    )
    n_faces = _int_token(
        count_tokens[1], lambda: f"line {text.line_number(first - 1)} (face count)"
    )
    _check_count(n_vertices, limits.max_vertices, "vertices", "max_vertices")
    _check_count(n_faces, limits.max_faces, "faces", "max_faces")
    # Every vertex line needs >= 6 bytes ("0 0 0\n"), every face line >= 2.
    _check_fits(6 * n_vertices + 2 * n_faces - 1, len(data),
                f"{n_vertices:,} vertices and {n_faces:,} faces")

    available = text.count - first
    if available < n_vertices:
        raise _FileProblem(
            f"the file ends after {available} of the {n_vertices} vertices the header "
            "declares: truncated"
        )
    vertices = _float_rows(
        text.block(first, n_vertices), n_vertices, 0,
        lambda k: f"vertex {k} (line {text.line_number(first + k)})",
    )
    face_start = first + n_vertices
    available = text.count - face_start
    if available < n_faces:
        raise _FileProblem(
            f"the file ends after {available} of the {n_faces} faces the header declares: "
            "truncated"
        )

    def locate(k: int) -> str:
        return f"face {k} (line {text.line_number(face_start + k)})"

    flat, sizes = _off_polygons(text.block(face_start, n_faces), n_faces, locate)
    faces, notes = _faces_from_polygons(flat, sizes, n_vertices, locate, limits)
    return vertices, faces, notes


def _off_polygons(
    block: bytes, n_rows: int, locate: Callable[[int], str]
) -> tuple[np.ndarray, np.ndarray]:
    """OFF face rows 'k i1 .. ik [colour...]' -> (flat indices, sizes)."""
    if n_rows == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    values = _int_tokens(block)
    if values is not None and values.size:
        k = int(values[0])
        if 0 <= k and values.size == n_rows * (k + 1):
            table = values.reshape(n_rows, k + 1)
            # Every record starts with k, so (by induction) every record is k+1 long.
            if np.all(table[:, 0] == k):
                return table[:, 1:].ravel(), np.full(n_rows, k, dtype=np.int64)
        per_row = _tokens_per_row(block, n_rows, values.size)
        if per_row is not None:  # mixed polygon sizes, maybe integer colours after them
            offsets = np.cumsum(per_row) - per_row
            sizes = values[offsets]
            if np.all(per_row > 0) and np.all(sizes >= 0) and np.all(sizes < per_row):
                return _gather(values, offsets + 1, sizes), sizes
    # Slow path: float colours, or an error to report with its line.
    flat: list[int] = []
    sizes = np.empty(n_rows, dtype=np.int64)
    for r, row in enumerate(block.split(b"\n")):
        tokens = row.split()
        k = _int_token(tokens[0], lambda r=r: f"{locate(r)} (corner count)")
        if k < 0 or len(tokens) < 1 + k:
            raise _FileProblem(f"{locate(r)} says {k} corners but lists {len(tokens) - 1} values")
        for token in tokens[1:1 + k]:
            flat.append(_int_token(token, lambda r=r: f"{locate(r)}: face index"))
        sizes[r] = k
    return np.array(flat, dtype=np.int64), sizes


# ---- writing the file back (see meshmark.io.source) ---------------------------------------------
@dataclass(frozen=True, eq=False)
class _OffLayout:
    xyz_spans: np.ndarray  # (file vertices, 3, 2): bytes of x, y, z
    normal_spans: np.ndarray  # (file vertices, 3, 2) for NOFF, else empty
    normal_values: np.ndarray

    @property
    def n_normals(self) -> int:
        return int(self.normal_values.shape[0])


def _off_layout(data: bytes, vertices: np.ndarray, faces: np.ndarray, header, spans
                ) -> tuple[_OffLayout, tuple[str, ...], list[str]]:
    """Where an OFF file's vertex coordinates (and NOFF normals) sit, and what else it holds."""
    line_break = ord("\n") if b"\n" in data or b"\r" not in data else ord("\r")
    starts, ends, lines = token_spans(data, comments=True, line_break=line_break)
    first_tokens = np.flatnonzero(np.r_[True, lines[1:] != lines[:-1]]) if lines.size else lines
    per_line = np.diff(np.r_[first_tokens, starts.size])
    n = vertices.shape[0]
    first = 1 if per_line.size and per_line[0] > 1 else 2  # "OFF n m k" or "OFF" then "n m k"
    keyword = data[starts[0]:ends[0]].upper() if starts.size else b""
    with_normals = b"N" in keyword[:-3]
    need = 6 if with_normals else 3
    if first_tokens.size < first + n or (n and per_line[first:first + n].min() < need):
        raise _FileProblem("the vertex lines could not be located")
    index = first_tokens[first:first + n, None] + np.arange(need)[None, :]
    located = np.stack([starts[index], ends[index]], axis=-1)
    # the tokens are the reader's own (same whitespace, same comments): a sample confirms it
    sample = np.unique(np.linspace(0, n - 1, min(n, 64)).astype(np.int64)) if n else np.zeros(0, np.int64)
    values = parse_tokens(data, located[sample, :3, 0].ravel(), located[sample, :3, 1].ravel())
    if values is None or not np.array_equal(values.reshape(-1, 3), vertices[sample], equal_nan=True):
        raise _FileProblem("the vertex lines as written do not give back the positions read")
    normal_values = np.zeros((0, 3))
    if with_normals:
        normal_values = parse_tokens(data, located[:, 3:6, 0].ravel(), located[:, 3:6, 1].ravel())
        if normal_values is None:
            raise _FileProblem("the vertex normals are not numbers")
        normal_values = normal_values.reshape(n, 3)
    kept = []
    if n and per_line[first:first + n].max() > need:
        kept.append("vertex colours or texture coordinates")
    count_at = first_tokens[first - 1] + (1 if first == 1 else 0) + 1  # the face count
    n_faces = int(parse_tokens(data, starts[count_at:count_at + 1], ends[count_at:count_at + 1])[0])
    # k-gons give k - 2 triangles, and a face line holds k + 1 tokens before any colour
    face_tokens = int(per_line[first + n:first + n + n_faces].sum())
    if face_tokens > 3 * n_faces + faces.shape[0]:
        kept.append("face colours")
    if faces.shape[0] != n_faces:
        kept.append(f"{n_faces:,} faces as given (polygons; the schemes see {faces.shape[0]:,} triangles)")
    layout = _OffLayout(located[:, :3], located[:, 3:6] if with_normals else np.zeros((0, 3, 2), np.int64),
                        normal_values)
    return layout, tuple(kept), []


def _write_off_source(source, vertices: np.ndarray, faces: np.ndarray, normals: str) -> tuple[bytes, int]:
    """The OFF file as read with the moved vertices' coordinates (and NOFF normals) rewritten."""
    layout: _OffLayout = source.layout
    positions, moved = source.file_positions(vertices)
    rows = np.flatnonzero(moved)
    spans = [layout.xyz_spans[rows].reshape(-1, 2)]
    texts = [format_float(x) for x in positions[rows].ravel().tolist()]
    turned = 0
    if normals == "recompute" and layout.n_normals and rows.size:
        new_normals, changed = turned_vertex_normals(source, faces, positions, moved, layout.normal_values)
        turned = int(changed.sum())
        spans.append(layout.normal_spans[changed].reshape(-1, 2))
        texts += [format_float(x, "f4") for x in new_normals[changed].ravel().tolist()]
    every = np.concatenate(spans)
    order = np.argsort(every[:, 0], kind="stable")
    return splice(source.data, every[order], [texts[i] for i in order.tolist()]), turned
