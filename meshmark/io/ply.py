"""PLY files, ASCII and binary of either byte order: vertex positions, faces as lists or
triangle strips."""

from __future__ import annotations

import re
import struct
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidMeshError
from ..limits import Limits, MeshLimitError
from .parse import (
    _INT64_MAX,
    _brief,
    _check_count,
    _check_fits,
    _faces_from_polygons,
    _FileProblem,
    _int_token,
    _require_text,
    _show,
)

_PLY_TYPES: dict[str, str] = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
    "int64": "i8", "uint64": "u8",
}


_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


_PLY_INDEX_NAMES = ("vertex_indices", "vertex_index")


_PLY_HEADER_SEARCH = 1 << 20  # a PLY header longer than 1 MiB is not a header


_PLY_NAME_LIMIT = 200  # element and property names are identifiers, not paragraphs


@dataclass(frozen=True)
class _PlyProperty:
    name: str
    dtype: str  # numpy code without byte order, e.g. "f4"
    count_dtype: str | None = None  # set for list properties

    @property
    def is_list(self) -> bool:
        return self.count_dtype is not None


@dataclass(frozen=True)
class _PlyElement:
    name: str
    count: int
    properties: tuple[_PlyProperty, ...]

    def index_of(self, names: tuple[str, ...], want_list: bool) -> int | None:
        for wanted in names:
            for i, prop in enumerate(self.properties):
                if prop.name == wanted and prop.is_list == want_list:
                    return i
        return None


class _HeaderLine:
    """'PLY header line N (...)', formatted only if a message needs it."""

    __slots__ = ("number", "line")

    def __init__(self, number: int, line: str) -> None:
        self.number, self.line = number, line

    def __format__(self, spec: str) -> str:
        return f"PLY header line {self.number} ({self.line.strip()[:60]!r})"


def _parse_ply_header(data: bytes) -> tuple[str | None, list[_PlyElement], int]:
    """(byte order or None for ascii, elements, offset of the body)."""
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r")):
        raise _FileProblem("not a PLY file (it does not start with 'ply')")
    match = re.search(rb"(?:^|\n)end_header[ \t]*(?:\r\n|\n|\r|$)", data[:_PLY_HEADER_SEARCH])
    if match is None:
        raise _FileProblem("no 'end_header' line found: the PLY header is truncated or corrupt")
    lines = data[:match.start()].decode("latin-1").replace("\r", "\n").split("\n")
    byte_order: str | None = "?"
    elements: list[tuple[str, int, list[_PlyProperty]]] = []
    seen: list[set[str]] = []  # property names of each element
    for number, line in enumerate(lines[1:], start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        where = _HeaderLine(number, line)
        keyword = words[0]
        if keyword == "format":
            if len(words) < 2 or words[1] not in _PLY_FORMATS:
                raise _FileProblem(
                    f"{where}: unknown format; expected ascii, binary_little_endian or "
                    "binary_big_endian"
                )
            byte_order = _PLY_FORMATS[words[1]]
        elif keyword == "element":
            if len(words) != 3:
                raise _FileProblem(f"{where}: expected 'element <name> <count>'")
            try:
                count = int(words[2])
            except ValueError:
                raise _FileProblem(f"{where}: the element count is not an integer") from None
            if count < 0:
                raise _FileProblem(f"{where}: negative element count")
            if len(words[1]) > _PLY_NAME_LIMIT:
                raise _FileProblem(f"{where}: an element name longer than {_PLY_NAME_LIMIT} characters")
            elements.append((words[1], count, []))
            seen.append(set())
        elif keyword == "property":
            if not elements:
                raise _FileProblem(f"{where}: property before any element")
            if len(words) == 5 and words[1] == "list":
                if words[2] not in _PLY_TYPES or words[3] not in _PLY_TYPES:
                    raise _FileProblem(f"{where}: unknown PLY type")
                if _PLY_TYPES[words[2]][0] == "f":
                    raise _FileProblem(f"{where}: a list count must have an integer type")
                prop = _PlyProperty(words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]])
            elif len(words) == 3 and words[1] != "list":
                if words[1] not in _PLY_TYPES:
                    raise _FileProblem(f"{where}: unknown PLY type {_brief(words[1])}")
                prop = _PlyProperty(words[2], _PLY_TYPES[words[1]])
            else:
                raise _FileProblem(
                    f"{where}: expected 'property <type> <name>' or "
                    "'property list <count type> <item type> <name>'"
                )
            if len(prop.name) > _PLY_NAME_LIMIT:
                raise _FileProblem(f"{where}: a property name longer than {_PLY_NAME_LIMIT} characters")
            if prop.name in seen[-1]:  # a set: a 1 MiB header of properties stays linear
                raise _FileProblem(f"{where}: duplicate property {prop.name!r}")
            seen[-1].add(prop.name)
            elements[-1][2].append(prop)
        else:
            raise _FileProblem(f"{where}: unknown keyword {_brief(keyword)}")
    if byte_order == "?":
        raise _FileProblem("the PLY header has no 'format' line")
    parsed = [_PlyElement(n, c, tuple(p)) for n, c, p in elements]
    return byte_order, parsed, match.end()


