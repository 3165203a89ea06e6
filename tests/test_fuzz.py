"""Fuzz the mesh loaders: every input ends in a clean Mesh or a one-line error, fast and small.

Two parts:

* A property-based campaign (hypothesis) over every reader -- OFF, OBJ, PLY ASCII and
  binary little/big endian, STL ASCII/binary, NPZ and the ``.gz`` variants.  Seeds
  are small real meshes (a patch of the shipped bunny, the shipped sphere) written
  in each format plus hand-written files exercising the awkward corners of each
  format; hypothesis truncates them, flips, inserts, deletes and duplicates bytes,
  and swaps numbers for hostile ones (huge, negative, NaN, past the end).
* Hand-made nasties: headers claiming 10^12 vertices, counts past the end, a 1 GiB
  sparse file, endless lines, NUL bytes, wrong endianness, FIFOs, directories,
  decompression bombs.

Every case must end in a valid :class:`~meshmark.mesh.Mesh` or a
:class:`~meshmark.errors.MeshFormatError` / :class:`~meshmark.errors.InvalidMeshError`
whose message is one line starting with the path, in under 2 s, with a
``tracemalloc`` peak under 200 MB -- never another exception, a hang, or an
allocation sized by an untrusted header.

The campaign in ``make test`` is deterministic (``derandomize=True``, no example
database).  A longer, randomised one::

    MESHMARK_FUZZ_EXAMPLES=20000 .venv/bin/pytest tests/test_fuzz.py -p no:randomly \\
        --hypothesis-show-statistics -s

(``MESHMARK_FUZZ_EXAMPLES`` is the number of inputs per target; ``-s`` prints how
many inputs were tried in all.)
"""

from __future__ import annotations

import atexit
import gzip
import io
import os
import re
import shutil
import stat
import struct
import sys
import tempfile
import threading
import time
import tracemalloc
import warnings
import zipfile
from collections import Counter
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from meshmark import data as shipped
from meshmark.errors import InvalidMeshError, MeshFormatError
from meshmark.io import load, save
from meshmark.limits import LimitExceededError, Limits, MeshLimitError
from meshmark.mesh import Mesh

#: seconds and bytes one load may take on these (tiny, or sparse) inputs; the seconds are the
#: process's CPU time, so that a loaded machine does not fail a load that is not slow itself
TIME_BUDGET = 2.0
MEMORY_BUDGET = 200 * 2**20

_LONG = os.environ.get("MESHMARK_FUZZ_EXAMPLES")
EXAMPLES = int(_LONG) if _LONG else 300  # ~30 s for the whole file on one core
FUZZ_SETTINGS = settings(
    max_examples=EXAMPLES,
    derandomize=not _LONG,  # the short campaign is the same on every run
    database=None,
    deadline=timedelta(seconds=5),  # hypothesis' own, generous; the load itself must take < 2 s
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                           HealthCheck.filter_too_much],
    print_blob=True,
)
TRIED: Counter[str] = Counter()
OUTCOMES: Counter[str] = Counter()


# ------------------------------------------------------------------------- checking


def check_load(path: Path, **kwargs) -> Mesh | MeshFormatError | InvalidMeshError:
    """Load ``path`` and assert the hostile-input contract; return the mesh or the error."""
    tracing = tracemalloc.is_tracing()
    if tracing:
        tracemalloc.reset_peak()
    else:
        tracemalloc.start()
    started = time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            outcome: Mesh | MeshFormatError | InvalidMeshError = load(path, **kwargs)
        except (MeshFormatError, InvalidMeshError) as exc:
            outcome = exc
        finally:
            elapsed = time.process_time() - started
            peak = tracemalloc.get_traced_memory()[1]
            if not tracing:
                tracemalloc.stop()
    # A warning is a bug too: under ``-W error`` it would turn into an exception.
    assert not caught, f"{path.name}: load warned: {caught[0].category.__name__}: {caught[0].message}"
    assert elapsed < TIME_BUDGET, f"{path.name}: load took {elapsed:.2f} s of CPU"
    assert peak < MEMORY_BUDGET, f"{path.name}: load peaked at {peak / 2**20:.0f} MiB"
    if isinstance(outcome, Mesh):
        V, F = outcome.vertices, outcome.faces
        assert V.dtype == np.float64 and V.ndim == 2 and V.shape[1] == 3 and V.shape[0] >= 1
        assert np.isfinite(V).all()
        assert F.dtype == np.int64 and F.ndim == 2 and F.shape[1] == 3
        assert F.size == 0 or (F.min() >= 0 and F.max() < V.shape[0])
        assert outcome.name == str(path)
        OUTCOMES["mesh"] += 1
    else:
        message = str(outcome)
        assert "\n" not in message and "\r" not in message, repr(message)
        assert message.startswith(f"{path}: "), repr(message)
        assert len(message) < 600, repr(message)
        OUTCOMES[type(outcome).__name__] += 1
    return outcome


def check_write_back(mesh: Mesh, path: Path) -> None:
    """A mesh that kept its source file is written back in its format with moved positions, and
    reads back as exactly those positions (float32 in glTF) and the same triangles."""
    lossy = path.suffix.lower() in (".glb", ".gltf")
    moved = mesh.with_vertices(mesh.vertices * (1 + 2.0**-20))
    out = path.with_name("written-" + path.name)
    try:
        save(moved, out, allow_lossy=lossy)
    except MeshFormatError as exc:  # only float32 can refuse positions it cannot hold
        assert lossy and "float32 range" in str(exc), str(exc)
        return
    again = load(out)
    expected = moved.vertices.astype(np.float32).astype(np.float64) if lossy else moved.vertices
    assert np.array_equal(again.vertices, expected), path.name
    assert np.array_equal(again.faces, mesh.faces), path.name
    out.unlink()


def expect_error(path: Path, kind: type, fragment: str, **kwargs) -> Exception:
    outcome = check_load(path, **kwargs)
    assert isinstance(outcome, kind), f"{path.name}: expected {kind.__name__}, got {outcome!r}"
    assert re.search(fragment, str(outcome)), str(outcome)
    return outcome


# ------------------------------------------------------------------------- seeds


