"""OFF files (``OFF``, ``COFF``, ``NOFF``, ``STOFF`` headers): vertices, then polygons."""

from __future__ import annotations

import re
from collections.abc import Callable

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