def _parse_ply(data: bytes, limits: Limits, header: tuple | None = None, spans: dict | None = None,
               ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Vertices, triangles and notes; ``spans`` (if given) receives where each element's records
    start and end in the body (bytes in a binary file, tokens in an ASCII one)."""
    byte_order, elements, body_start = header if header is not None else _parse_ply_header(data)
    body = memoryview(data)[body_start:]
    names = [el.name for el in elements]
    counts = Counter(names)  # not names.count(): quadratic in a header of 10^5 elements
    for dup in sorted(n for n in ("vertex", "face", "tristrips") if counts[n] > 1):
        raise _FileProblem(f"the PLY header declares the element {dup!r} twice")
    if "vertex" not in names:
        raise _FileProblem("the PLY header declares no 'vertex' element")

    # What to pull out of each element: vertex x,y,z; face/tristrips index list.
    wanted: dict[str, tuple[int, ...]] = {}
    for el in elements:
        if el.name == "vertex":
            axes = [el.index_of((axis,), want_list=False) for axis in "xyz"]
            if None in axes:
                raise _FileProblem("the PLY vertex element lacks scalar x, y and z properties")
            wanted[el.name] = tuple(int(axis) for axis in axes if axis is not None)
            _check_count(el.count, limits.max_vertices, "vertices", "max_vertices")
        elif el.name in ("face", "tristrips"):
            index = el.index_of(_PLY_INDEX_NAMES, want_list=True)
            if index is None:
                raise _FileProblem(
                    f"the PLY {el.name} element has no 'vertex_indices' list property"
                )
            wanted[el.name] = (index,)
            _check_count(el.count, limits.max_faces, f"{el.name} records", "max_faces")
    # Header against the real size, before any allocation sized by the header.
    for el in elements:
        if byte_order is None:  # ascii: >= 2 bytes ("0 ") per value or list count
            need = 2 * el.count * len(el.properties) - 1
        else:
            smallest = sum(np.dtype(p.count_dtype or p.dtype).itemsize for p in el.properties)
            need = el.count * smallest
        if el.count and el.properties:
            _check_fits(need, len(body), f"{el.count:,} {el.name!r} records")

    if byte_order is None:
        _require_text(bytes(body), "ASCII PLY")
        reader = _PlyAsciiReader(bytes(body))
    else:
        reader = _PlyBinaryReader(body, byte_order)
    extracted: dict[str, list[np.ndarray]] = {}
    skipped = []
    for el in elements:
        begin = reader.position
        columns = reader.read(el, wanted.get(el.name, ()))
        if spans is not None:
            spans[el.name] = (begin, reader.position)
        if el.name in wanted:
            extracted[el.name] = columns
        elif el.count:
            skipped.append(f"{el.name} ({el.count})")

    vertex_el = next(el for el in elements if el.name == "vertex")
    vertices = np.column_stack([col.astype(np.float64) for col in extracted["vertex"]])
    vertices = vertices.reshape(vertex_el.count, 3)
    notes: list[str] = []
    if skipped:
        notes.append(f"ignored PLY elements: {', '.join(skipped)}")
    blocks = []
    if "face" in extracted:
        flat, sizes = extracted["face"]
        faces, more = _faces_from_polygons(
            _integral(flat, "the PLY 'face' element"), sizes, vertex_el.count, lambda k: f"face {k}", limits
        )
        blocks.append(faces)
        notes += more
    if "tristrips" in extracted:
        flat, sizes = extracted["tristrips"]
        if flat.dtype.kind == "u":  # an unsigned index type spells the -1 restart as its max
            restart = flat == np.iinfo(flat.dtype).max
            indices = _integral(np.where(restart, 0, flat), "the PLY 'tristrips' element")
            indices[restart] = -1
        else:
            indices = _integral(flat, "the PLY 'tristrips' element")
        triangles, note = _decode_tristrips(indices, sizes, vertex_el.count)
        blocks.append(triangles)
        notes.append(note)
    faces = np.concatenate(blocks) if blocks else np.zeros((0, 3), dtype=np.int64)
    if faces.shape[0] > limits.max_faces:
        raise _FileProblem(f"{faces.shape[0]:,} triangles, above max_faces={limits.max_faces:,}",
                           MeshLimitError)
    return vertices, faces, notes


def _integral(values: np.ndarray, element: str) -> np.ndarray:
    """int64 indices; float-typed index lists must hold whole numbers."""
    if values.dtype.kind == "f":
        if not np.all(np.isfinite(values)) or not np.all(values == np.floor(values)):
            raise _FileProblem(f"{element} has non-integer vertex indices")
        if values.size and np.abs(values).max() >= 2.0**62:  # a cast would wrap around
            raise _FileProblem(f"{element} has vertex indices out of range", InvalidMeshError)
    elif values.dtype == np.uint64 and values.size and values.max() > _INT64_MAX:
        raise _FileProblem(f"{element} has vertex indices out of range", InvalidMeshError)
    return values.astype(np.int64)


class _PlyBinaryReader:
    """Walks the binary PLY body element by element (numpy structured dtypes)."""

    def __init__(self, body: memoryview, byte_order: str) -> None:
        self.body = body
        self.order = byte_order
        self.offset = 0

    @property
    def position(self) -> int:
        return self.offset

    def _dtype(self, code: str) -> np.dtype:
        return np.dtype(self.order + code)

    def read(self, el: _PlyElement, wanted: tuple[int, ...]) -> list[np.ndarray]:
        """Columns of the ``wanted`` properties; a list property gives [flat, sizes]."""
        if el.count == 0 or not el.properties:
            return _empty_columns(el, wanted)
        if not any(p.is_list for p in el.properties):
            return self._read_fixed(el, wanted, [])
        first = self._first_record_counts(el)
        records = self._read_fixed(el, wanted, first, check_only=True)
        if records is not None:
            return records
        return self._read_general(el, wanted)

    def _record_dtype(self, el: _PlyElement, counts: list[int]) -> np.dtype:
        fields = []
        list_number = 0
        for i, prop in enumerate(el.properties):
            if prop.is_list:
                fields.append((f"n{i}", self._dtype(prop.count_dtype)))
                fields.append((f"p{i}", self._dtype(prop.dtype), (counts[list_number],)))
                list_number += 1
            else:
                fields.append((f"p{i}", self._dtype(prop.dtype)))
        return np.dtype(fields)

    def _truncated(self, el: _PlyElement, need: int) -> _FileProblem:
        return _FileProblem(
            f"the file ends inside the PLY {el.name!r} element (needs {need:,} more bytes, "
            f"{len(self.body) - self.offset:,} left): truncated"
        )

    def _first_record_counts(self, el: _PlyElement) -> list[int]:
        pos, counts = self.offset, []
        for prop in el.properties:
            if prop.is_list:
                count_type = self._dtype(prop.count_dtype)
                if pos + count_type.itemsize > len(self.body):
                    raise self._truncated(el, pos + count_type.itemsize - self.offset)
                count = int(np.frombuffer(self.body, count_type, 1, pos)[0])
                if count < 0:
                    raise _FileProblem(f"the PLY {el.name!r} element has a negative list length")
                counts.append(count)
                pos += count_type.itemsize + count * np.dtype(prop.dtype).itemsize
            else:
                pos += np.dtype(prop.dtype).itemsize
            if pos > len(self.body):
                raise self._truncated(el, pos - self.offset)
        return counts

    def _read_fixed(self, el: _PlyElement, wanted: tuple[int, ...], counts: list[int],
                    check_only: bool = False) -> list[np.ndarray] | None:
        """All records alike (no lists, or every list as long as in the first record).

        With ``check_only`` the assumption is verified; ``None`` means it does not hold.
        """
        record = self._record_dtype(el, counts)
        need = el.count * record.itemsize
        if need > len(self.body) - self.offset:
            if check_only:
                return None
            raise self._truncated(el, need)
        table = np.frombuffer(self.body, record, el.count, self.offset)
        list_fields = [f"n{i}" for i, p in enumerate(el.properties) if p.is_list]
        for field, count in zip(list_fields, counts, strict=True):
            if not np.all(table[field] == count):
                return None
        self.offset += need
        columns: list[np.ndarray] = []
        for i in wanted:
            values = table[f"p{i}"]
            if el.properties[i].is_list:
                columns += [values.reshape(-1), np.full(el.count, values.shape[1], dtype=np.int64)]
            else:
                columns.append(values)
        return columns

    def _read_general(self, el: _PlyElement, wanted: tuple[int, ...]) -> list[np.ndarray]:
        """Records of varying length: one pass over the counts, then a vectorised gather."""
        steps = []  # (count struct or None, item size, where to record the offsets or None)
        starts: dict[int, list[int]] = {i: [] for i in wanted}
        lengths: dict[int, list[int]] = {i: [] for i in wanted}
        for i, prop in enumerate(el.properties):
            count_struct = None
            if prop.is_list:
                count_struct = struct.Struct(self.order + np.dtype(prop.count_dtype).char)
            item_size = np.dtype(prop.dtype).itemsize
            steps.append((count_struct, item_size, starts.get(i), lengths.get(i)))
        body, pos, end = self.body, self.offset, len(self.body)
        for _ in range(el.count):
            for count_struct, item_size, start_list, length_list in steps:
                if count_struct is None:
                    if start_list is not None:
                        start_list.append(pos)
                    pos += item_size
                    continue
                if pos + count_struct.size > end:
                    raise self._truncated(el, pos + count_struct.size - self.offset)
                count = count_struct.unpack_from(body, pos)[0]
                pos += count_struct.size
                if count < 0:
                    raise _FileProblem(f"the PLY {el.name!r} element has a negative list length")
                if start_list is not None:
                    start_list.append(pos)
                    length_list.append(count)
                pos += count * item_size
            if pos > end:
                raise self._truncated(el, pos - self.offset)
        self.offset = pos
        columns: list[np.ndarray] = []
        everything = np.frombuffer(body, np.uint8)
        for i in wanted:
            prop = el.properties[i]
            item = self._dtype(prop.dtype)
            start = np.array(starts[i], dtype=np.int64)
            sizes = np.array(lengths[i], dtype=np.int64) if prop.is_list else np.ones_like(start)
            total = int(sizes.sum())
            # Byte offset of every item: record offset + rank in its list * item size.
            rank = np.arange(total) - np.repeat(np.cumsum(sizes) - sizes, sizes)
            item_start = np.repeat(start, sizes) + rank * item.itemsize
            item_bytes = everything[item_start[:, None] + np.arange(item.itemsize)]
            values = item_bytes.view(item).reshape(-1)
            columns += [values, sizes] if prop.is_list else [values]
        return columns


class _PlyAsciiReader:
    """Walks the ASCII PLY body token by token (records need not be one per line)."""

    def __init__(self, body: bytes) -> None:
        self.tokens = body.split()
        self.pos = 0

    @property
    def position(self) -> int:
        return self.pos

    def _truncated(self, el: _PlyElement) -> _FileProblem:
        return _FileProblem(
            f"the file ends inside the PLY {el.name!r} element (fewer {el.name} records than "
            f"the header's {el.count:,}): truncated"
        )

    def _numbers(self, tokens: list[bytes], el: _PlyElement, integers: bool) -> np.ndarray:
        try:
            return np.array(tokens, dtype=np.int64 if integers else np.float64)
        except (ValueError, OverflowError):
            pass
        try:
            return np.array(tokens, dtype=np.float64)
        except ValueError:
            for token in tokens:
                try:
                    float(token)
                except ValueError:
                    raise _FileProblem(
                        f"the PLY {el.name!r} element contains {_show(token)}, not a number"
                    ) from None
            raise

    def _count(self, token: bytes, el: _PlyElement) -> int:
        count = _int_token(token, lambda: f"the PLY {el.name!r} element (list length)")
        if count < 0:
            raise _FileProblem(f"the PLY {el.name!r} element has a negative list length")
        return count

    def read(self, el: _PlyElement, wanted: tuple[int, ...]) -> list[np.ndarray]:
        tokens, start = self.tokens, self.pos
        if not any(p.is_list for p in el.properties):
            width = len(el.properties)
            end = start + el.count * width
            if end > len(tokens):
                raise self._truncated(el)
            self.pos = end
            if not wanted:
                return []
            table = self._numbers(tokens[start:end], el, integers=False).reshape(el.count, width)
            return [table[:, i] for i in wanted]
        if el.count == 0:
            return _empty_columns(el, wanted)
        # Fast path: every record as long as the first.
        pos, counts, layout = start, [], []
        for prop in el.properties:
            if pos >= len(tokens):
                raise self._truncated(el)
            if prop.is_list:
                count = self._count(tokens[pos], el)
                counts.append(count)
                layout.append((pos - start, count))
                pos += 1 + count
            else:
                layout.append((pos - start, None))
                pos += 1
        width = pos - start
        end = start + el.count * width
        table = None
        if end <= len(tokens):
            integers = all(p.dtype[0] != "f" for p in el.properties)
            try:
                table = self._numbers(tokens[start:end], el, integers).reshape(el.count, width)
            except _FileProblem:  # maybe records differ in length: the general pass tells
                table = None
        if table is not None:
            lists = [(column, count) for column, count in layout if count is not None]
            if all(np.all(table[:, column] == count) for column, count in lists):
                self.pos = end
                columns: list[np.ndarray] = []
                for i in wanted:
                    column, count = layout[i]
                    if count is None:
                        columns.append(table[:, column])
                    else:
                        values = table[:, column + 1:column + 1 + count].reshape(-1)
                        columns += [values, np.full(el.count, count, dtype=np.int64)]
                return columns
        return self._read_general(el, wanted)

    def _read_general(self, el: _PlyElement, wanted: tuple[int, ...]) -> list[np.ndarray]:
        tokens, pos, end = self.tokens, self.pos, len(self.tokens)
        items: dict[int, list[bytes]] = {i: [] for i in wanted}
        sizes: dict[int, list[int]] = {i: [] for i in wanted}
        steps = [(prop.is_list, items.get(i), sizes.get(i)) for i, prop in enumerate(el.properties)]
        for _ in range(el.count):
            for listed, item_list, size_list in steps:
                if pos >= end:
                    raise self._truncated(el)
                if not listed:
                    if item_list is not None:
                        item_list.append(tokens[pos])
                    pos += 1
                    continue
                count = self._count(tokens[pos], el)
                pos += 1
                if item_list is not None:
                    item_list += tokens[pos:pos + count]
                    size_list.append(count)
                pos += count
            if pos > end:
                raise self._truncated(el)
        self.pos = pos
        columns: list[np.ndarray] = []
        for i in wanted:
            prop = el.properties[i]
            values = self._numbers(items[i], el, integers=prop.dtype[0] != "f")
            columns += [values, np.array(sizes[i], dtype=np.int64)] if prop.is_list else [values]
        return columns


def _empty_columns(el: _PlyElement, wanted: tuple[int, ...]) -> list[np.ndarray]:
    columns: list[np.ndarray] = []
    for i in wanted:
        if el.properties[i].is_list:
            columns += [np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)]
        else:
            columns.append(np.zeros(0))
    return columns


def _decode_tristrips(
    flat: np.ndarray, sizes: np.ndarray, n_vertices: int
) -> tuple[np.ndarray, str]:
    """Triangles of PLY triangle strips; -1 restarts a strip.

    Triangle j of a strip (s0, s1, ...) is (sj, sj+1, sj+2) for even j and
    (sj+1, sj, sj+2) for odd j, so all keep the winding of the first; triangles with
    a repeated vertex (used to stitch strips) are skipped.
    """
    bad = np.flatnonzero((flat < -1) | (flat >= n_vertices))
    if bad.size:
        raise _FileProblem(
            f"a triangle strip refers to vertex {flat[bad[0]]}, but the file has {n_vertices} "
            "vertices", InvalidMeshError,
        )
    # Records are separate strips: join them with restarts.
    ends = np.cumsum(sizes)
    strip = np.insert(flat, ends[:-1], -1) if sizes.size > 1 else flat
    n = strip.size
    n_strips = int(np.count_nonzero(np.diff(np.r_[-1, strip] == -1) & (strip != -1)))
    if n < 3:
        note = f"decoded {n_strips} triangle strips into 0 triangles"
        return np.zeros((0, 3), dtype=np.int64), note
    a, b, c = strip[:-2], strip[1:-1], strip[2:]
    restart = np.where(strip == -1, np.arange(n), -1)
    last_restart = np.maximum.accumulate(restart)[:-2]
    odd = (np.arange(n - 2) - last_restart - 1) % 2 == 1
    inside = (a >= 0) & (b >= 0) & (c >= 0)
    degenerate = (a == b) | (b == c) | (a == c)
    keep = inside & ~degenerate
    triangles = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)[keep]
    note = (
        f"decoded {n_strips} triangle strip{'s' if n_strips != 1 else ''} into "
        f"{triangles.shape[0]} triangles (skipped {int(np.count_nonzero(inside & degenerate))} "
        "degenerate strip triangles)"
    )
    return triangles, note