def _patch(mesh: Mesh, n_faces: int) -> Mesh:
    """The first ``n_faces`` faces of a real mesh and the vertices they use (renumbered)."""
    faces = mesh.faces[:n_faces]
    used, inverse = np.unique(faces, return_inverse=True)
    return Mesh(mesh.vertices[used], inverse.reshape(-1, 3), name=f"{mesh.name}-patch")


_PLY_TYPE_NAMES = {"f8": "double", "f4": "float", "u1": "uchar", "u2": "ushort", "i4": "int"}


def _ply_binary(mesh: Mesh, order: str, vertex: list[tuple[str, str]], face: list[tuple[str, str]],
                more: str = "", tail: bytes = b"") -> bytes:
    """Binary PLY of ``mesh`` with the given vertex and face properties, more header and body after."""
    n, m = mesh.n_vertices, mesh.n_faces
    header = (
        f"ply\nformat binary_{'big' if order == '>' else 'little'}_endian 1.0\ncomment for the fuzz suite\n"
        f"element vertex {n}\n" + "".join(f"property {_PLY_TYPE_NAMES[t]} {name}\n" for name, t in vertex)
        + f"element face {m}\nproperty list uchar int vertex_indices\n"
        + "".join(f"property {_PLY_TYPE_NAMES[t]} {name}\n" for name, t in face) + more + "end_header\n"
    ).encode()
    table = np.zeros(n, dtype=[(name, order + t) for name, t in vertex])
    table["x"], table["y"], table["z"] = mesh.vertices.T
    for name, value in (("nz", 1.0), ("red", np.arange(n) % 256)):
        if name in table.dtype.names:
            table[name] = value
    faces = np.zeros(m, dtype=[("n", "u1"), ("i", order + "i4", (3,))] + [(k, order + t) for k, t in face])
    faces["n"], faces["i"] = 3, mesh.faces
    return header + table.tobytes() + faces.tobytes() + tail


def _ply_big_endian(mesh: Mesh) -> bytes:
    """Binary big-endian PLY with mixed property types, extra properties and an extra element."""
    return _ply_binary(mesh, ">", [("x", "f8"), ("nx", "f4"), ("y", "f8"), ("z", "f8"), ("red", "u1")],
                       [("flags", "u2")], "element edge 1\nproperty int vertex1\nproperty int vertex2\n",
                       struct.pack(">ii", 0, 1))


def _ply_properties(mesh: Mesh) -> bytes:
    """Binary PLY of float positions, normals and colours: written back widened to double."""
    return _ply_binary(mesh, "<", [(a, "f4") for a in ("x", "y", "z", "nx", "ny", "nz")]
                       + [("red", "u1"), ("green", "u1")], [])


def _ply_mixed_lists(mesh: Mesh) -> bytes:
    """Binary little-endian PLY whose face lists vary in length (quads), plus tristrips."""
    V = mesh.vertices
    quads = [(0, 1, 2, 3), (1, 2, 3), (3, 2, 1, 0, 4)]
    body = V.astype("<f4").tobytes()
    for quad in quads:
        body += struct.pack("<B", len(quad)) + struct.pack(f"<{len(quad)}I", *quad)
    strip = [0, 1, 2, 3, -1, 4, 3, 2]
    body += struct.pack("<i", len(strip)) + struct.pack(f"<{len(strip)}i", *strip)
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(V)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(quads)}\nproperty list uchar uint vertex_indices\n"
        "element tristrips 1\nproperty list int int vertex_indices\nend_header\n"
    ).encode()
    return header + body


def _stl_ascii(mesh: Mesh) -> bytes:
    lines = ["solid fuzz"]
    for face in mesh.faces:
        lines += ["  facet normal 0 0 1", "    outer loop"]
        lines += [f"      vertex {x!r} {y!r} {z!r}" for x, y, z in mesh.vertices[face].tolist()]
        lines += ["    endloop", "  endfacet"]
    return ("\n".join(lines + ["endsolid fuzz", ""])).encode()


def _written(mesh: Mesh, filename: str, **options) -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / filename
        save(mesh, path, **options)
        return path.read_bytes()


HAND_WRITTEN = {
    "polygons.off": (
        b"OFF\n# mixed polygon sizes, colours, comments, CRLF\r\n6 4 0\r\n"
        b"0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1\n2 2 2\n"
        b"4 0 1 2 3 255 0 0\n3 0 1 4\n3 1 2 4 0.1 0.2 0.3 1.0\n5 0 1 2 3 4\n"
    ),
    "counts-inline.off": b"COFF 4 2 0\n0 0 0 1 1 1 1\n1 0 0 1 1 1 1\n0 1 0 1 1 1 1\n1 1 1 1 1 1 1\n"
                         b"3 0 1 2\n3 1 2 3\n",
    "statements.obj": (
        b"# corner forms, negative indices, ignored statements\nmtllib x.mtl\no thing\n"
        b"v 0 0 0\nv 1 0 0 1.0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\ng group\nusemtl m\ns 1\n"
        b"f 1/1/1 2/1/1 3/1/1\nf 1//1 3//1 4//1\nf -4 -3 -1\nf 1/1 2/1 3/1 4/1\n"
        b"  v 0.5 0.5 1 \\\n\nl 1 2\np 3\nf 5 1 2\n"
    ),
    "points.ply": (
        b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        b"property float z\nproperty uchar alpha\nelement face 2\n"
        b"property list uchar int vertex_indices\nend_header\n"
        b"0 0 0 1\n1 0 0 2\n0 1 0 3\n1 1 1 4\n3 0 1 2\n4 0 1 3 2\n"
    ),
    # what an asset holds besides positions, kept and written back (meshmark.io.source)
    "asset.obj": (
        b"# textured, with normals\nmtllib a.mtl\no box\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\n"
        b"vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 -1\nvn 0 0.7 0.7\ng base\nusemtl red\ns 1\n"
        b"f 1/1/1 4/3/1 3/2/1 2/1/1\nusemtl blue\nf 1/1/2 2/2/2 5/3/2\nf 2/1/2 3/2/2 5/3/-1\n"
        b"f 3//2 4//2 5//2\nf 4/1 1/2 5/3\n"
    ),
    "normals.off": (
        b"CNOFF\n# normals and colours\n5 4 0\n0 0 0 0 0 -1 255 0 0 255\n1 0 0 0 0 -1 0 255 0 255\n"
        b"1 1 0 0 0 -1 0 0 255 255\n0 1 0 0 0 -1 9 9 9 255\n0.5 0.5 1 0 0 1 1 1 1 255\n"
        b"4 0 3 2 1 10 20 30\n3 0 1 4\n3 1 2 4 0.1 0.2 0.3 1.0\n3 2 3 4\n"
    ),
    "props.ply": (
        b"ply\nformat ascii 1.0\ncomment a scan\nelement vertex 4\nproperty float nx\nproperty double x\n"
        b"property double y\nproperty double z\nproperty float ny\nproperty float nz\nproperty uchar red\n"
        b"element face 2\nproperty list uchar int vertex_indices\nproperty int flags\nend_header\n"
        b"0 0 0 0 0 1 7\n0 1 0 0 0 1 8\n0 0 1 0 0 1 9\n0 1 1 1 0.6 0.8 10\n3 0 1 2 5\n3 1 3 2 6\n"
    ),
}


