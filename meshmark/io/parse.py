"""Pieces every mesh parser shares: the internal error that ``load`` prefixes with the path, text
scanning helpers, count and size checks made before anything is allocated, and the
triangulation of polygons."""

from __future__ import annotations

import io as _stdio
import re
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import InvalidMeshError, MeshFormatError, MeshmarkError
from ..limits import Limits, MeshLimitError, raise_advice

_COMMENT = re.compile(rb"#[^\r\n]*")


_BLANK_LINE = re.compile(rb"\n[ \t\r\f\v]*\n")


_WHITESPACE = np.zeros(256, dtype=bool)


_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True


class _FileProblem(Exception):
    """Internal: what is wrong with a file, without its path (``load`` prefixes it)."""

    def __init__(self, message: str, kind: type[MeshmarkError] = MeshFormatError) -> None:
        super().__init__(message)
        self.kind = kind


def _format_of(path: Path, supported: tuple[str, ...], name: str, verb: str) -> tuple[str, bool]:
    """(".ply", gzipped?) from the file name, or a clear error listing what works."""
    lower = path.name.lower()
    gzipped = lower.endswith(".gz")
    ext = Path(lower[:-3]).suffix if gzipped else Path(lower).suffix
    key = ext + (".gz" if gzipped else "")
    if not ext or key not in supported:
        what = f"cannot {verb} {key} files" if ext else "the file name has no extension"
        raise MeshFormatError(f"{name}: {what}; supported extensions: {', '.join(supported)}")
    return ext, gzipped


_RATIO_FLOOR = 64 * 2**20  # payloads this small are never refused for their gzip ratio


def _check_expansion(produced: int, stored: int, limits: Limits, what: str) -> None:
    """Refuse a payload beyond ``max_bytes`` or expanding suspiciously (a gzip/zip bomb)."""
    if produced > limits.max_bytes:
        raise _FileProblem(
            f"{what} more than max_bytes={limits.max_bytes:,} bytes; if it really is a mesh, "
            f"{raise_advice('max_bytes')}", MeshLimitError,
        )
    if produced > max(_RATIO_FLOOR, limits.max_gzip_ratio * stored):
        raise _FileProblem(
            f"{what} more than {limits.max_gzip_ratio:g} times its compressed size "
            f"({stored:,} bytes): a decompression bomb? If it really is a mesh, "
            f"{raise_advice('max_gzip_ratio')}", MeshLimitError,
        )


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _show(token: bytes, limit: int = 40) -> str:
    """A token for a message: printable, short."""
    text = token[:limit].decode("latin-1")
    return repr(text + ("..." if len(token) > limit else ""))


def _brief(value: object, limit: int = 40) -> str:
    """``repr`` of a value from the file, cut short for a one-line message."""
    text = value if isinstance(value, str) else str(value)
    return repr(text[:limit] + ("..." if len(text) > limit else ""))


def _require_text(data: bytes, what: str) -> None:
    if b"\x00" in data:
        raise _FileProblem(f"contains binary data (NUL bytes): not a text {what} file")


def _check_count(count: int, limit: int, what: str, limit_name: str,
                 source: str = "the header declares") -> None:
    if count < 0:
        raise _FileProblem(f"{source} a negative number of {what} ({count})")
    if count > limit:
        raise _FileProblem(
            f"{source} {count:,} {what}, above {limit_name}={limit:,}; if the file really is that big, "
            f"{raise_advice(limit_name)}", MeshLimitError,
        )


def _check_fits(need_bytes: int, have_bytes: int, what: str) -> None:
    if need_bytes > have_bytes:
        raise _FileProblem(
            f"the header declares {what}, which needs at least {need_bytes:,} bytes, "
            f"but only {have_bytes:,} bytes follow: the file is truncated or corrupt"
        )


