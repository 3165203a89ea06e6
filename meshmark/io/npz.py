"""NumPy ``.npz`` archives with ``vertices`` and ``faces`` arrays, read with bomb limits."""

from __future__ import annotations

import zipfile
import zlib
from typing import BinaryIO

import numpy as np

from ..errors import InvalidMeshError
from ..limits import Limits
from .parse import _brief, _check_count, _check_expansion, _faces_from_polygons, _FileProblem, _one_line
from .ply import _integral


def _parse_npz(fh: BinaryIO, size: int, limits: Limits) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``vertices`` and ``faces`` of an ``np.savez`` archive, read member by member.

    ``np.load`` would allocate an array as large as its header claims before reading
    it; here every header is checked first (shape, dtype, limits, the member's
    declared size and its compression ratio), then exactly that many bytes are read.
    """
    if fh.read(6) == b"\x93NUMPY":
        raise _FileProblem("holds a single .npy array, not an .npz archive with vertices and faces")
    fh.seek(0)
    try:
        archive = zipfile.ZipFile(fh)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError,
            NotImplementedError) as exc:
        raise _FileProblem(f"not a valid .npz archive ({_one_line(str(exc))})") from None
    with archive:
        members = {info.filename: info for info in archive.infolist()}
        names = [n[:-4] if n.endswith(".npy") else n for n in members]
        missing = [key for key in ("vertices", "faces") if f"{key}.npy" not in members]
        if missing:
            shown = ", ".join(names[:10]) + (", ..." if len(names) > 10 else "")
            raise _FileProblem(
                f"the .npz archive lacks {' and '.join(missing)} (it has: {shown or 'nothing'})"
            )
        vertices = _npz_member(archive, members["vertices.npy"], "vertices",
                               limits.max_vertices, "max_vertices", size, limits)
        faces = _npz_member(archive, members["faces.npy"], "faces",
                            limits.max_faces, "max_faces", size, limits)
    notes: list[str] = []
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise _FileProblem(f"the .npz vertices have shape {vertices.shape}, expected (n, 3)",
                           InvalidMeshError)
    if vertices.dtype != np.float64:
        notes.append(f"vertices stored as {vertices.dtype} in the archive, read as float64")
    if faces.size == 0:
        return vertices, np.zeros((0, 3), dtype=np.int64), notes
    if faces.ndim != 2:
        raise _FileProblem(f"the .npz faces have shape {faces.shape}, expected (m, k)",
                           InvalidMeshError)
    if faces.dtype.kind == "f":
        faces = _integral(faces, "the .npz faces")
    elif faces.dtype == np.uint64 and faces.size and faces.max() > np.iinfo(np.int64).max:
        raise _FileProblem(  # int64 would wrap it around to a negative index
            f"the .npz faces refer to vertex {int(faces.max())}, but the file has "
            f"{vertices.shape[0]} vertices", InvalidMeshError,
        )
    sizes = np.full(faces.shape[0], faces.shape[1], dtype=np.int64)
    triangles, more = _faces_from_polygons(
        faces.astype(np.int64).ravel(), sizes, vertices.shape[0], lambda k: f"face {k}", limits
    )
    return vertices, triangles, notes + more


def _npz_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, limit: int,
                limit_name: str, size: int, limits: Limits) -> np.ndarray:
    """One ``.npy`` member, its header checked before anything sized by it is allocated."""
    _check_expansion(info.file_size, max(info.compress_size, 1), limits,
                     f"the .npz member {key!r} declares it decompresses to")
    if info.compress_size > size:
        raise _FileProblem(f"the .npz member {key!r} claims more bytes than the file has: corrupt")
    try:
        with archive.open(info) as member:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
            else:
                raise _FileProblem(f"the .npz member {key!r} has unknown .npy version {version}")
            if dtype.hasobject or dtype.kind not in "biuf" or dtype.subdtype is not None:
                raise _FileProblem(f"the .npz array {key!r} has dtype {str(dtype)[:60]}, not numbers")
            if len(shape) > 2:
                raise _FileProblem(f"the .npz {key} have shape {_brief(shape, 60)}, expected 2 "
                                   "dimensions", InvalidMeshError)
            if shape:
                _check_count(int(shape[0]), limit, key, limit_name)
            n_items = int(np.prod(shape, dtype=object)) if shape else 1
            need = n_items * dtype.itemsize
            header_end = member.tell()
            if need > info.file_size - header_end:
                raise _FileProblem(
                    f"the .npz array {key!r} claims shape {shape} ({need:,} bytes) but its member "
                    f"holds {max(0, info.file_size - header_end):,}: truncated or corrupt"
                )
            raw = member.read(need)
    except _FileProblem:
        raise
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile, NotImplementedError,
            RuntimeError, zlib.error) as exc:  # RuntimeError: encrypted member
        raise _FileProblem(f"the .npz member {key!r} is corrupt ({_one_line(str(exc))[:200]})") from None
    if len(raw) != need:
        raise _FileProblem(f"the .npz array {key!r} is truncated ({len(raw):,} of {need:,} bytes)")
    values = np.frombuffer(raw, dtype=dtype, count=n_items)
    return values.reshape(shape, order="F" if fortran else "C")
