"""Writers: float64 kept bit for bit (binary PLY doubles, shortest round-trip decimals in OFF,
OBJ and ASCII PLY, ``.npz``), lossy formats refused unless allowed; every file written to a
temporary name and renamed."""

from __future__ import annotations

import gzip
import os
import secrets
import struct
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import InvalidMeshError, MeshFormatError, file_path
from ..mesh import Mesh
from .gltf import _write_gltf, _write_gltf_source
from .obj import _write_obj_source
from .off import _write_off_source
from .parse import _format_of
from .ply_source import _write_ply_source
from .source import NORMAL_MODES
from .stl import _STL_RECORD

#: Extensions :func:`save` writes (case-insensitive).
SUPPORTED_WRITE: tuple[str, ...] = (
    ".ply", ".off", ".obj", ".npz", ".stl", ".glb", ".gltf", ".ply.gz", ".off.gz", ".obj.gz",
)


def save(
    mesh: Mesh,
    path: str | os.PathLike,
    *,
    binary: bool | None = None,
    allow_lossy: bool = False,
    float32: bool = False,
    normals: str = "recompute",
    details: dict | None = None,
) -> list[str]:
    """Write a mesh; lossless (bit-exact float64) unless explicitly allowed otherwise.

    Formats by extension (:data:`SUPPORTED_WRITE`): ``.ply`` (binary little-endian
    double x, y, z and ``uchar``/``int`` face lists; ASCII with shortest round-trip
    decimals when ``binary=False``), ``.off``/``.obj`` (shortest round-trip decimals),
    ``.npz`` (the arrays themselves), ``.stl`` (binary float32: lossy) and ``.gltf``/``.glb``
    (float32 positions: lossy).  A trailing ``.gz`` compresses the text formats.  The file is
    written to a temporary name in the same directory and moved into place, so a failure never
    leaves a half-written file.

    A mesh loaded from an OBJ, PLY, OFF or glTF/GLB file and written in the same format is
    written as that file with only the positions of the moved vertices changed (see
    :mod:`meshmark.io.source`): texture coordinates, materials, groups, colours, custom
    properties, comments and polygons pass through as read.  PLY positions stored as float
    are widened to double.  In another format only positions and triangles are written, and
    a warning lists what is dropped.

    Parameters
    ----------
    mesh : Mesh
    path : str or path-like
    binary : bool, optional
        PLY only: binary or ASCII; by default the encoding of the PLY file the mesh was read
        from, else binary.  Other formats have one encoding.
    allow_lossy : bool
        Permit float32 output (STL, glTF/GLB, ``float32=True``); a warning is returned.
    float32 : bool
        PLY only: store x, y, z as float32 (lossy; needs ``allow_lossy``).
    normals : {"recompute", "keep"}
        Normals of the source file at vertices whose surface moved: turned with it (default),
        or written as read.
    details : dict, optional
        Filled with what was written: ``kept`` (what passed through from the source file, in
        words), ``normals`` (``"turned"``, ``"kept"`` or ``"none"``), ``normals_turned`` and
        ``unreferenced`` (vertices of the source file that no face uses, written back as read).

    Returns
    -------
    list of str
        Warnings (empty for lossless output).

    Raises
    ------
    MeshFormatError
        Unknown extension, lossy output without ``allow_lossy``, the path is a
        directory, its parent directory does not exist, or writing failed.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from meshmark.mesh import Mesh
    >>> mesh = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    >>> folder = tempfile.mkdtemp()
    >>> save(mesh, os.path.join(folder, "tri.off"))
    []
    >>> messages = save(mesh, os.path.join(folder, "tri.stl"), allow_lossy=True)
    >>> "float32" in messages[0]
    True
    """
    path = file_path(path, "save", MeshFormatError)
    name = str(path)
    if not isinstance(mesh, Mesh):
        raise InvalidMeshError(f"{name}: save() needs a meshmark Mesh, got {type(mesh).__name__}")
    if normals not in NORMAL_MODES:
        raise MeshFormatError(f"{name}: normals must be 'recompute' or 'keep', got {normals!r}")
    fmt, gzipped = check_target(path, allow_lossy=allow_lossy, float32=float32)
    messages: list[str] = []
    vertices = mesh.vertices
    if fmt in _FLOAT32_FORMATS or float32:
        why = _FLOAT32_FORMATS.get(fmt, "float32 PLY")
        vertices = _as_float32(mesh.vertices, name)
        error = float(np.max(np.abs(vertices.astype(np.float64) - mesh.vertices)))
        scale = float(np.max(np.abs(mesh.vertices))) or 1.0
        messages.append(
            f"{name}: coordinates stored as float32 ({why}): they move by up to {error:.3g} "
            f"({error / scale:.3g} of the largest coordinate); an embedded watermark may not "
            "survive"
        )
        if fmt == ".stl":
            messages.append(
                f"{name}: STL keeps no shared vertices; load() merges corners with identical "
                "coordinates back"
            )

    source = mesh.source
    info: dict = {"kept": [], "normals": "none", "normals_turned": 0, "unreferenced": 0}
    if source is not None:
        same = source.format == fmt and source.same_faces(mesh.faces)
        if same and fmt == ".ply" and binary is not None and binary != source.layout.binary:
            same = False  # another encoding: written anew
        if same:
            content, turned = _write_source(source, mesh.vertices, mesh.faces, normals, float32)
            info = {"kept": list(source.kept), "normals": "none" if not source.normals else
                    "turned" if normals == "recompute" else "kept", "normals_turned": turned,
                    "unreferenced": int(source.positions.shape[0] - source.rows.shape[0])}
            if details is not None:
                details.update(info)
            try:
                _atomic_write(path, lambda fh: fh.write(content), gzipped)
            except OSError as exc:
                raise MeshFormatError(f"{name}: cannot write the file ({exc.strerror or exc})") from None
            return messages
        if source.kept:
            messages.append(
                f"{name}: the mesh was read from a {source.format} file; as {fmt} only positions and "
                f"triangles are written, not: {'; '.join(source.kept)}"
            )
    if details is not None:
        details.update(info)
    binary = True if binary is None else binary

    def write(fh: BinaryIO) -> None:
        if fmt == ".ply":
            _write_ply(fh, vertices, mesh.faces, binary)
        elif fmt == ".off":
            _write_off(fh, vertices, mesh.faces)
        elif fmt == ".obj":
            _write_obj(fh, vertices, mesh.faces)
        elif fmt == ".npz":
            _write_npz(fh, vertices, mesh.faces)
        elif fmt in (".glb", ".gltf"):
            fh.write(_write_gltf(vertices, mesh.faces, binary=fmt == ".glb"))
        else:
            _write_stl(fh, vertices, mesh.faces)

    try:
        _atomic_write(path, write, gzipped)
    except OSError as exc:
        raise MeshFormatError(f"{name}: cannot write the file ({exc.strerror or exc})") from None
    return messages


