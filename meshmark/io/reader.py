"""The guarded reader: :func:`load` opens only regular files, reads no more than the limits and
the format allow (``.gz`` payloads bounded while they are decompressed), screens text for NUL
bytes and over-long lines, and hands the bytes to the parser of the format."""

from __future__ import annotations

import gzip
import os
import stat
import zlib
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import ConfigError, InvalidMeshError, MeshFormatError, MeshmarkError, file_path
from ..limits import Limits, MeshLimitError, raise_advice
from ..mesh import Mesh
from .gltf import _parse_gltf
from .npz import _parse_npz
from .obj import _obj_layout, _parse_obj
from .off import _off_layout, _parse_off
from .parse import _check_count, _check_expansion, _FileProblem, _format_of, _one_line
from .ply import _PLY_HEADER_SEARCH, _parse_ply, _parse_ply_header
from .ply_source import _ply_layout
from .source import SourceFile
from .stl import _parse_stl

#: Extensions :func:`load` understands (case-insensitive).
SUPPORTED_READ: tuple[str, ...] = (
    ".off", ".obj", ".ply", ".stl", ".npz", ".gltf", ".glb", ".off.gz", ".obj.gz", ".ply.gz", ".stl.gz",
)


def load(
    path: str | os.PathLike,
    *,
    unreferenced: str = "drop",
    max_vertices: int | None = None,
    max_faces: int | None = None,
    max_bytes: int | None = None,
    max_line_bytes: int | None = None,
    limits: Limits | None = None,
    keep_source: bool = True,
) -> Mesh:
    """Read a triangle mesh from an OFF, OBJ, PLY, STL, NPZ, glTF or GLB file.

    The format comes from the extension (case-insensitive, see :data:`SUPPORTED_READ`;
    a trailing ``.gz`` is decompressed).  Vertex positions are kept exactly (float64,
    file order); polygons are fan-triangulated, PLY triangle strips are decoded and
    everything done is recorded in ``mesh.notes``.

    The file is treated as hostile: only regular files are opened (a FIFO, device or
    directory is refused without blocking), every count in a header is checked
    against the limits and against the bytes that follow *before* anything is
    allocated, text formats are screened chunk by chunk for NUL bytes and absurdly
    long lines before they are held in memory, binary PLY/STL are read no further
    than their header allows, and ``.gz``/``.npz`` payloads are bounded by
    ``max_bytes`` and ``limits.max_gzip_ratio`` while they are decompressed.

    Parameters
    ----------
    path : str or path-like
        The mesh file.
    unreferenced : {"drop", "keep"}
        ``"drop"`` removes vertices that no face uses (the others keep their order
        and faces are renumbered); ``"keep"`` leaves them.  A file without any
        face (a point cloud) keeps all its vertices either way.
    max_vertices, max_faces : int, optional
        Refuse files declaring or holding more vertices / faces (triangles after
        fan triangulation).
    max_bytes : int, optional
        Refuse files (or decompressed ``.gz`` payloads) larger than this.
    max_line_bytes : int, optional
        Refuse text files with a longer line.
    limits : meshmark.limits.Limits, optional
        All limits at once; by default :meth:`Limits.from_env` (the defaults unless
        ``MESHMARK_MAX_VERTICES`` etc. are set).  The keyword arguments above
        override single fields.
    keep_source : bool
        Keep what an OBJ, PLY, OFF or glTF/GLB file holds besides positions and triangles in
        ``mesh.source`` (:class:`~meshmark.io.source.SourceFile`), so that :func:`save` in the
        same format writes the same file with only the positions changed.  ``False`` saves the
        memory of the file's bytes.

    Returns
    -------
    Mesh
        With ``name=str(path)``.

    Raises
    ------
    MeshFormatError
        Missing, unreadable or non-regular file, unknown extension, syntax errors,
        truncation.  A limit exceeded raises its subclass
        :class:`~meshmark.limits.MeshLimitError` (also a
        :class:`~meshmark.limits.LimitExceededError`).  The message is one line
        starting with the path.
    InvalidMeshError
        NaN/inf coordinates or face indices out of range.
    ConfigError
        ``unreferenced`` is neither ``"drop"`` nor ``"keep"``.

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = load(data.path("bunny-small"))
    >>> mesh.n_vertices, mesh.n_faces
    (3485, 6966)
    >>> from meshmark.limits import LimitExceededError
    >>> try:
    ...     load(data.path("bunny-small"), max_vertices=100)
    ... except LimitExceededError as exc:
    ...     print(str(exc).split(": ", 1)[1].split(";")[0])
    the header declares 3,485 vertices, above max_vertices=100
    """
    if unreferenced not in ("drop", "keep"):
        raise ConfigError(f"unreferenced must be 'drop' or 'keep', got {unreferenced!r}")
    path = file_path(path, "load", MeshFormatError)
    name = str(path)
    base = limits if limits is not None else Limits.from_env()
    limits = replace(base, **{
        field: int(value) for field, value in (
            ("max_vertices", max_vertices), ("max_faces", max_faces),
            ("max_bytes", max_bytes), ("max_line_bytes", max_line_bytes),
        ) if value is not None
    })
    fh, size = _open_input(path, name, limits)
    # Casts of hostile values (float32 signalling NaNs, huge floats) would only warn:
    # every parser checks finiteness and ranges itself.
    with fh, np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        fmt, gzipped = _format_of(path, SUPPORTED_READ, name, "read")
        original = None
        try:
            if fmt == ".npz":
                vertices, faces, notes = _parse_npz(fh, size, limits)
            else:
                source = _Source(fh, size, gzipped, limits)
                data, notes = _READERS[fmt](source)
                if not data:
                    raise _FileProblem("the file is empty (after decompression)")
                spans: dict = {}
                if fmt == ".ply":
                    vertices, faces, more = _parse_ply(data, limits, source.header, spans)
                elif fmt in (".gltf", ".glb"):
                    vertices, faces, more = _parse_gltf(data, limits, fmt == ".glb",
                                                        _sibling_reader(path, limits), spans)
                else:
                    vertices, faces, more = _PARSERS[fmt](data, limits)
                notes = more + notes
                if keep_source and fmt in _LAYOUTS:
                    original = _source_parts(fmt, data, vertices, faces, source.header, spans, notes)
                del data, source
            return _finish(vertices, faces, notes, name, unreferenced, original)
        except _FileProblem as problem:
            raise problem.kind(f"{name}: {_one_line(str(problem))[:_MESSAGE_LIMIT]}") from None
        except MeshmarkError:
            raise
        except Exception as exc:  # the contract: no raw IndexError/struct.error/... escapes
            raise MeshFormatError(
                f"{name}: cannot read this {fmt} file ({type(exc).__name__}: "
                f"{_one_line(str(exc))[:200]})"
            ) from exc


