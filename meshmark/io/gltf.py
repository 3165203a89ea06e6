"""glTF 2.0 files, JSON (``.gltf``) and binary (``.glb``), through pygltflib (``meshmark[gltf]``).

The mesh is every triangle primitive (modes 4, 5 and 6) of every mesh in the file, in the meshes'
own coordinates: each POSITION accessor is a block of vertices, once however many primitives
share it.  Positions are float32 in glTF: they are read exactly, and writing them is lossy (the
same rule as STL: refused unless ``allow_lossy``).  Written back, the file keeps everything but
its positions (and normals, turned with the surface) byte for byte in its buffers: materials,
texture coordinates, textures, colours, skins, animations, nodes; the JSON is written again by
pygltflib.  Buffers are read from the GLB's binary chunk, from data URIs, or from files beside
the glTF file (a name without a directory; written back as data URIs).
"""

from __future__ import annotations

import base64
import json
import struct
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import unquote

import numpy as np

from ..errors import require
from ..limits import Limits
from .parse import _check_count, _FileProblem
from .source import turned_vertex_normals

_COMPONENTS = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC = b"glTF"
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942
_DATA_URI = "data:application/octet-stream;base64,"
_TRIANGLE_MODES = (4, 5, 6)


@dataclass(frozen=True)
class _Block:
    accessor: int
    row: int  # first file vertex of the block
    count: int
    buffer: int
    offset: int  # in the buffer
    stride: int


@dataclass(frozen=True, eq=False)
class _GltfLayout:
    binary: bool
    buffers: tuple[bytes, ...]
    buffer_from: tuple[str, ...]  # "glb", "data" or "file" for each buffer
    positions: tuple[_Block, ...]
    normals: tuple[_Block, ...]  # NORMAL accessors, rows as the positions they go with
    normal_values: np.ndarray  # (file vertices, 3): zero where no normal

    @property
    def n_normals(self) -> int:
        return sum(block.count for block in self.normals)


def _pygltflib():
    return require("pygltflib", "reading and writing glTF/GLB")


def _document(data: bytes, binary: bool, read_sibling: Callable[[str], bytes] | None):
    """(pygltflib GLTF2, buffers as bytes, where each buffer came from)."""
    pygltflib = _pygltflib()
    blob = None
    if binary:
        if len(data) < 20 or data[:4] != _GLB_MAGIC:
            raise _FileProblem("not a GLB file (it does not start with 'glTF')")
        version, length = struct.unpack_from("<II", data, 4)
        if version != 2:
            raise _FileProblem(f"GLB version {version}: only glTF 2.0 is supported")
        chunks, at = [], 12
        while at + 8 <= min(length, len(data)):
            size, kind = struct.unpack_from("<II", data, at)
            if at + 8 + size > len(data):
                raise _FileProblem("a GLB chunk runs past the end of the file: truncated")
            chunks.append((kind, data[at + 8:at + 8 + size]))
            at += 8 + size + (-size % 4)
        if not chunks or chunks[0][0] != _JSON_CHUNK:
            raise _FileProblem("the GLB file does not start with a JSON chunk")
        text = chunks[0][1]
        blob = next((c for k, c in chunks[1:] if k == _BIN_CHUNK), None)
    else:
        text = data
    try:
        decoded = text.decode("utf-8")
        document = json.loads(decoded)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise _FileProblem(f"the glTF JSON is invalid ({str(exc)[:120]})") from None
    if not isinstance(document, dict) or not isinstance(document.get("asset"), dict):
        raise _FileProblem("not a glTF 2.0 document (no 'asset' object)")
    with warnings.catch_warnings():  # pygltflib warns about what it does not model: not our user's concern
        warnings.simplefilter("ignore")
        gltf = pygltflib.GLTF2.gltf_from_json(decoded)
    contents, origin = [], []
    for index, buffer in enumerate(gltf.buffers or []):
        uri = buffer.uri
        if uri is None:
            if blob is None or index != 0:
                raise _FileProblem(f"buffer {index} has no uri and there is no GLB binary chunk for it")
            content, where = blob, "glb"
        elif uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            if not head.endswith(";base64"):
                raise _FileProblem(f"buffer {index}: only base64 data URIs are supported")
            try:
                content = base64.b64decode(payload, validate=True)
            except ValueError:
                raise _FileProblem(f"buffer {index}: the data URI is not valid base64") from None
            where = "data"
        else:
            if read_sibling is None:
                raise _FileProblem(f"buffer {index} is an external file ({uri[:60]!r})")
            content, where = read_sibling(unquote(uri)), "file"
        length = buffer.byteLength
        if not isinstance(length, int) or length < 0 or length > len(content):
            raise _FileProblem(f"buffer {index} declares {length!r} bytes but holds {len(content):,}")
        contents.append(bytes(content))
        origin.append(where)
    return gltf, contents, origin