class _TextLines:
    """Non-blank lines of a text file with ``#`` comments removed.

    A file without blank lines (after removing comments) is not split at all: line
    ``i`` is a byte range found from the newline offsets, and a block of consecutive
    lines is a single slice, which is what the vectorised parsers need.  Line
    numbers (1-based, of the original file) are only needed for error messages and
    are computed on demand.
    """

    def __init__(self, data: bytes) -> None:
        if b"\r" in data and b"\n" not in data:  # classic Mac line ends
            data = data.replace(b"\r", b"\n")
        if b"#" in data:
            data = _COMMENT.sub(b"", data)
        self._data = data
        newlines = np.flatnonzero(np.frombuffer(data, dtype=np.uint8) == ord("\n"))
        self._starts = np.r_[0, newlines + 1]
        self._ends = np.r_[newlines, len(data)]
        first_line = data[: self._ends[0]]
        self._clean = _BLANK_LINE.search(data) is None and first_line.strip() != b""
        if self._clean and not data[self._starts[-1]:].strip():
            self._starts, self._ends = self._starts[:-1], self._ends[:-1]
        self._lines: list[bytes] | None = None
        self._numbers: list[int] | None = None
        self.count = len(self._starts) if self._clean else len(self.lines)

    @property
    def lines(self) -> list[bytes]:
        if self._lines is None:
            if self._clean:
                self._lines = self._data.split(b"\n")[: len(self._starts)]
            else:
                raw = self._data.split(b"\n")
                self._lines = [line for line in raw if line and not line.isspace()]
        return self._lines

    def line(self, index: int) -> bytes:
        if self._clean:
            return self._data[self._starts[index]:self._ends[index]]
        return self.lines[index]

    def block(self, first: int, count: int) -> bytes:
        """Lines ``first .. first+count-1`` joined by newlines."""
        if count <= 0:
            return b""
        if self._clean:
            return self._data[self._starts[first]:self._ends[first + count - 1]]
        return b"\n".join(self.lines[first:first + count])

    def line_number(self, index: int) -> int:
        if self._clean:
            return index + 1
        if self._numbers is None:
            raw = self._data.split(b"\n")
            self._numbers = [i + 1 for i, ln in enumerate(raw) if ln and not ln.isspace()]
        if index < len(self._numbers):
            return self._numbers[index]
        return self._numbers[-1] if self._numbers else 1