def _build_seeds() -> dict[str, bytes]:
    bunny = _patch(shipped.load("bunny-small"), 24)
    seeds: dict[str, bytes] = {
        "bunny.off": _written(bunny, "m.off"),
        "bunny.obj": _written(bunny, "m.obj"),
        "bunny-ascii.ply": _written(bunny, "m.ply", binary=False),
        "bunny-le.ply": _written(bunny, "m.ply"),
        "bunny-le32.ply": _written(bunny, "m.ply", float32=True, allow_lossy=True),
        "bunny-be.ply": _ply_big_endian(bunny),
        "mixed-le.ply": _ply_mixed_lists(_patch(shipped.load("bunny-small"), 6)),
        "bunny-binary.stl": _written(bunny, "m.stl", allow_lossy=True),
        "bunny-ascii.stl": _stl_ascii(bunny),
        "bunny.npz": _written(bunny, "m.npz"),
        "bunny.off.gz": _written(bunny, "m.off.gz"),
        "bunny.obj.gz": _written(bunny, "m.obj.gz"),
        "bunny.ply.gz": _written(bunny, "m.ply.gz"),
        "bunny.glb": _written(bunny, "m.glb", allow_lossy=True),
        "bunny.gltf": _written(bunny, "m.gltf", allow_lossy=True),
        "props-le.ply": _ply_properties(bunny),
        **HAND_WRITTEN,
    }
    sphere = shipped.path("sphere").read_bytes()  # a real file as shipped (36 kB)
    seeds["sphere.obj"] = sphere
    seeds["bunny-truncated.off"] = shipped.path("bunny-small").read_bytes()[:4000]  # as cut off
    seeds["bunny-binary.stl.gz"] = gzip.compress(seeds["bunny-binary.stl"], mtime=0)
    seeds["bunny-ascii.stl.gz"] = gzip.compress(seeds["bunny-ascii.stl"], mtime=0)
    # Binary STL whose 80-byte header starts with "solid": only its exact size tells.
    seeds["solid-header.stl"] = b"solid but binary".ljust(80) + seeds["bunny-binary.stl"][80:]
    return seeds


SEEDS = _build_seeds()
# Fuzz targets: a family of formats, each with its seeds (file name decides the reader).
TARGETS: dict[str, list[str]] = {
    "off": ["bunny.off", "polygons.off", "counts-inline.off", "bunny-truncated.off", "normals.off"],
    "obj": ["bunny.obj", "statements.obj", "sphere.obj", "asset.obj"],
    "ply-ascii": ["bunny-ascii.ply", "points.ply", "props.ply"],
    "ply-binary-le": ["bunny-le.ply", "bunny-le32.ply", "mixed-le.ply", "props-le.ply"],
    "gltf": ["bunny.glb", "bunny.gltf"],
    "ply-binary-be": ["bunny-be.ply"],
    "stl-ascii": ["bunny-ascii.stl"],
    "stl-binary": ["bunny-binary.stl", "solid-header.stl"],
    "npz": ["bunny.npz"],
    "gz": ["bunny.off.gz", "bunny.obj.gz", "bunny.ply.gz", "bunny-binary.stl.gz", "bunny-ascii.stl.gz"],
}


def test_every_seed_loads_as_a_mesh(tmp_path):
    """The seeds themselves are valid, so mutations start from real parser paths."""
    for name, content in SEEDS.items():
        path = tmp_path / name
        path.write_bytes(content)
        outcome = check_load(path)
        if name == "bunny-truncated.off":
            assert isinstance(outcome, MeshFormatError) and "truncated" in str(outcome)
            continue
        assert isinstance(outcome, Mesh), (name, outcome)
        assert outcome.n_faces >= 2, name
        if name.endswith((".obj", ".off", ".ply", ".glb", ".gltf", ".obj.gz", ".ply.gz")):
            assert outcome.source is not None, (name, outcome.notes)  # its other content can be kept
            check_write_back(outcome, path)
    assert {n for names in TARGETS.values() for n in names} <= set(SEEDS)


# ------------------------------------------------------------------------- mutations

HOSTILE_NUMBERS = [
    b"0", b"-1", b"1", b"2", b"3", b"4", b"255", b"256", b"65535", b"2147483647", b"2147483648",
    b"4294967295", b"4294967296", b"9223372036854775807", b"9223372036854775808",
    b"-9223372036854775809", b"1000000000000", b"99999999999999999999999", b"-0", b"1e308",
    b"1e999", b"-1e999", b"nan", b"inf", b"0x10", b"1.5", b"", b"3 3 3 3", b"00000000000000000003",
]
HOSTILE_BYTES = [
    b"\0", b"\n", b"\r", b"\r\n", b"\n\n", b" ", b"\t", b"#", b"/", b"//", b"-", b"\\\n", b"\xff",
    b"\xef\xbb\xbf", b"f ", b"v ", b"vertex ", b"facet ", b"3 ", b"end_header\n", b"OFF\n",
    b"element vertex 1000000000000\n", b"element face 4294967295\n",
    b"property list uint uint vertex_indices\n", b"property float w\n", b"format binary_big_endian 1.0\n",
    b"f 1 2 3 4 5 6 7 8 9 10\n", b"f -1 -2 -3\n", b"f 0 0 0\n", b"v nan nan nan\n",
    b"3 0 1 99999\n", b"solid ", b"endfacet\n",
]
# Little- and big-endian encodings of integers and floats that break binary readers.
_INTS = [0, 1, 2, 3, 255, 256, 65535, 2**31 - 1, 2**31, 2**32 - 1, 10**9]
HOSTILE_WORDS = (
    [struct.pack(order + code, v) for order in "<>" for code in "BHI" for v in _INTS
     if v < 256 ** struct.calcsize(code)]
    + [struct.pack(order + "d", v) for order in "<>" for v in (float("nan"), float("inf"), 1e308)]
    + [struct.pack(order + "f", v) for order in "<>" for v in (float("nan"), float("-inf"))]
)
_NUMBER = re.compile(rb"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")