_FLOAT32_FORMATS = {".stl": "STL", ".glb": "GLB", ".gltf": "glTF"}


def _write_source(source, vertices: np.ndarray, faces: np.ndarray, normals: str,
                  float32: bool) -> tuple[bytes, int]:
    """The source file with the new positions: its bytes and the count of normals turned."""
    if source.format == ".obj":
        return _write_obj_source(source, vertices, faces, normals)
    if source.format == ".ply":
        return _write_ply_source(source, vertices, faces, normals, float32)
    if source.format == ".off":
        return _write_off_source(source, vertices, faces, normals)
    if source.format in (".gltf", ".glb"):
        return _write_gltf_source(source, vertices, faces, normals)
    raise MeshFormatError(f"cannot write {source.format} files back")  # pragma: no cover


def check_target(
    path: str | os.PathLike, *, allow_lossy: bool = False, float32: bool = False
) -> tuple[str, bool]:
    """Check, before any work, that :func:`save` can write ``path`` with these options: its format
    (and whether gzipped), or the one-line :class:`MeshFormatError` that :func:`save` would raise.

    Examples
    --------
    >>> import tempfile, os
    >>> check_target(os.path.join(tempfile.mkdtemp(), "m.ply.gz"))
    ('.ply', True)
    >>> try:
    ...     check_target(os.path.join(tempfile.mkdtemp(), "m.stl"))
    ... except MeshFormatError as exc:
    ...     print(str(exc).split("or allow it: ")[-1])
    allow_lossy=True (--allow-lossy on the command line)
    """
    path = file_path(path, "save", MeshFormatError)
    name = str(path)
    if path.is_dir():
        raise MeshFormatError(f"{name}: is a directory; give a file name to write the mesh to")
    fmt, gzipped = _format_of(path, SUPPORTED_WRITE, name, "write")
    parent = path.parent
    if not parent.is_dir():
        raise MeshFormatError(
            f"{name}: the directory {str(parent)!r} does not exist; create it first"
        )
    if float32 and fmt != ".ply":
        raise MeshFormatError(f"{name}: float32=True applies to PLY only")
    if (fmt in _FLOAT32_FORMATS or float32) and not allow_lossy:
        why = _FLOAT32_FORMATS.get(fmt, "float32 PLY")
        raise MeshFormatError(
            f"{name}: {why} stores float32 coordinates, rounding each by up to 6e-8 of it: the file "
            "would not be the marked mesh (the mark, moves of 1e-6 to 1e-4 of the radius, survives "
            "that); save as .ply (double), .off, .obj or .npz, or allow it: allow_lossy=True "
            "(--allow-lossy on the command line)"
        )
    return fmt, gzipped


