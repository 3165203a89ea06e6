"""Writing a PLY file back with new vertex positions: where its vertex records sit, what else
it holds, and the file with only the positions (and, if asked, the normals) changed (see
:mod:`meshmark.io.source`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parse import _FileProblem
from .ply import _PlyProperty
from .source import format_float, parse_tokens, splice, token_spans, turned_vertex_normals


@dataclass(frozen=True, eq=False)
class _PlyLayout:
    binary: bool
    order: str  # "<" or ">" ("" for ASCII)
    header: bytes  # up to and with end_header
    properties: tuple[_PlyProperty, ...]  # of the vertex element
    axes: tuple[int, ...]  # x, y, z
    normal_axes: tuple[int, ...]  # nx, ny, nz, or ()
    start: int  # binary: the vertex element's bytes in the body; ASCII: unused
    end: int
    xyz_spans: np.ndarray  # ASCII: (n, 3, 2) bytes of x, y, z in the body
    normal_spans: np.ndarray  # ASCII: (n, 3, 2), or empty
    normal_values: np.ndarray  # (n, 3) as read, or empty

    @property
    def n_normals(self) -> int:
        return int(self.normal_values.shape[0]) if self.normal_axes else 0

    def record(self, coord: str | None = None) -> np.dtype:
        """The vertex record; ``coord`` retypes x, y, z."""
        return np.dtype([(f"p{i}", self.order + (coord if coord and i in self.axes else p.dtype))
                         for i, p in enumerate(self.properties)])


def _ply_layout(data: bytes, vertices: np.ndarray, faces: np.ndarray, header: tuple, spans: dict
                ) -> tuple[_PlyLayout, tuple[str, ...], list[str]]:
    """Where a PLY file's vertex records sit, what else it holds, and notes."""
    byte_order, elements, body_start = header
    vertex = next(el for el in elements if el.name == "vertex")
    if any(p.is_list for p in vertex.properties):
        raise _FileProblem("the vertex element has list properties")
    axes = tuple(int(vertex.index_of((a,), want_list=False)) for a in "xyz")  # type: ignore[arg-type]
    found = [vertex.index_of((a,), want_list=False) for a in ("nx", "ny", "nz")]
    if None in found or any(vertex.properties[i].dtype[0] != "f" for i in found):  # type: ignore[index]
        found = []  # normals stored as integers: kept as read
    normal_axes = tuple(int(i) for i in found)  # type: ignore[arg-type]
    start, end = spans["vertex"]
    n = vertex.count
    body = memoryview(data)[body_start:]
    empty = np.zeros((0, 3, 2), dtype=np.int64)
    if byte_order is not None:
        layout = _PlyLayout(True, byte_order, data[:body_start], vertex.properties, axes, normal_axes,
                            start, end, empty, empty, np.zeros((0, 3)))
        table = np.frombuffer(body, layout.record(), n, start)
        normal_values = (np.column_stack([table[f"p{i}"].astype(np.float64) for i in normal_axes])
                         if normal_axes else np.zeros((0, 3)))
        layout = _PlyLayout(True, byte_order, data[:body_start], vertex.properties, axes, normal_axes,
                            start, end, empty, empty, normal_values)
    else:
        starts, ends, _ = token_spans(body)
        width = len(vertex.properties)
        if end - start != n * width or ends.size < end:
            raise _FileProblem("the vertex records could not be located")
        first = start + np.arange(n)[:, None] * width

        def located(columns: tuple[int, ...]) -> np.ndarray:
            index = first + np.array(columns)[None, :]
            return np.stack([starts[index], ends[index]], axis=-1)

        normal_spans = located(normal_axes) if normal_axes else empty
        normal_values = np.zeros((0, 3))
        if normal_axes:
            values = parse_tokens(body, normal_spans[..., 0].ravel(), normal_spans[..., 1].ravel())
            if values is None:
                raise _FileProblem("the vertex normals are not numbers")
            normal_values = values.reshape(n, 3)
        layout = _PlyLayout(False, "", data[:body_start], vertex.properties, axes, normal_axes, start,
                            end, located(axes), normal_spans, normal_values)
    others = [p.name for i, p in enumerate(vertex.properties) if i not in axes]
    kept = [f"vertex properties: {', '.join(others)}"] if others else []
    more = [f"{el.name} ({el.count:,}: {', '.join(p.name for p in el.properties)})"
            for el in elements if el.name != "vertex"]
    if more:
        kept.append(f"elements: {'; '.join(more)}")
    return layout, tuple(kept), []


def _retyped_header(header: bytes, coord: str) -> bytes:
    """The header with the vertex element's x, y, z declared as ``coord`` (double or float)."""
    name = {"f8": b"double", "f4": b"float"}[coord]
    out, element = [], b""
    for line in header.splitlines(keepends=True):
        words = line.split()
        if words[:1] == [b"element"] and len(words) > 1:
            element = words[1]
        elif (element == b"vertex" and len(words) == 3 and words[0] == b"property"
              and words[2] in (b"x", b"y", b"z")):
            ending = line[len(line.rstrip(b"\r\n")):]
            line = b"property " + name + b" " + words[2] + ending
        out.append(line)
    return b"".join(out)


def _write_ply_source(source, vertices: np.ndarray, faces: np.ndarray, normals: str,
                      float32: bool) -> tuple[bytes, int]:
    """The PLY file as read with new positions (x, y, z as double, or float with ``float32``)
    and, where the surface moved, turned normals; the count of normals turned."""
    layout: _PlyLayout = source.layout
    coord = "f4" if float32 else "f8"
    positions, moved = source.file_positions(vertices)
    new_normals, changed = layout.normal_values, np.zeros(layout.n_normals, dtype=bool)
    if normals == "recompute" and layout.n_normals and moved.any():
        new_normals, changed = turned_vertex_normals(source, faces, positions, moved, layout.normal_values)
    header = _retyped_header(layout.header, coord)
    body = memoryview(source.data)[len(layout.header):]
    if layout.binary:
        old = np.frombuffer(body, layout.record(), positions.shape[0], layout.start)
        table = np.empty(old.shape[0], dtype=layout.record(coord))
        for field in old.dtype.names:
            table[field] = old[field]
        for axis, column in enumerate(layout.axes):
            table[f"p{column}"] = positions[:, axis]
        for axis, column in enumerate(layout.normal_axes):
            where = np.flatnonzero(changed)
            table[f"p{column}"][where] = new_normals[where, axis]
        content = b"".join((header, bytes(body[:layout.start]), table.tobytes(), bytes(body[layout.end:])))
        return content, int(changed.sum())
    rows = np.flatnonzero(moved)
    spans = [layout.xyz_spans[rows].reshape(-1, 2)]
    texts = [format_float(x, coord) for x in positions[rows].ravel().tolist()]
    if changed.any():
        spans.append(layout.normal_spans[changed].reshape(-1, 2))
        types = [layout.properties[i].dtype for i in layout.normal_axes] * int(changed.sum())
        values = new_normals[changed].ravel().tolist()
        texts += [format_float(x, t) for x, t in zip(values, types, strict=True)]
    every = np.concatenate(spans)
    order = np.argsort(every[:, 0], kind="stable")
    return header + splice(bytes(body), every[order], [texts[i] for i in order.tolist()]), int(changed.sum())