position = st.integers(min_value=0, max_value=2**20)
mutation = st.one_of(
    st.tuples(st.just("truncate"), position),
    st.tuples(st.just("set"), position, st.integers(0, 255)),
    st.tuples(st.just("insert"), position, st.sampled_from(HOSTILE_BYTES) | st.binary(max_size=6)),
    st.tuples(st.just("delete"), position, st.integers(1, 64)),
    st.tuples(st.just("duplicate"), position, st.integers(1, 400), position),
    st.tuples(st.just("number"), position, st.sampled_from(HOSTILE_NUMBERS)),
    st.tuples(st.just("word"), position, st.sampled_from(HOSTILE_WORDS)),
)


def mutate(content: bytes, operations: list[tuple]) -> bytes:
    """Apply the operations in order; positions wrap around the current length."""
    data = bytearray(content)
    for op, where, *args in operations:
        at = where % (len(data) + 1)
        if op == "truncate":
            del data[at:]
        elif op == "set" and data:
            data[at % len(data)] = args[0]
        elif op == "insert":
            data[at:at] = args[0]
        elif op == "delete":
            del data[at:at + args[0]]
        elif op == "duplicate":
            piece = bytes(data[at:at + args[0]])
            target = args[1] % (len(data) + 1)
            data[target:target] = piece
        elif op == "number":
            numbers = list(_NUMBER.finditer(data))
            if numbers:
                hit = numbers[where % len(numbers)]
                data[hit.start():hit.end()] = args[0]
        elif op == "word":
            data[at:at + len(args[0])] = args[0]
    return bytes(data)


_FUZZ_DIR = Path(tempfile.mkdtemp(prefix="meshmark-fuzz-"))
atexit.register(shutil.rmtree, _FUZZ_DIR, ignore_errors=True)


@pytest.fixture(scope="module", autouse=True)
def _report_counts():
    yield
    total = sum(TRIED.values())
    if total:
        per_target = ", ".join(f"{k} {v}" for k, v in sorted(TRIED.items()))
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(OUTCOMES.items()))
        print(f"\nfuzz: {total} inputs tried ({per_target}); outcomes: {outcomes}", file=sys.stderr)


@pytest.mark.parametrize("target", sorted(TARGETS))
@FUZZ_SETTINGS
@given(data=st.data())
def test_fuzzed_files_load_or_fail_cleanly(target, data):
    seed_name = data.draw(st.sampled_from(TARGETS[target]), label="seed")
    content = SEEDS[seed_name]
    gzipped = seed_name.endswith(".gz")
    if gzipped and data.draw(st.booleans(), label="mutate inside the gzip"):
        inner = gzip.decompress(content)
        operations = data.draw(st.lists(mutation, min_size=1, max_size=6), label="operations")
        content = gzip.compress(mutate(inner, operations), mtime=0)
    else:
        operations = data.draw(st.lists(mutation, min_size=1, max_size=6), label="operations")
        content = mutate(content, operations)
    path = _FUZZ_DIR / f"{target}-{seed_name}"
    path.write_bytes(content)
    TRIED[target] += 1
    outcome = check_load(path)
    if isinstance(outcome, Mesh) and outcome.source is not None:
        check_write_back(outcome, path)


@FUZZ_SETTINGS
@given(
    vertices=st.lists(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 3),
                      min_size=0, max_size=8),
    faces=st.lists(st.lists(st.integers(-3, 10), min_size=0, max_size=5), min_size=0, max_size=6),
    style=st.sampled_from(["off", "obj", "ply", "stl"]),
)
def test_generated_text_meshes_load_or_fail_cleanly(vertices, faces, style):
    """Syntactically plausible files with arbitrary numbers: indices past the end, NaN, ..."""
    v_text = "\n".join(" ".join(repr(c) for c in v) for v in vertices)
    if style == "off":
        f_text = "\n".join(f"{len(f)} " + " ".join(map(str, f)) for f in faces)
        text = f"OFF\n{len(vertices)} {len(faces)} 0\n{v_text}\n{f_text}\n"
    elif style == "obj":
        text = "".join(f"v {' '.join(repr(c) for c in v)}\n" for v in vertices)
        text += "".join(f"f {' '.join(map(str, f))}\n" for f in faces)
    elif style == "ply":
        f_text = "\n".join(f"{len(f)} " + " ".join(map(str, f)) for f in faces)
        text = (f"ply\nformat ascii 1.0\nelement vertex {len(vertices)}\nproperty double x\n"
                f"property double y\nproperty double z\nelement face {len(faces)}\n"
                f"property list uchar int vertex_indices\nend_header\n{v_text}\n{f_text}\n")
    else:
        text = "solid g\n" + "".join(
            "facet normal 0 0 0\nouter loop\n"
            + "".join(f"vertex {' '.join(repr(c) for c in v)}\n" for v in vertices[i:i + 3])
            + "endloop\nendfacet\n" for i in range(0, len(vertices), 3)) + "endsolid g\n"
    path = _FUZZ_DIR / f"generated.{style}"
    path.write_text(text)
    TRIED[f"generated-{style}"] += 1
    outcome = check_load(path)
    if isinstance(outcome, Mesh):
        assert np.isfinite(np.asarray(outcome.vertices)).all()


