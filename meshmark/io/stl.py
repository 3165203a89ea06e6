"""STL files, binary and ASCII: float32 corners, bit-identical corners merged into vertices."""

from __future__ import annotations

import numpy as np

from ..limits import Limits
from .parse import _check_count, _FileProblem, _require_text, _show

_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])


def _parse_stl(data: bytes, limits: Limits) -> tuple[np.ndarray, np.ndarray, list[str]]:
    notes: list[str] = []
    n_binary = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    expected = 84 + 50 * n_binary
    is_solid = data[:5].lower() == b"solid"
    if n_binary >= 0 and (len(data) == expected or (not is_solid and len(data) > expected)):
        _check_count(n_binary, limits.max_faces, "triangles", "max_faces")
        records = np.frombuffer(data, _STL_RECORD, n_binary, 84)
        corners = records["corners"].reshape(-1, 3).astype(np.float64)
        if len(data) > expected:
            notes.append(f"ignored {len(data) - expected} bytes after the last STL triangle")
    elif is_solid:
        corners = _ascii_stl_corners(data, limits)
    elif n_binary >= 0:
        raise _FileProblem(
            f"binary STL header says {n_binary:,} triangles ({expected:,} bytes) but the file has "
            f"{len(data):,} bytes: truncated or not an STL file"
        )
    else:
        raise _FileProblem(f"only {len(data)} bytes: too short for an STL file")
    if corners.shape[0] == 0:
        raise _FileProblem("the STL file has no triangles")
    # Merge corners with bit-identical coordinates (so -0.0 and 0.0 stay apart),
    # numbering vertices in order of first appearance.
    bits = np.ascontiguousarray(corners).view(np.uint64).reshape(-1, 3)
    _, first, inverse = np.unique(bits, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    vertices = corners[first[order]]
    faces = rank[inverse.reshape(-1)].reshape(-1, 3)
    notes.append(
        f"STL stores every triangle's corners separately: merged {corners.shape[0]} corners "
        f"with bit-identical coordinates into {vertices.shape[0]} vertices (positions unchanged)"
    )
    return vertices, faces, notes


def _ascii_stl_corners(data: bytes, limits: Limits) -> np.ndarray:
    _require_text(data, "ASCII STL")
    tokens = data.lower().split()
    at = [i for i, token in enumerate(tokens) if token == b"vertex"]
    n_facets = tokens.count(b"facet")
    if not at:
        raise _FileProblem("has no 'vertex' lines: not an ASCII STL mesh")
    if len(at) != 3 * n_facets:
        raise _FileProblem(
            f"ASCII STL with {n_facets} facets but {len(at)} vertices: every facet needs exactly 3"
        )
    _check_count(n_facets, limits.max_faces, "triangles", "max_faces")
    if at[-1] + 3 >= len(tokens):
        raise _FileProblem("the file ends inside the last STL vertex: truncated")
    values = [tokens[i + k] for i in at for k in (1, 2, 3)]
    try:
        return np.array(values, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        bad = next(v for v in values if not _is_number(v))
        raise _FileProblem(f"STL vertex coordinate {_show(bad)} is not a number") from None


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True