def _loadtxt(block: bytes, dtype: type, usecols: tuple[int, ...] | None = None) -> np.ndarray:
    """``np.loadtxt`` on whitespace-separated rows (C parser, correctly rounded doubles)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
        return np.loadtxt(
            _stdio.BytesIO(block), dtype=dtype, comments=None, usecols=usecols, ndmin=2
        )


def _float_rows(block: bytes, n_rows: int, skip: int, locate: Callable[[int], str]) -> np.ndarray:
    """(n, 3) float64 from text rows (newline-separated, none blank) whose columns
    ``skip..skip+2`` are x, y, z.

    Extra columns (w, normals, colours) are ignored.  ``np.loadtxt`` parses with
    correctly rounded double precision; any problem falls back to a per-row pass that
    names the offending row.
    """
    if n_rows == 0:
        return np.zeros((0, 3))
    try:
        coords = _loadtxt(block, np.float64, usecols=(skip, skip + 1, skip + 2))
        if coords.shape == (n_rows, 3):
            return coords
    except ValueError:
        pass
    coords = np.empty((n_rows, 3))
    for k, row in enumerate(block.split(b"\n")):
        tokens = row.split()[skip:]
        if len(tokens) < 3:
            raise _FileProblem(f"{locate(k)} has {len(tokens)} coordinates, expected 3")
        for axis in range(3):
            try:
                coords[k, axis] = float(tokens[axis])
            except ValueError:
                raise _FileProblem(f"{locate(k)}: {_show(tokens[axis])} is not a number") from None
    return coords


_INT64_MAX = int(np.iinfo(np.int64).max)


def _int_token(token: bytes, what: Callable[[], str]) -> int:
    try:
        value = int(token)
    except ValueError:
        raise _FileProblem(f"{what()}: {_show(token)} is not an integer") from None
    if abs(value) >= _INT64_MAX:
        raise _FileProblem(f"{what()}: {_show(token)} is out of range")
    return value


def _faces_from_polygons(
    flat: np.ndarray,
    sizes: np.ndarray,
    n_vertices: int,
    locate: Callable[[int], str],
    limits: Limits,
    shown: np.ndarray | None = None,
) -> tuple[np.ndarray, list[str]]:
    """Check polygons and fan-triangulate them.

    ``flat`` holds the 0-based corner indices of all polygons one after another,
    ``sizes`` the corner count of each.  ``shown`` are the same indices as the file
    writes them (1-based/relative in OBJ), for messages.
    """
    flat = np.asarray(flat, dtype=np.int64).reshape(-1)
    sizes = np.asarray(sizes, dtype=np.int64).reshape(-1)
    if sizes.size == 0:
        return np.zeros((0, 3), dtype=np.int64), []
    small = np.flatnonzero(sizes < 3)
    if small.size:
        k = int(small[0])
        raise _FileProblem(f"{locate(k)} has {sizes[k]} vertices; a face needs at least 3")
    ends = np.cumsum(sizes)
    bad = np.flatnonzero((flat < 0) | (flat >= n_vertices))
    if bad.size:
        k = int(np.searchsorted(ends, bad[0], side="right"))
        value = (shown if shown is not None else flat)[bad[0]]
        raise _FileProblem(
            f"{locate(k)} refers to vertex {value}, but the file has {n_vertices} vertices",
            InvalidMeshError,
        )
    if np.all(sizes == 3):
        return flat.reshape(-1, 3), []
    # Fan: polygon (p0, p1, ..., pk-1) -> (p0, pj, pj+1) for j = 1..k-2.
    n_triangles = sizes - 2
    total = int(n_triangles.sum())
    if total > limits.max_faces:
        raise _FileProblem(
            f"triangulating the polygons gives {total:,} triangles, above "
            f"max_faces={limits.max_faces:,}", MeshLimitError,
        )
    starts = ends - sizes
    owner = np.repeat(np.arange(sizes.size), n_triangles)
    j = np.arange(total) - np.repeat(np.cumsum(n_triangles) - n_triangles, n_triangles)
    base = starts[owner]
    triangles = np.stack([flat[base], flat[base + j + 1], flat[base + j + 2]], axis=1)
    n_quads = int(np.count_nonzero(sizes == 4))
    larger = sizes[sizes > 4]
    parts = []
    if n_quads:
        parts.append(f"{n_quads} quads")
    if larger.size:
        low, high = int(larger.min()), int(larger.max())
        span = f"{low}" if low == high else f"{low} to {high}"
        parts.append(f"{larger.size} polygons with {span} corners")
    note = f"triangulated {' and '.join(parts)} by fans ({total} triangles in all)"
    return triangles, [note]


def _int_tokens(block: bytes) -> np.ndarray | None:
    """All whitespace-separated integers of ``block``, or None if one is not an integer."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)  # old numpy: junk only warns
            values = np.fromstring(block, dtype=np.int64, sep=" ")
    except (ValueError, DeprecationWarning):
        return None
    # np.fromstring saturates out-of-range integers (even -1e20 to +2**63-1): let the
    # token-by-token pass report them.
    if values.size and (values.max() == _INT64_MAX or values.min() == -_INT64_MAX - 1):
        return None
    return values


def _tokens_per_row(block: bytes, n_rows: int, n_tokens: int) -> np.ndarray | None:
    """How many whitespace-separated tokens each newline-separated row holds."""
    codes = np.frombuffer(block, dtype=np.uint8)
    space = _WHITESPACE[codes]
    starts_token = ~space
    starts_token[1:] &= space[:-1]
    row_of_byte = np.cumsum(codes == ord("\n"))
    if row_of_byte.size == 0 or row_of_byte[-1] + 1 != n_rows:
        return None
    per_row = np.bincount(row_of_byte[starts_token], minlength=n_rows)
    return per_row if per_row.sum() == n_tokens else None


def _gather(values: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Concatenate ``values[s:s+n]`` for every (s, n) without a Python loop."""
    total = int(lengths.sum())
    rank = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    return values[np.repeat(starts, lengths) + rank]