@FUZZ_SETTINGS
@given(
    shape=st.lists(st.integers(0, 2**40), min_size=0, max_size=3),
    dtype=st.sampled_from(["<f8", ">f8", "<f4", "<i8", ">i4", "<u8", "u1", "<c16", "|b1", "O", "<U3",
                           "V8", "(3,)<f8"]),
    payload=st.binary(max_size=200),
    member=st.sampled_from(["vertices", "faces"]),
    compress=st.booleans(),
)
def test_npz_headers_that_lie_are_refused_without_allocating(shape, dtype, payload, member, compress):
    """A hand-built .npy member whose header claims any shape/dtype over a few bytes."""
    good = {"vertices": np.eye(3), "faces": np.array([[0, 1, 2]])}
    header = {"descr": dtype if dtype != "(3,)<f8" else [("a", "<f8", (3,))],
              "fortran_order": False, "shape": tuple(shape)}
    buffer = io.BytesIO()
    try:
        np.lib.format.write_array_header_1_0(buffer, header)
    except ValueError:
        np.lib.format.write_array_header_2_0(buffer, header)
    path = _FUZZ_DIR / "lying.npz"
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", method) as archive:
        for name, array in good.items():
            with archive.open(f"{name}.npy", "w") as fh:
                if name == member:
                    fh.write(buffer.getvalue() + payload)
                else:
                    np.lib.format.write_array(fh, array)
    TRIED["npz-headers"] += 1
    check_load(path)


# ------------------------------------------------------------------------- nasties

PLY_TRIANGLE_HEADER = (
    "ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\n"
    "property float z\nelement face {nf}\nproperty list uchar int vertex_indices\nend_header\n"
)


def _ply_header(fmt: str = "ascii", nv: object = 3, nf: object = 1) -> bytes:
    return PLY_TRIANGLE_HEADER.format(fmt=fmt, nv=nv, nf=nf).encode()


TRIANGLE_FLOATS = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
_DATA = "data:application/octet-stream;base64,"


def _gltf(count: int = 3, indices: int | None = None, uri: str | None = None, sparse: bool = False) -> bytes:
    """A one-triangle glTF (its buffer a data URI) whose accessors may lie."""
    import base64
    import json

    blob = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
    accessor = {"bufferView": 0, "componentType": 5126, "count": count, "type": "VEC3"}
    if sparse:
        accessor["sparse"] = {"count": 1, "indices": {"bufferView": 0, "componentType": 5125},
                              "values": {"bufferView": 0}}
    document = {
        "asset": {"version": "2.0"}, "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [accessor], "bufferViews": [{"buffer": 0, "byteLength": len(blob)}],
        "buffers": [{"byteLength": len(blob), "uri": uri or _DATA + base64.b64encode(blob).decode()}],
    }
    if indices is not None:
        document["accessors"].append({"bufferView": 0, "componentType": 5125, "count": indices,
                                      "type": "SCALAR"})
        document["meshes"][0]["primitives"][0]["indices"] = 1
    return json.dumps(document).encode()


def _glb_file(text: bytes) -> bytes:
    text += b" " * (-len(text) % 4)
    return b"glTF" + struct.pack("<II", 2, 20 + len(text)) + struct.pack("<I", len(text)) + b"JSON" + text