def _as_float32(vertices: np.ndarray, name: str) -> np.ndarray:
    limit = float(np.finfo(np.float32).max)
    if np.any(np.abs(vertices) > limit):
        raise MeshFormatError(
            f"{name}: coordinates beyond the float32 range ({limit:.3g}) cannot be stored"
        )
    return vertices.astype(np.float32)


def _atomic_write(path: Path, write: Callable[[BinaryIO], None], gzipped: bool) -> None:
    """Write to a fresh temporary file beside ``path``, then ``os.replace`` it."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        temporary = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(temporary, flags, 0o666)  # the umask applies, as for open()
            break
        except FileExistsError:
            continue
    try:
        with os.fdopen(fd, "wb") as raw:
            if gzipped:
                with gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as packed:
                    write(packed)
            else:
                write(raw)
            raw.flush()
            os.fsync(raw.fileno())
        os.replace(temporary, path)
    except BaseException:
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
        raise


_TEXT_CHUNK = 65_536  # rows formatted per write: bounded memory, few calls


def _write_rows(fh: BinaryIO, table: np.ndarray, row_format: str) -> None:
    """Write ``row_format % row`` for every row, a chunk of rows per ``%`` call.

    With ``%r`` a float is written as its shortest round-trip decimal (``repr``),
    so reading it back gives the same double bit for bit.
    """
    for first in range(0, table.shape[0], _TEXT_CHUNK):
        chunk = table[first:first + _TEXT_CHUNK]
        text = (row_format * chunk.shape[0]) % tuple(chunk.ravel().tolist())
        fh.write(text.encode("ascii"))


def _write_ply(fh: BinaryIO, vertices: np.ndarray, faces: np.ndarray, binary: bool) -> None:
    coord_type = "float" if vertices.dtype == np.float32 else "double"
    index_type = "int" if vertices.shape[0] < 2**31 else "uint"
    header = (
        "ply\n"
        f"format {'binary_little_endian' if binary else 'ascii'} 1.0\n"
        "comment written by meshmark\n"
        f"element vertex {vertices.shape[0]}\n"
        f"property {coord_type} x\nproperty {coord_type} y\nproperty {coord_type} z\n"
        f"element face {faces.shape[0]}\n"
        f"property list uchar {index_type} vertex_indices\n"
        "end_header\n"
    )
    fh.write(header.encode("ascii"))
    if binary:
        stored = "<f4" if coord_type == "float" else "<f8"
        fh.write(np.ascontiguousarray(vertices, dtype=stored).tobytes())
        record = np.dtype([("n", "u1"), ("i", "<i4" if index_type == "int" else "<u4", (3,))])
        table = np.empty(faces.shape[0], dtype=record)
        table["n"] = 3
        table["i"] = faces
        fh.write(table.tobytes())
        return
    _write_rows(fh, vertices.astype(np.float64), "%r %r %r\n")
    _write_rows(fh, faces, "3 %d %d %d\n")


def _write_off(fh: BinaryIO, vertices: np.ndarray, faces: np.ndarray) -> None:
    fh.write(f"OFF\n{vertices.shape[0]} {faces.shape[0]} 0\n".encode("ascii"))
    _write_rows(fh, vertices.astype(np.float64), "%r %r %r\n")
    _write_rows(fh, faces, "3 %d %d %d\n")


def _write_obj(fh: BinaryIO, vertices: np.ndarray, faces: np.ndarray) -> None:
    fh.write(b"# written by meshmark\n")
    _write_rows(fh, vertices.astype(np.float64), "v %r %r %r\n")
    _write_rows(fh, faces + 1, "f %d %d %d\n")


def _write_npz(fh: BinaryIO, vertices: np.ndarray, faces: np.ndarray) -> None:
    np.savez(fh, vertices=vertices, faces=faces)


def _write_stl(fh: BinaryIO, vertices: np.ndarray, faces: np.ndarray) -> None:
    corners64 = vertices.astype(np.float64)[faces]
    normals = np.cross(corners64[:, 1] - corners64[:, 0], corners64[:, 2] - corners64[:, 0])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
    table = np.zeros(faces.shape[0], dtype=_STL_RECORD)
    table["normal"] = normals
    table["corners"] = vertices.astype(np.float32)[faces]
    fh.write(b"binary STL written by meshmark (float32 coordinates)".ljust(80, b" "))
    fh.write(struct.pack("<I", faces.shape[0]))
    fh.write(table.tobytes())