def _accessor(gltf, buffers: list[bytes], index: Any, want: str, kinds: tuple[str, ...], what: str,
              check: Callable[[int], None]) -> tuple[np.ndarray, _Block]:
    """The values of an accessor (count × width, its own dtype) and where they sit; ``check`` sees
    the declared count before anything is allocated."""
    accessors = gltf.accessors or []
    if not isinstance(index, int) or not 0 <= index < len(accessors):
        raise _FileProblem(f"{what} refers to accessor {index!r}, but the file has {len(accessors)}")
    acc = accessors[index]
    if acc.sparse is not None:
        raise _FileProblem(f"{what}: sparse accessors are not supported")
    dtype = _COMPONENTS.get(acc.componentType)
    if acc.type != want or dtype is None or dtype not in kinds:
        raise _FileProblem(f"{what}: accessor {index} is {acc.type} of component {acc.componentType}, "
                           f"expected {want}")
    count = acc.count
    if not isinstance(count, int):
        raise _FileProblem(f"{what}: accessor {index} has no count")
    if count < 0:
        raise _FileProblem(f"{what}: accessor {index} declares a negative count")
    check(count)
    views = gltf.bufferViews or []
    if not isinstance(acc.bufferView, int) or not 0 <= acc.bufferView < len(views):
        raise _FileProblem(f"{what}: accessor {index} has no valid bufferView")
    view = views[acc.bufferView]
    if not isinstance(view.buffer, int) or not 0 <= view.buffer < len(buffers):
        raise _FileProblem(f"{what}: bufferView {acc.bufferView} refers to a missing buffer")
    width, item = _WIDTHS[want], np.dtype(dtype).itemsize
    start, length = view.byteOffset or 0, view.byteLength
    stride = view.byteStride or width * item
    offset = acc.byteOffset or 0
    numbers = (start, length, stride, offset)
    if not all(isinstance(x, int) and x >= 0 for x in numbers) or stride < width * item:
        raise _FileProblem(f"{what}: bufferView {acc.bufferView} has invalid offsets or stride")
    need = offset + (stride * (count - 1) + width * item if count else 0)
    if need > length or start + length > len(buffers[view.buffer]):
        raise _FileProblem(f"{what}: accessor {index} needs {need:,} bytes of a bufferView of "
                           f"{length:,}: truncated or corrupt")
    values = np.ndarray((count, width), dtype="<" + dtype, buffer=buffers[view.buffer], offset=start + offset,
                        strides=(stride, item)).copy()
    return values, _Block(index, 0, count, view.buffer, start + offset, stride)


def _triangles(indices: np.ndarray, mode: int) -> np.ndarray:
    if mode == 4:
        return indices[: indices.size - indices.size % 3].reshape(-1, 3)
    if indices.size < 3:
        return np.zeros((0, 3), dtype=np.int64)
    j = np.arange(indices.size - 2)
    if mode == 5:  # strip: every other triangle turned round to keep the winding
        odd = j % 2 == 1
        return np.stack([np.where(odd, indices[j + 1], indices[j]), np.where(odd, indices[j], indices[j + 1]),
                         indices[j + 2]], axis=1)
    return np.stack([np.full(j.size, indices[0]), indices[j + 1], indices[j + 2]], axis=1)  # fan