NASTIES: list[tuple[str, bytes, type, str]] = [
    # (file name, content, expected error type, regex the message must contain)
    ("claims-1e12.ply", _ply_header(nv=10**12) + b"0 0 0\n", MeshLimitError, "max_vertices"),
    ("claims-1e12-binary.ply", _ply_header("binary_little_endian", 10**12) + TRIANGLE_FLOATS,
     MeshLimitError, "max_vertices"),
    ("claims-1e12-faces.ply", _ply_header(nf=10**12) + b"0 0 0\n" * 3, MeshLimitError, "max_faces"),
    ("claims-1e6-binary.ply", _ply_header("binary_little_endian", 10**6) + TRIANGLE_FLOATS,
     MeshFormatError, "truncated or corrupt"),
    ("negative.ply", _ply_header(nv=-3), MeshFormatError, "negative element count"),
    ("count-not-int.ply", _ply_header(nv="1e3"), MeshFormatError, "not an integer"),
    ("claims-1e12.off", b"OFF\n1000000000000 1 0\n0 0 0\n", MeshLimitError, "max_vertices"),
    ("negative.off", b"OFF\n-3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", MeshFormatError, "negative"),
    ("huge-faces.off", b"OFF\n3 99999999999 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", MeshLimitError,
     "max_faces"),
    ("fits-not.off", b"OFF\n3000000 1 0\n0 0 0\n", MeshFormatError, "truncated or corrupt"),
    ("past-end.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", InvalidMeshError,
     "refers to vertex 3, but the file has 3 vertices"),
    ("past-end.ply", _ply_header() + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", InvalidMeshError,
     "refers to vertex 7"),
    ("past-end-binary.ply", _ply_header("binary_little_endian") + TRIANGLE_FLOATS
     + struct.pack("<Biii", 3, 0, 1, 2**31 - 1), InvalidMeshError, "refers to vertex 2147483647"),
    ("list-too-long.ply", _ply_header("binary_little_endian") + TRIANGLE_FLOATS
     + struct.pack("<Biii", 200, 0, 1, 2), MeshFormatError, "truncated"),
    ("list-count-uint-max.ply", _ply_header("binary_little_endian").replace(b"uchar int", b"uint int")
     + TRIANGLE_FLOATS + struct.pack("<I", 2**32 - 1), MeshFormatError, "truncated"),
    ("index-2-64.ply", _ply_header("binary_little_endian").replace(b"uchar int", b"uchar uint64")
     + TRIANGLE_FLOATS + struct.pack("<BQQQ", 3, 0, 1, 2**64 - 1), InvalidMeshError, "out of range"),
    ("wrong-endianness.ply", _ply_header("binary_big_endian") + TRIANGLE_FLOATS
     + struct.pack("<Biii", 3, 0, 1, 2), InvalidMeshError, "refers to vertex"),
    ("nul-in-ascii.ply", _ply_header() + b"0 0 0\n1 0\x000\n0 1 0\n3 0 1 2\n", MeshFormatError,
     "NUL bytes"),
    ("no-end-header.ply", b"ply\nformat ascii 1.0\n" + b"comment " + b"x" * (2**20 + 10) + b"\n",
     MeshFormatError, "end_header"),
    ("nested-header.ply", b"ply\nformat ascii 1.0\n" + b"element vertex 1\n" * 5000 + b"end_header\n",
     MeshFormatError, "twice|property"),
    ("float-list-count.ply", _ply_header().replace(b"uchar int", b"float int"), MeshFormatError,
     "integer type"),
    ("nul.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\x00\n0 1 0\n3 0 1 2\n", MeshFormatError, "NUL bytes"),
    ("nul.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\x00\nf 1 2 3\n", MeshFormatError, "NUL bytes"),
    ("nul-ascii.stl", b"solid x\nfacet normal 0 0 0\n\x00", MeshFormatError, "NUL bytes"),
    ("obj-zero-index.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", MeshFormatError, "start at 1"),
    ("obj-negative-too-far.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", InvalidMeshError,
     "refers to vertex -4"),
    ("obj-relative-before-vertices.obj", b"f -1 -2 -3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n", InvalidMeshError,
     "refers to vertex -1"),
    ("obj-out-of-range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", InvalidMeshError,
     "refers to vertex 4"),
    ("obj-huge-index.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n",
     MeshFormatError, "out of range"),
    ("obj-huge-negative.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -99999999999999999999\n",
     MeshFormatError, "out of range"),
    ("obj-two-corners.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", MeshFormatError, "at least 3"),
    ("obj-junk-index.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", MeshFormatError, "not an integer"),
    ("obj-nan.obj", b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", InvalidMeshError, "NaN"),
    ("obj-no-vertices.obj", b"# nothing\nf 1 2 3\n", MeshFormatError, "no vertex"),
    # a plain file's size refutes its header before any limit; compressed, only the limit can
    ("binary-claims-4e9.stl", b"\0" * 80 + struct.pack("<I", 2**32 - 1) + b"\0" * 50,
     MeshFormatError, "truncated or not an STL file"),
    ("binary-claims-4e9.stl.gz", gzip.compress(b"\0" * 80 + struct.pack("<I", 2**32 - 1) + b"\0" * 50),
     MeshLimitError, "max_faces"),
    ("binary-truncated.stl", b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 50, MeshFormatError,
     "truncated"),
    ("ascii-missing-vertex.stl", b"solid x\nfacet normal 0 0 0\nouter loop\nvertex 1 2 3\n"
     b"vertex 1 2 3\nendloop\nendfacet\nendsolid\n", MeshFormatError, "exactly 3"),
    ("stl-too-short.stl", b"\x01\x02", MeshFormatError, "too short"),
    ("not-gzip.off.gz", b"OFF\n3 1 0\n", MeshFormatError, "not a valid gzip"),
    ("truncated.off.gz", gzip.compress(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")[:-12],
     MeshFormatError, "gzip"),
    ("npy-not-npz.npz", b"\x93NUMPY\x01\x00" + b" " * 20, MeshFormatError, "single .npy"),
    ("not-a-zip.npz", b"PK\x03\x04 this is not a zip", MeshFormatError, "not a valid .npz"),
    ("claims-1e12.gltf", _gltf(count=10**12), MeshLimitError, "max_vertices"),
    ("indices-1e12.gltf", _gltf(indices=10**12), MeshLimitError, "max_faces"),
    ("past-the-view.gltf", _gltf(count=100), MeshFormatError, "needs 1,200 bytes of a bufferView of 36"),
    ("parent-dir.gltf", _gltf(uri="../../etc/passwd"), MeshFormatError, "only a file beside the glTF file"),
    ("url.gltf", _gltf(uri="http://example.org/a.bin"), MeshFormatError, "no directory, no URL"),
    ("sparse.gltf", _gltf(sparse=True), MeshFormatError, "sparse accessors are not supported"),
    ("list.gltf", b"[1, 2, 3]", MeshFormatError, "not a glTF 2.0 document"),
    ("nested.gltf", b"[" * 100_000, MeshFormatError, "the glTF JSON is invalid"),
    ("truncated.glb", _glb_file(_gltf())[:-30], MeshFormatError, "runs past the end of the file: truncated"),
    ("bin-first.glb", b"glTF" + struct.pack("<III", 2, 32, 12) + b"BIN\x00" + b"\0" * 12, MeshFormatError,
     "does not start with a JSON chunk"),
]


@pytest.mark.parametrize("filename, content, kind, fragment", NASTIES, ids=[n[0] for n in NASTIES])
def test_nasty_files_fail_with_one_line_errors(tmp_path, filename, content, kind, fragment):
    expect_error(_write(tmp_path / filename, content), kind, fragment)


def _write(path: Path, content: bytes) -> Path:
    path.write_bytes(content)
    return path


CLEAN: list[tuple[str, bytes, int, int]] = [
    # (file name, content, vertices, triangles) that are odd but valid
    ("mixed-polygons.off", b"OFF\n5 3 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 2 2\n"
     b"3 0 1 2\n4 0 1 2 3\n5 0 1 2 3 4\n", 5, 1 + 2 + 3),
    ("obj-relative.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 1 1 1\nf -1 -2 -3\n", 4, 2),
    ("obj-mixed.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1/1 2/2 3/3 4/4\nf 1//1 2//2 3//3\n", 4, 3),
    ("big-endian.ply", _ply_header("binary_big_endian") + struct.pack(">9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
     + struct.pack(">Biii", 3, 0, 1, 2), 3, 1),
    ("trailing-garbage.ply", _ply_header("binary_little_endian") + TRIANGLE_FLOATS
     + struct.pack("<Biii", 3, 0, 1, 2) + b"\xff" * 5000, 3, 1),
    ("endless-continuation.obj", b"v 0 0 0 \\\n" * 2000 + b"\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", 3, 1),
]


@pytest.mark.parametrize("filename, content, n_vertices, n_faces", CLEAN, ids=[c[0] for c in CLEAN])
def test_odd_but_valid_files_load(tmp_path, filename, content, n_vertices, n_faces):
    mesh = check_load(_write(tmp_path / filename, content))
    assert isinstance(mesh, Mesh), mesh
    assert (mesh.n_vertices, mesh.n_faces) == (n_vertices, n_faces)


SPARSE_HEADERS = {
    "sparse.off": b"OFF\n3 1 0\n",
    "sparse.obj": b"v 0 0 0\n",
    "sparse.stl": b"solid sparse\n",
    "sparse-binary.stl": b"binary".ljust(80) + struct.pack("<I", 1) + b"\0" * 50,
    "sparse-ascii.ply": _ply_header(),
    "sparse-binary.ply": _ply_header("binary_little_endian") + TRIANGLE_FLOATS + b"\x03" + b"\0" * 12,
    "sparse-comment.ply": b"ply\nformat ascii 1.0\ncomment ",
    "sparse.npz": b"PK\x03\x04",
    "sparse.off.gz": b"\x1f\x8b",
}


@pytest.mark.parametrize("filename", sorted(SPARSE_HEADERS))
def test_one_gib_sparse_file_is_handled_quickly_without_reading_it(tmp_path, filename):
    """A header then 1 GiB of (sparse, so never written) NUL bytes: a '1 GB line'."""
    path = tmp_path / filename
    with path.open("wb") as fh:
        fh.write(SPARSE_HEADERS[filename])
        fh.truncate(2**30 + 1)
    assert path.stat().st_size > 2**30
    outcome = check_load(path)  # under the default limits (max_bytes = 4 GiB)
    if filename in ("sparse-binary.stl", "sparse-binary.ply"):
        # Complete binary meshes followed by junk: read no further than the header allows.
        assert isinstance(outcome, Mesh) and outcome.n_faces == 1, outcome
        assert any("ignored" in note for note in outcome.notes)
    else:
        assert isinstance(outcome, MeshFormatError), outcome
    # and a max_bytes below its size refuses it from the file size alone
    expect_error(path, MeshLimitError, "max_bytes", max_bytes=2**29)


def test_endless_line_without_nul_is_refused_at_the_line_cap(tmp_path):
    for suffix, header in ((".off", b"OFF\n"), (".obj", b"v "), (".ply", _ply_header()),
                           (".stl", b"solid x\n")):
        path = _write(tmp_path / f"endless{suffix}", header + b"1" * (3 * 2**20) + b"\n")
        expect_error(path, MeshLimitError, r"longer than max_line_bytes=2,097,152",
                     max_line_bytes=2 * 2**20)
    path = _write(tmp_path / "long-ok.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf" + b" 1 2 3" * 400_000 + b"\n")
    mesh = check_load(path)  # a 2.4 MB line is within the default cap
    assert isinstance(mesh, Mesh) and mesh.n_faces == 3 * 400_000 - 2


def test_line_cap_counts_a_line_across_read_chunks(tmp_path):
    """A 1.5 MiB line split 0.75 + 0.75 MiB by the 8 MiB read boundary is still too long."""
    from meshmark.io import reader

    boundary = reader._CHUNK
    half = 3 * 2**18  # 0.75 MiB
    filler = (b"#" + b"-" * 998 + b"\n") * ((boundary - half) // 1000)  # short comment lines
    head = b"v 1 0 0\nv 0 1 0\nv 0 0 1\n" + filler
    content = head + b"#" + b"x" * (boundary - len(head) - 1 + half) + b"\nf 1 2 3\n"
    path = _write(tmp_path / "split.obj", content)
    expect_error(path, MeshLimitError, "longer than max_line_bytes=1,048,576", max_line_bytes=2**20)
    assert isinstance(check_load(path, max_line_bytes=2 * 2**20), Mesh)


def test_directory_and_fifo_are_refused_without_blocking(tmp_path):
    folder = tmp_path / "folder.off"
    folder.mkdir()
    expect_error(folder, MeshFormatError, "is a directory")
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    fifo = tmp_path / "pipe.ply"
    os.mkfifo(fifo)
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    outcome: list[object] = []
    reader = threading.Thread(target=lambda: outcome.append(check_load(fifo)), daemon=True)
    reader.start()
    reader.join(TIME_BUDGET)
    if reader.is_alive():  # unblock the stuck open() so the thread can end
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        pytest.fail("loading a FIFO blocked")
    assert isinstance(outcome[0], MeshFormatError), outcome
    assert "FIFO" in str(outcome[0]) and "not a regular file" in str(outcome[0])
    if os.path.exists("/dev/zero"):
        expect_error(Path("/dev/zero"), MeshFormatError, "device|not a regular file")


def test_symlink_to_a_fifo_is_refused(tmp_path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "innocent.off"
    link.symlink_to(fifo)
    expect_error(link, MeshFormatError, "FIFO")


def _zlib_stream(pattern: bytes, total: int) -> bytes:
    """A gzip file of ``total`` bytes of ``pattern`` (compressed on the fly, little memory)."""
    out = io.BytesIO()
    with gzip.GzipFile(fileobj=out, mode="wb", mtime=0, compresslevel=9) as packed:
        block = pattern * (2**20 // len(pattern))
        for _ in range(total // len(block)):
            packed.write(block)
    return out.getvalue()


@pytest.fixture(scope="module")
def text_bomb(tmp_path_factory) -> Path:
    """An OFF header then 256 MiB of '0 0 0' lines, gzipped to well under 1 MiB."""
    path = tmp_path_factory.mktemp("bomb") / "bomb.off.gz"
    body = _zlib_stream(b"0 0 0\n", 256 * 2**20)
    path.write_bytes(gzip.compress(b"OFF\n50000000 0 0\n", mtime=0) + body)  # two gzip members
    return path


def test_gzip_bomb_is_refused_by_ratio_and_by_max_bytes(text_bomb):
    assert text_bomb.stat().st_size < 2**20
    expect_error(text_bomb, MeshLimitError, "times its compressed size.*max_gzip_ratio")
    expect_error(text_bomb, MeshLimitError, "decompresses to more than max_bytes=10,000,000",
                 max_bytes=10_000_000)
    roomy = Limits(max_gzip_ratio=10**6, max_bytes=20_000_000)
    expect_error(text_bomb, MeshLimitError, "max_bytes=20,000,000", limits=roomy)


def test_npz_bomb_members_are_refused_before_decompressing(tmp_path):
    path = tmp_path / "bomb.npz"
    n = 3_000_000  # 72 MB of zeros: compresses ~1000x
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        with archive.open("vertices.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_1_0(
                fh, {"descr": "<f8", "fortran_order": False, "shape": (n, 3)})
            zeros = bytes(2**20)
            for _ in range(n * 24 // len(zeros)):
                fh.write(zeros)
        with archive.open("faces.npy", "w") as fh:
            np.lib.format.write_array(fh, np.array([[0, 1, 2]]))
    assert path.stat().st_size < 2**20
    expect_error(path, MeshLimitError, "'vertices' declares it decompresses to more than 200 times")
    expect_error(path, MeshLimitError, "max_vertices=1,000",
                 limits=Limits(max_gzip_ratio=10**6, max_vertices=1000))


def test_npz_claiming_huge_shapes_over_tiny_data(tmp_path):
    for shape, fragment in (((10**7, 3), "truncated or corrupt"), ((1, 10**12), "truncated or corrupt"),
                            ((10**12, 3), "max_vertices"), ((2, 3, 4), "expected 2 dimensions")):
        buffer = io.BytesIO()
        np.lib.format.write_array_header_1_0(buffer, {"descr": "<f8", "fortran_order": False,
                                                      "shape": shape})
        path = tmp_path / "lie.npz"
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("vertices.npy", buffer.getvalue() + bytes(72))
            with archive.open("faces.npy", "w") as fh:
                np.lib.format.write_array(fh, np.array([[0, 1, 2]]))
        expect_error(path, InvalidMeshError if "dimensions" in fragment else MeshFormatError, fragment)


def test_npz_refuses_object_arrays_without_unpickling(tmp_path):
    path = tmp_path / "pickle.npz"
    np.savez(path, vertices=np.array([object()] * 3, dtype=object), faces=np.array([[0, 1, 2]]))
    expect_error(path, MeshFormatError, "dtype object")


def test_limits_apply_to_every_format(tmp_path):
    """A 24-triangle patch is refused in every format by max_vertices, max_faces and max_bytes."""
    for name in ("bunny.off", "bunny.obj", "bunny-ascii.ply", "bunny-le.ply", "bunny-be.ply",
                 "bunny-binary.stl", "bunny-ascii.stl", "bunny.npz", "bunny.off.gz", "bunny.ply.gz",
                 "bunny-binary.stl.gz", "bunny.glb", "bunny.gltf", "asset.obj", "props-le.ply"):
        path = _write(tmp_path / name, SEEDS[name])
        mesh = check_load(path)
        assert isinstance(mesh, Mesh)
        faces, vertices = min(10, mesh.n_faces - 1), min(5, mesh.n_vertices - 1)
        error = expect_error(path, MeshLimitError, f"max_faces={faces}", max_faces=faces)
        assert isinstance(error, LimitExceededError)
        if not name.endswith(".stl") and not name.endswith(".stl.gz"):  # STL: counts triangles only
            expect_error(path, MeshLimitError, f"max_vertices={vertices}", max_vertices=vertices)
        expect_error(path, MeshLimitError, "max_bytes=100", max_bytes=100)


def test_limits_from_the_environment_reach_load(tmp_path, monkeypatch):
    path = _write(tmp_path / "bunny.off", SEEDS["bunny.off"])
    monkeypatch.setenv("MESHMARK_MAX_VERTICES", "5")
    expect_error(path, MeshLimitError, "max_vertices=5")
    assert isinstance(check_load(path, max_vertices=1000), Mesh)  # a keyword beats the variable
    monkeypatch.setenv("MESHMARK_MAX_VERTICES", "lots")
    with pytest.raises(LimitExceededError, match="MESHMARK_MAX_VERTICES"):
        load(path)


def test_load_turns_raw_exceptions_into_one_line_errors(tmp_path, monkeypatch):
    """The last line of defence: a bug raising e.g. KeyError still gives a MeshFormatError."""
    from meshmark.io import reader

    path = _write(tmp_path / "m.off", SEEDS["bunny.off"])

    def broken(data, limits):
        raise KeyError("a bug")

    monkeypatch.setitem(reader._PARSERS, ".off", broken)
    error = expect_error(path, MeshFormatError, "cannot read this .off file .KeyError")
    assert isinstance(error.__cause__, KeyError)


# ------------------------------------------------------------------------- atheris

ATHERIS_SUFFIXES = [".off", ".obj", ".ply", ".stl", ".npz", ".off.gz", ".ply.gz", ".stl.gz"]


def atheris_main(argv: list[str]) -> None:
    """Coverage-guided fuzzing of :func:`meshmark.io.load` with atheris (optional).

    ``python tests/test_fuzz.py --atheris [libFuzzer flags] [CORPUS_DIR]``; the first
    byte of an input picks the extension, the rest is the file.  A corpus made of
    the seeds above is written to ``CORPUS_DIR`` (default: a temporary directory)
    when it is empty.  Not part of the test suite.
    """
    import importlib
    import inspect

    import atheris

    # Coverage feedback from the loader only (instrument_all would take minutes on numpy).
    for part in ("reader", "parse", "off", "obj", "ply", "stl", "npz"):
        module = importlib.import_module(f"meshmark.io.{part}")
        for value in list(vars(module).values()):
            functions = [value] if inspect.isfunction(value) else (
                [v for v in vars(value).values() if inspect.isfunction(v)] if inspect.isclass(value) else [])
            for function in functions:
                if function.__module__ == module.__name__:
                    atheris.instrument_func(function)
    workdir = Path(tempfile.mkdtemp(prefix="meshmark-atheris-"))
    corpus = [a for a in argv if not a.startswith("-")]
    if not corpus:
        corpus = [str(workdir / "corpus")]
        argv = [*argv, corpus[0]]
    folder = Path(corpus[0])
    folder.mkdir(parents=True, exist_ok=True)
    if not any(folder.iterdir()):
        for name, content in SEEDS.items():
            suffix = next((s for s in sorted(ATHERIS_SUFFIXES, key=len, reverse=True)
                           if name.endswith(s)), None)
            if suffix is not None:
                prefix = bytes([ATHERIS_SUFFIXES.index(suffix)])
                (folder / name).write_bytes(prefix + content)

    def one_input(data: bytes) -> None:
        if not data:
            return
        path = workdir / ("input" + ATHERIS_SUFFIXES[data[0] % len(ATHERIS_SUFFIXES)])
        path.write_bytes(data[1:])
        try:
            load(path)
        except (MeshFormatError, InvalidMeshError) as exc:
            message = str(exc)
            if "\n" in message or not message.startswith(f"{path}: "):
                raise AssertionError(f"badly formed error message: {message!r}") from exc

    atheris.Setup([sys.argv[0], *argv], one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    if "--atheris" in sys.argv:
        atheris_main([a for a in sys.argv[1:] if a != "--atheris"])
    else:
        print(__doc__)