def _open_input(path: Path, name: str, limits: Limits) -> tuple[BinaryIO, int]:
    """Open a regular file for reading, refusing anything else without blocking.

    ``O_NONBLOCK`` makes opening a FIFO return at once (instead of waiting for a
    writer); the type and size then come from ``fstat`` of the very file opened, so
    swapping the path for a FIFO or a device after a check cannot make us block.
    """
    flags = (os.O_RDONLY | getattr(os, "O_BINARY", 0) | getattr(os, "O_NONBLOCK", 0)
             | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise MeshFormatError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise MeshFormatError(f"{name}: is a directory, not a mesh file") from None
    except OSError as exc:
        raise MeshFormatError(f"{name}: cannot open the file ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise MeshFormatError(f"{name}: is a directory, not a mesh file")
        if not stat.S_ISREG(info.st_mode):
            kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(info.st_mode)
                    else "a socket" if stat.S_ISSOCK(info.st_mode)
                    else "a device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode)
                    else "not a regular file")
            raise MeshFormatError(
                f"{name}: is {kind}, not a regular file; copy the mesh to a file first"
            )
        if info.st_size == 0:
            raise MeshFormatError(f"{name}: the file is empty (0 bytes)")
        if info.st_size > limits.max_bytes:
            raise MeshLimitError(
                f"{name}: the file has {info.st_size:,} bytes, above max_bytes={limits.max_bytes:,}; "
                f"if it really is a mesh, {raise_advice('max_bytes')}"
            )
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb"), int(info.st_size)
    except BaseException:
        os.close(fd)
        raise


_CHUNK = 8 * 2**20  # bytes read (or decompressed) at a time


_MESSAGE_LIMIT = 400  # characters of a message after the path (text from the file is cut short)


class _Source:
    """The bytes of an opened mesh file (decompressed for ``.gz``), read in bounded steps.

    ``prefix(n)`` reads no more than needed to look at a header; ``rest(screen)``
    returns everything, after showing every chunk to ``screen`` (which may refuse the
    file before it is all in memory).  Every step checks the limits.
    """

    def __init__(self, fh: BinaryIO, size: int, gzipped: bool, limits: Limits) -> None:
        self._fh = fh
        self.size = size  # on disk
        self.gzipped = gzipped
        self.limits = limits
        self._stream: BinaryIO = gzip.GzipFile(fileobj=fh, mode="rb") if gzipped else fh
        self._chunks: list[bytes] = []
        self._have = 0
        self._eof = False
        self.header: tuple | None = None  # what a reader parsed already (PLY header)

    def _read(self, n: int) -> bytes:
        try:
            chunk = self._stream.read(n)
        except (gzip.BadGzipFile, EOFError, zlib.error) as exc:
            raise _FileProblem(f"not a valid gzip file ({_one_line(str(exc))})") from None
        except OSError as exc:
            raise _FileProblem(f"cannot read the file ({exc.strerror or exc})") from None
        if not chunk:
            self._eof = True
            return chunk
        self._have += len(chunk)
        if self.gzipped:
            _check_expansion(self._have, self.size, self.limits, "decompresses to")
        elif self._have > self.limits.max_bytes:  # it grew while we read it
            _check_expansion(self._have, self.size, self.limits, "the file has")
        return chunk

    def prefix(self, n: int) -> bytes:
        """The first ``n`` bytes (fewer at the end of the data), reading only those."""
        if not self.gzipped:
            n = min(n, self.size + 1)  # +1: see a file that grew; never a buffer sized by n
        while self._have < n and not self._eof:
            chunk = self._read(min(_CHUNK, n - self._have))
            if chunk:
                self._chunks.append(chunk)
        if len(self._chunks) > 1:
            self._chunks = [b"".join(self._chunks)]
        return self._chunks[0][:n] if self._chunks else b""

    def trailing(self, used: int) -> int:
        """How many bytes follow the first ``used`` (for a note); bounded work."""
        if not self.gzipped:
            return max(0, self.size - used)
        while not self._eof:  # drain without keeping it, still within the limits
            self._read(_CHUNK)
        return max(0, self._have - used)

    def rest(self, screen: Callable[[bytes, int], None] | None = None) -> bytes:
        """All the data; ``screen(chunk, offset)`` sees every chunk before it is kept."""
        if not self.gzipped:
            if screen is not None:  # a first pass in bounded memory
                self._fh.seek(0)
                offset = 0
                while chunk := self._fh.read(min(_CHUNK, self.size + 1 - offset)):
                    screen(chunk, offset)
                    offset += len(chunk)
            self._fh.seek(0)
            data = self._fh.read(self.size + 1)  # sized by fstat, not by a header
            if len(data) != self.size:
                raise _FileProblem("the file changed size while it was being read; try again")
            return data
        offset = 0
        for chunk in self._chunks:
            if screen is not None:
                screen(chunk, offset)
            offset += len(chunk)
        while not self._eof:
            chunk = self._read(_CHUNK)
            if chunk:
                if screen is not None:
                    screen(chunk, offset)
                self._chunks.append(chunk)
                offset += len(chunk)
        data = b"".join(self._chunks)
        self._chunks = [data]
        return data


class _TextScreen:
    """Refuses a text file at the first NUL byte or the first over-long line."""

    def __init__(self, what: str, max_line_bytes: int) -> None:
        self.what = what
        self.max_line_bytes = max_line_bytes
        self._run = 0  # length of the line still open at the end of the last chunk

    def __call__(self, chunk: bytes, offset: int) -> None:
        nul = chunk.find(b"\0")
        if nul >= 0:
            raise _FileProblem(
                f"contains binary data (NUL bytes, first at byte {offset + nul:,}): "
                f"not a text {self.what} file"
            )
        codes = np.frombuffer(chunk, dtype=np.uint8)
        breaks = np.flatnonzero((codes == ord("\n")) | (codes == ord("\r")))
        if breaks.size:
            longest = max(self._run + int(breaks[0]),
                          int(np.diff(breaks).max()) - 1 if breaks.size > 1 else 0)
            self._run = len(chunk) - int(breaks[-1]) - 1
        else:
            longest = self._run = self._run + len(chunk)
        if max(longest, self._run) > self.max_line_bytes:
            raise _FileProblem(
                f"has a line longer than max_line_bytes={self.max_line_bytes:,} bytes (within "
                f"the first {offset + len(chunk):,} bytes): not a {self.what} file, or pass a "
                "larger max_line_bytes", MeshLimitError,
            )


def _read_text(what: str) -> Callable[[_Source], tuple[bytes, list[str]]]:
    def read(source: _Source) -> tuple[bytes, list[str]]:
        return source.rest(_TextScreen(what, source.limits.max_line_bytes)), []

    return read


def _read_ply(source: _Source) -> tuple[bytes, list[str]]:
    """ASCII: screened text.  Binary: no further than the header's largest possible body."""
    head = source.prefix(_PLY_HEADER_SEARCH)
    source.header = _parse_ply_header(head)  # kept for _parse_ply: parse a header once
    byte_order, elements, body_start = source.header
    if byte_order is None:
        return source.rest(_TextScreen("ASCII PLY", source.limits.max_line_bytes)), []
    largest = body_start
    for el in elements:
        record = 0
        for prop in el.properties:
            item = np.dtype(prop.dtype).itemsize
            if prop.is_list:
                counter = np.dtype(prop.count_dtype)
                record += counter.itemsize + int(np.iinfo(counter).max) * item
            else:
                record += item
        largest += el.count * record
    available = source.limits.max_bytes if source.gzipped else source.size
    if largest >= available:
        return source.rest(), []
    data = source.prefix(largest)
    left = source.trailing(len(data))
    notes = [f"ignored {left:,} bytes after the largest body the PLY header allows"] if left else []
    return data, notes


def _read_stl(source: _Source) -> tuple[bytes, list[str]]:
    """Binary STL: exactly ``84 + 50 n`` bytes; ASCII STL (``solid``...): screened text."""
    head = source.prefix(84)
    if len(head) < 84:
        return source.rest(), []
    n_binary = int.from_bytes(head[80:84], "little")
    expected = 84 + 50 * n_binary
    if head[:5].lower() == b"solid":  # ASCII, unless the size says exactly binary
        if source.gzipped:
            exact = expected <= source.limits.max_bytes and len(source.prefix(expected + 1)) == expected
        else:
            exact = source.size == expected
        if exact:
            return source.prefix(expected), []
        return source.rest(_TextScreen("ASCII STL", source.limits.max_line_bytes)), []
    # A plain file's size is known: a short one is not this STL, whatever its header's count.
    if not source.gzipped and expected > source.size:
        raise _FileProblem(
            f"binary STL header says {n_binary:,} triangles ({expected:,} bytes) but the file has "
            f"{source.size:,} bytes: truncated or not an STL file"
        )
    _check_count(n_binary, source.limits.max_faces, "triangles", "max_faces",
                 "the binary STL header declares")
    data = source.prefix(expected)
    if len(data) < expected:
        have = len(data) if source.gzipped else source.size
        raise _FileProblem(
            f"binary STL header says {n_binary:,} triangles ({expected:,} bytes) but the file has "
            f"{have:,} bytes: truncated or not an STL file"
        )
    left = source.trailing(len(data))
    notes = [f"ignored {left:,} bytes after the last STL triangle"] if left else []
    return data, notes


def _read_all(source: _Source) -> tuple[bytes, list[str]]:
    """glTF/GLB: no line screen (a data URI is one long line); the size is bounded by max_bytes."""
    return source.rest(), []


def _sibling_reader(path: Path, limits: Limits) -> Callable[[str], bytes]:
    """Reads a glTF buffer file named by a URI: only a file beside the glTF file, as guarded as
    the glTF file itself, all of them within ``max_bytes``."""
    left = [limits.max_bytes]

    def read(uri: str) -> bytes:
        if not uri or any(c in uri for c in "/\\:") or uri.startswith("."):
            raise _FileProblem(f"buffer file {uri[:60]!r}: only a file beside the glTF file is read "
                               "(no directory, no URL)")
        sibling = path.parent / uri
        try:
            fh, size = _open_input(sibling, str(sibling), limits)
        except MeshmarkError as exc:
            why = str(exc).split(": ", 1)[-1]
            raise _FileProblem(f"buffer file {uri[:60]!r}: {why}", type(exc)) from None
        with fh:
            if size > left[0]:
                raise _FileProblem(f"the glTF buffers have more than max_bytes={limits.max_bytes:,} bytes",
                                   MeshLimitError)
            left[0] -= size
            return fh.read(size)

    return read


_READERS: dict[str, Callable[[_Source], tuple[bytes, list[str]]]] = {
    ".off": _read_text("OFF"), ".obj": _read_text("OBJ"), ".ply": _read_ply, ".stl": _read_stl,
    ".gltf": _read_all, ".glb": _read_all,
}


def _source_parts(fmt: str, data: bytes, vertices: np.ndarray, faces: np.ndarray, header, spans: dict,
                  notes: list[str]) -> tuple | None:
    """(format, data, layout, kept, normals) for the mesh's :class:`SourceFile`, or None (with a
    note) when the file's other content cannot be mapped: the mesh is then written as plain
    positions and triangles."""
    try:
        layout, kept, more = _LAYOUTS[fmt](data, vertices, faces, header, spans)
    except MeshmarkError:
        raise  # a missing package
    except Exception as problem:  # noqa: BLE001 - the mesh was read: never refuse it for this
        notes.append(f"written back as positions and triangles only ({_one_line(str(problem))[:200]})")
        return None
    notes += more
    return fmt, data, layout, kept


def _finish(vertices: np.ndarray, faces: np.ndarray, notes: list[str], name: str,
            unreferenced: str, original: tuple | None = None) -> Mesh:
    """Drop (or count) unreferenced vertices, check coordinates, build the Mesh."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    positions = vertices  # the file's, all of them
    n_vertices = vertices.shape[0]
    if n_vertices == 0:
        raise _FileProblem("the file has no vertices: not a mesh")
    used = np.zeros(n_vertices, dtype=bool)
    used[faces.ravel()] = True
    n_unused = int(n_vertices - np.count_nonzero(used))
    keep = np.ones(n_vertices, dtype=bool)
    if faces.shape[0] == 0:
        notes.append(f"the file has no faces (a point cloud): kept all {n_vertices} vertices")
    elif n_unused and unreferenced == "drop":
        keep = used
    # Check finiteness in file numbering, on the vertices that stay.
    bad = np.flatnonzero(keep & ~np.isfinite(vertices).all(axis=1))
    if bad.size:
        raise _FileProblem(
            f"{bad.size} vertices have NaN or infinite coordinates (first: vertex {bad[0]} "
            "of the file, counting from 0); repair the file before watermarking",
            InvalidMeshError,
        )
    if faces.shape[0] and n_unused:
        if unreferenced == "drop":
            new_index = np.cumsum(used) - 1
            faces = new_index[faces]
            vertices = vertices[used]
            notes.append(f"dropped {n_unused} unreferenced vertices (the others keep their order)")
        else:
            notes.append(f"kept {n_unused} unreferenced vertices")
    source = None
    if original is not None:
        fmt, data, layout, kept = original
        positions = positions.copy()  # a caller may change mesh.vertices in place: what was read stays
        positions.flags.writeable = False
        source = SourceFile(fmt, data, np.flatnonzero(keep), positions, layout, kept,
                            getattr(layout, "n_normals", 0), faces.copy())
    return Mesh(vertices, faces, name=name, notes=tuple(notes), source=source)


_PARSERS: dict[str, Callable[[bytes, Limits], tuple[np.ndarray, np.ndarray, list[str]]]] = {
    ".off": _parse_off, ".obj": _parse_obj, ".ply": _parse_ply, ".stl": _parse_stl,
}


def _obj_parts(data, vertices, faces, header, spans):
    return _obj_layout(data, vertices, faces.shape[0])


def _gltf_parts(data, vertices, faces, header, spans):
    return spans["layout"]  # the parser found it


_LAYOUTS: dict[str, Callable] = {".obj": _obj_parts, ".ply": _ply_layout, ".off": _off_layout,
                                 ".gltf": _gltf_parts, ".glb": _gltf_parts}