def _parse_gltf(data: bytes, limits: Limits, binary: bool, read_sibling: Callable[[str], bytes] | None,
                spans: dict) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Vertices, triangles and notes; ``spans["layout"]`` receives (layout, kept)."""
    gltf, buffers, origin = _document(data, binary, read_sibling)
    blocks: dict[int, _Block] = {}
    normal_blocks: dict[int, _Block] = {}
    positions: list[np.ndarray] = []
    normal_parts: list[tuple[int, np.ndarray]] = []
    triangles: list[np.ndarray] = []
    rows = faces = 0
    skipped, attributes = 0, set()
    for m, mesh in enumerate(gltf.meshes or []):
        for p, primitive in enumerate(mesh.primitives or []):
            where = f"mesh {m} primitive {p}"
            mode = 4 if primitive.mode is None else primitive.mode
            position = getattr(primitive.attributes, "POSITION", None)
            if mode not in _TRIANGLE_MODES or position is None:
                skipped += 1
                continue
            attributes |= {k for k, v in vars(primitive.attributes).items() if v is not None}
            block = blocks.get(position)
            if block is None:
                def vertex_limit(count: int, rows: int = rows) -> None:
                    _check_count(rows + count, limits.max_vertices, "vertices", "max_vertices",
                                 "the file has")

                values, block = _accessor(gltf, buffers, position, "VEC3", ("f4",), f"{where} POSITION",
                                          vertex_limit)
                block = _Block(block.accessor, rows, block.count, block.buffer, block.offset, block.stride)
                blocks[position] = block
                positions.append(values.astype(np.float64))
                rows += block.count
                normal = getattr(primitive.attributes, "NORMAL", None)
                if normal is not None:
                    def as_many(count: int, expected: int = block.count, where: str = where) -> None:
                        if count != expected:
                            raise _FileProblem(f"{where}: {count} normals for {expected} positions")

                    values, found = _accessor(gltf, buffers, normal, "VEC3", ("f4",), f"{where} NORMAL",
                                              as_many)
                    normal_blocks[normal] = _Block(normal, block.row, found.count, found.buffer,
                                                   found.offset, found.stride)
                    normal_parts.append((block.row, values.astype(np.float64)))
            if primitive.indices is None:
                indices = np.arange(block.count, dtype=np.int64)
            else:
                def face_limit(count: int, mode: int = mode, faces: int = faces) -> None:
                    made = count // 3 if mode == 4 else max(count - 2, 0)
                    _check_count(faces + made, limits.max_faces, "triangles", "max_faces", "the file has")

                values, _ = _accessor(gltf, buffers, primitive.indices, "SCALAR", ("u1", "u2", "u4"),
                                      f"{where} indices", face_limit)
                indices = values.reshape(-1).astype(np.int64)
                if indices.size and indices.max() >= block.count:
                    raise _FileProblem(f"{where} refers to vertex {int(indices.max())}, but its POSITION "
                                       f"accessor has {block.count}")
            found = _triangles(indices, mode) + block.row
            faces += found.shape[0]
            _check_count(faces, limits.max_faces, "triangles", "max_faces", "the file has")
            triangles.append(found)
    if not positions:
        raise _FileProblem("the glTF file has no triangle primitive with positions")
    vertices = np.concatenate(positions)
    normal_values = np.zeros_like(vertices)
    for row, values in normal_parts:
        normal_values[row:row + values.shape[0]] = values
    notes = []
    if skipped:
        notes.append(f"ignored {skipped} primitives that are not triangles with positions (points, lines)")
    if any(getattr(p, "targets", None) for mesh in gltf.meshes or [] for p in mesh.primitives or []):
        notes.append("morph targets are kept as read: they are not moved with the watermark")
    transformed = [n for n in gltf.nodes or [] if n.mesh is not None and (n.matrix or n.rotation or n.scale
                                                                           or n.translation)]
    if transformed:
        notes.append("node transforms are not applied: the mesh is in the glTF meshes' own coordinates")
    layout = _GltfLayout(binary, tuple(buffers), tuple(origin), tuple(blocks.values()),
                         tuple(normal_blocks.values()), normal_values)
    others = sorted(attributes - {"POSITION"})
    kept = [f"attributes: {', '.join(others)}"] if others else []
    for name in ("materials", "textures", "images", "animations", "skins", "cameras", "nodes"):
        items = getattr(gltf, name, None) or []
        if items:
            kept.append(f"{name}: {len(items)}")
    spans["layout"] = (layout, tuple(kept), [])
    return vertices, np.concatenate(triangles) if triangles else np.zeros((0, 3), dtype=np.int64), notes


def _write_gltf_source(source, vertices: np.ndarray, faces: np.ndarray, normals: str) -> tuple[bytes, int]:
    """The glTF/GLB file as read with float32 positions (and turned normals) in its buffers; its JSON
    as read but for the positions' min/max and the buffers' data URIs."""
    layout: _GltfLayout = source.layout
    document = json.loads(_json_text(source.data, layout.binary))
    buffers = [bytearray(b) for b in layout.buffers]
    positions, moved = source.file_positions(vertices)
    turned = 0
    new_normals = layout.normal_values
    if normals == "recompute" and layout.normals and moved.any():
        new_normals, changed = turned_vertex_normals(source, faces, positions, moved, layout.normal_values)
        turned = int(changed.sum())
    for block in layout.positions:
        view = _view(buffers, block)
        view[:] = positions[block.row:block.row + block.count]
        if block.count:  # min and max are required of POSITION, and must bound the values
            accessor = document["accessors"][block.accessor]
            accessor["min"], accessor["max"] = view.min(axis=0).tolist(), view.max(axis=0).tolist()
    for block in layout.normals:
        _view(buffers, block)[:] = new_normals[block.row:block.row + block.count]
    for index, (content, origin) in enumerate(zip(buffers, layout.buffer_from, strict=True)):
        if origin != "glb":
            document["buffers"][index]["uri"] = _DATA_URI + base64.b64encode(bytes(content)).decode("ascii")
    if not layout.binary:
        return json.dumps(document, indent=2).encode("utf-8"), turned
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    return _glb(text, bytes(buffers[0]) if layout.buffer_from[:1] == ("glb",) else None), turned


def _json_text(data: bytes, binary: bool) -> bytes:
    """The JSON of a glTF file, or of the JSON chunk of a GLB file (already checked by the reader)."""
    if not binary:
        return data
    size = struct.unpack_from("<I", data, 12)[0]
    return data[20:20 + size]


def _view(buffers: list[bytearray], block: _Block) -> np.ndarray:
    return np.ndarray((block.count, 3), dtype="<f4", buffer=buffers[block.buffer], offset=block.offset,
                      strides=(block.stride, 4))


def _glb(text: bytes, blob: bytes | None) -> bytes:
    text += b" " * (-len(text) % 4)  # chunks are 4-byte aligned: JSON pads with spaces, BIN with zeros
    chunks = struct.pack("<II", len(text), _JSON_CHUNK) + text
    if blob is not None:
        blob += b"\0" * (-len(blob) % 4)
        chunks += struct.pack("<II", len(blob), _BIN_CHUNK) + blob
    return _GLB_MAGIC + struct.pack("<II", 2, 12 + len(chunks)) + chunks


def _write_gltf(vertices: np.ndarray, faces: np.ndarray, binary: bool) -> bytes:
    """A new glTF/GLB file of one mesh: float32 positions, uint32 triangle indices."""
    pygltflib = _pygltflib()
    points = np.ascontiguousarray(vertices, dtype="<f4")
    indices = np.ascontiguousarray(faces, dtype="<u4")
    blob = points.tobytes() + indices.tobytes()
    gltf = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator="meshmark"),
        scene=0, scenes=[pygltflib.Scene(nodes=[0])], nodes=[pygltflib.Node(mesh=0)],
        meshes=[pygltflib.Mesh(primitives=[pygltflib.Primitive(
            attributes=pygltflib.Attributes(POSITION=0), indices=1 if faces.size else None, mode=4)])],
        accessors=[pygltflib.Accessor(bufferView=0, componentType=5126, count=points.shape[0], type="VEC3",
                                      min=points.min(axis=0).tolist(), max=points.max(axis=0).tolist())],
        bufferViews=[pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=points.nbytes, target=34962)],
        buffers=[pygltflib.Buffer(byteLength=len(blob))],
    )
    if faces.size:
        gltf.accessors.append(pygltflib.Accessor(bufferView=1, componentType=5125, count=indices.size,
                                                 type="SCALAR"))
        gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=points.nbytes,
                                                     byteLength=indices.nbytes, target=34963))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if binary:
            return _glb(gltf.gltf_to_json(separators=(",", ":"), indent=None).encode("utf-8"), blob)
        gltf.buffers[0].uri = _DATA_URI + base64.b64encode(blob).decode("ascii")
        return gltf.gltf_to_json().encode("utf-8")

