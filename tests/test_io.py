"""Tests of meshmark.io: real meshes, bit-exact round trips, every bad input."""

from __future__ import annotations

import gzip
import os
import re
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from meshmark import data as shipped_data
from meshmark.errors import ConfigError, InvalidMeshError, MeshFormatError, MeshmarkError
from meshmark.io import SUPPORTED_READ, SUPPORTED_WRITE, load, save, stl, write
from meshmark.mesh import Mesh


def _write(path: Path, content: bytes | str) -> Path:
    path.write_bytes(content.encode() if isinstance(content, str) else content)
    return path


def _awkward_mesh() -> Mesh:
    """Full-mantissa random doubles plus the values text formats get wrong."""
    rng = np.random.default_rng(20050901)
    vertices = rng.standard_normal((60, 3)) * 10.0 ** rng.uniform(-8, 8, (60, 1))
    specials = [
        1e-300,
        -0.0,
        1 / 3,
        5e-324,
        2.2250738585072014e-308,
        1.7976931348623157e308,
        -2.0 / 3,
        0.1,
        1 + 2**-52,
        123456789.12345679,
        -1e-7,
        6.02214076e23,
    ]
    vertices[:4] = np.reshape(specials, (4, 3))
    order = rng.permutation(60)  # every vertex used, so nothing is dropped on load
    faces = np.stack([order, np.roll(order, 1), np.roll(order, 2)], axis=1)
    return Mesh(vertices, faces, name="awkward")


def _bits(array: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=np.float64).view(np.uint64)


# ------------------------------------------------------------------ real meshes


def _attribution_counts() -> dict[str, tuple[int, int]]:
    """Vertex and face counts of every shipped mesh, as ``ATTRIBUTION.md`` states them."""
    text = (Path(shipped_data.__file__).parent / "ATTRIBUTION.md").read_text()
    counts = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) >= 3 and re.fullmatch(r"[\d,]+ / [\d,]+", cells[2]):
            v, f = (int(x.replace(",", "")) for x in cells[2].split(" / "))
            counts[cells[0]] = (v, f)
    return counts


def test_every_shipped_mesh_loads_with_its_attributed_counts():
    counts = _attribution_counts()
    assert set(counts) == set(shipped_data.names())
    for name, (n_vertices, n_faces) in counts.items():
        mesh = shipped_data.load(name)
        assert (mesh.n_vertices, mesh.n_faces) == (n_vertices, n_faces), name
        assert mesh.referenced().all()


def test_unreferenced_vertices_and_extra_properties_as_in_the_original_bun_zipper(tmp_path):
    """bun_zipper.ply: ascii, confidence and intensity per vertex, vertices that no face uses."""
    header = ("ply\nformat ascii 1.0\ncomment zipper output\nelement vertex 6\nproperty float x\n"
              "property float y\nproperty float z\nproperty float confidence\nproperty float intensity\n"
              "element face 2\nproperty list uchar int vertex_indices\nend_header\n")
    rows = ["-0.0378297 0.12794 0.00447467 0.850855 0.5", "9 9 9 1 1",
            "-0.0447794 0.128887 0.00190497 0.900159 0.5", "-0.0680095 0.151244 0.0371953 0.398443 0.5",
            "-0.00228741 0.13015 0.0232201 0.85268 0.5", "7 7 7 1 1"]
    path = _write(tmp_path / "zipper.ply", header + "\n".join(rows) + "\n3 0 2 3\n3 0 3 4\n")
    kept = load(path, unreferenced="keep")
    assert kept.n_vertices == 6 and kept.vertices[0].tolist() == [-0.0378297, 0.12794, 0.00447467]
    assert "kept 2 unreferenced vertices" in " ".join(kept.notes)
    dropped = load(path)
    assert dropped.n_vertices == 4 and "dropped 2 unreferenced vertices" in " ".join(dropped.notes)
    # dropping keeps the order of the others and renumbers the faces consistently
    assert np.array_equal(dropped.vertices, kept.vertices[kept.referenced()])
    assert np.array_equal(dropped.vertices[dropped.faces], kept.vertices[kept.faces])


def _grid_strips(n: int) -> tuple[np.ndarray, list[list[int]]]:
    """An n×n vertex grid and one triangle strip per row of quads (as a scanner writes them)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    vertices = np.c_[i.ravel(), j.ravel(), np.sin(i.ravel()) * 0.1].astype(np.float64)
    strips = [[v for k in range(n) for v in ((row + 1) * n + k, row * n + k)] for row in range(n - 1)]
    return vertices, strips


def test_triangle_strips_decode_to_a_consistently_wound_surface(tmp_path):
    """Like the Igea scan (one strip of 268,686 triangles): strips joined by restarts and by
    repeated vertices decode to consistently wound triangles, degenerate ones skipped."""
    n = 30
    vertices, strips = _grid_strips(n)
    joined = []
    for strip in strips[:10]:
        joined += [*strip, -1]  # restarts
    for strip in strips[10:]:
        # stitched by repeating the last vertex and the next first one: four degenerate triangles
        joined += strip if joined[-1] == -1 else [joined[-1], strip[0], *strip]
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n * n}\nproperty double x\n"
              "property double y\nproperty double z\nelement tristrips 1\n"
              "property list int int vertex_indices\nend_header\n").encode()
    body = (vertices.astype("<f8").tobytes() + struct.pack("<i", len(joined))
            + np.asarray(joined, "<i4").tobytes())
    mesh = load(_write(tmp_path / "strips.ply", header + body))
    assert mesh.n_faces == 2 * (n - 1) ** 2  # every quad, no degenerate triangle
    assert any("triangle strip" in note and "skipped" in note for note in mesh.notes)
    directed = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
    codes = directed[:, 0] * mesh.n_vertices + directed[:, 1]
    assert np.unique(codes).size == codes.size  # consistently wound: no directed edge twice
    normals = np.cross(*(mesh.vertices[mesh.faces[:, k]] - mesh.vertices[mesh.faces[:, 0]] for k in (1, 2)))
    assert np.all(np.sign(normals[:, 2]) == np.sign(normals[0, 2]))  # all face the same way


def test_shipped_bunny_matches_stanford_original_positions():
    shipped = load(shipped_data.path("bunny"))
    assert (shipped.n_vertices, shipped.n_faces) == (34_834, 69_451)
    assert shipped.vertices[0].tolist() == [-0.092314, -0.132364, -0.018222]
    assert shipped.faces.dtype == np.int64 and shipped.vertices.dtype == np.float64


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize(
    "filename, options",
    [
        ("m.ply", {}),
        ("m.ply", {"binary": False}),
        ("m.off", {}),
        ("m.obj", {}),
        ("m.npz", {}),
        ("m.PLY", {}),
        ("m.off.gz", {}),
        ("m.obj.gz", {}),
        ("m.ply.gz", {"binary": False}),
    ],
)
def test_round_trip_is_bit_exact(tmp_path, filename, options):
    mesh = _awkward_mesh()
    path = tmp_path / filename
    assert save(mesh, path, **options) == []
    again = load(path)
    assert np.array_equal(_bits(again.vertices), _bits(mesh.vertices))  # -0.0 stays -0.0
    assert np.array_equal(again.faces, mesh.faces)
    assert again.notes == ()
    assert sorted(os.listdir(tmp_path)) == [filename]  # no temporary file left


def test_binary_ply_stores_doubles_and_int32_faces(tmp_path):
    mesh = _awkward_mesh()
    path = tmp_path / "m.ply"
    save(mesh, path)
    data = path.read_bytes()
    header, body = data.split(b"end_header\n", 1)
    assert b"format binary_little_endian 1.0" in header
    assert header.count(b"property double") == 3
    assert b"property list uchar int vertex_indices" in header
    assert np.array_equal(np.frombuffer(body[: 60 * 24], "<f8").reshape(60, 3), mesh.vertices)
    assert len(body) == 60 * 24 + mesh.n_faces * 13


@pytest.mark.parametrize(
    "filename, options",
    [("m.stl", {}), ("m.ply", {"float32": True}), ("m.ply", {"float32": True, "binary": False})],
)
def test_lossy_saves_refuse_without_allow_lossy(tmp_path, filename, options):
    mesh = _awkward_mesh().with_vertices(_awkward_mesh().vertices * 1e-300 + 1.0)
    path = tmp_path / filename
    with pytest.raises(MeshFormatError, match="stores float32 coordinates.*allow_lossy=True") as info:
        save(mesh, path, **options)
    assert str(path) in str(info.value)
    assert not path.exists()
    messages = save(mesh, path, allow_lossy=True, **options)
    assert messages and all(str(path) in m for m in messages)
    assert "float32" in messages[0]
    again = load(path)
    expected = mesh.vertices.astype(np.float32).astype(np.float64)
    # Compare corner by corner (STL renumbers vertices in order of first use).
    assert np.array_equal(again.vertices[again.faces], expected[mesh.faces])


def test_lossy_save_refuses_coordinates_beyond_float32(tmp_path):
    mesh = Mesh(np.array([[0.0, 0, 0], [1e300, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    with pytest.raises(MeshFormatError, match="float32 range"):
        save(mesh, tmp_path / "m.stl", allow_lossy=True)
    assert not (tmp_path / "m.stl").exists()


def test_float32_option_is_only_for_ply(tmp_path):
    with pytest.raises(MeshFormatError, match="PLY only"):
        save(_awkward_mesh(), tmp_path / "m.off", float32=True, allow_lossy=True)


def test_stl_reads_binary_and_ascii_merging_only_identical_corners(tmp_path):
    corners = np.array(
        [
            [0, 0, 0],
            [1, 0, 0],
            [0, 1, 0],
            [1, 0, 0],
            [1, 1, 0],
            [0, 1, 0],
            [-0.0, 0, 0],
            [0, 0, 1],
            [1, 0, 0],
        ],
        dtype=np.float32,
    )
    records = np.zeros(3, dtype=stl._STL_RECORD)
    records["corners"] = corners.reshape(3, 3, 3)
    binary = _write(
        tmp_path / "b.stl", b"solid but binary".ljust(80) + struct.pack("<I", 3) + records.tobytes()
    )
    lines = ["solid t"]
    for tri in corners.reshape(3, 3, 3):
        lines += ["facet normal 0 0 1", " outer loop"]
        lines += [f"  vertex {x!r} {y!r} {z!r}" for x, y, z in tri.astype(float).tolist()]
        lines += [" endloop", "endfacet"]
    ascii_path = _write(tmp_path / "a.STL", "\n".join(lines + ["endsolid t"]) + "\n")
    for path in (binary, ascii_path):
        mesh = load(path)
        # 9 corners, 6 distinct bit patterns: -0.0 is not merged with 0.0.
        assert mesh.n_vertices == 6
        assert np.array_equal(
            _bits(mesh.vertices[mesh.faces].reshape(-1, 3)), _bits(corners.astype(np.float64))
        )
        assert mesh.faces.tolist() == [[0, 1, 2], [1, 3, 2], [4, 5, 1]]
        assert any("merged 9 corners" in note for note in mesh.notes)


# ------------------------------------------------------------------ OFF / OBJ syntax


def test_off_variants_header_counts_comments_colours_crlf(tmp_path):
    off = _write(
        tmp_path / "a.off",
        "OFF 4 2 0\n# comment\n0 0 0\n1 0 0 # trailing\n\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n",
    )
    coff = _write(
        tmp_path / "b.off",
        "COFF\r\n4 2 5\r\n0 0 0 255 0 0 255\r\n1 0 0 0 255 0\r\n"
        "0 1 0 0 0 255 255\r\n1 1 0 9 9 9\r\n3 0 1 2 0.5 0.5 0.5\r\n3 1 3 2\r\n",
    )
    noff = _write(
        tmp_path / "c.off",
        "NOFF\n4 2 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n"
        "1 1 0 0 0 1\n3 0 1 2 255 0 0\n3 1 3 2 0 255 0\n",
    )
    mixed = _write(
        tmp_path / "d.off",
        "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2 255 0 0\n4 1 3 2 0 9 9 9\n",
    )
    mesh = load(mixed)  # integer colours after polygons of different sizes
    assert mesh.faces.tolist() == [[0, 1, 2], [1, 3, 2], [1, 2, 0]]
    for path in (off, coff, noff):
        mesh = load(path)
        assert mesh.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
        assert mesh.faces.tolist() == [[0, 1, 2], [1, 3, 2]]


def test_obj_corner_forms_negative_indices_and_ignored_statements(tmp_path):
    text = (
        "# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 0 1 0 0.5 0.5 0.5\n"
        "vt 0 0\nvt 1 0\nvn 0 0 1\ng group\nusemtl red\ns off\n"
        "f 1/1 2/2/1 3//1\n"
        "v 1 1 0\n"
        "f -3 -1 -2\n"  # relative to the 4 vertices defined so far: 2 4 3
        "l 1 2\n"
        "f 1 -2 3/1/1\n"  # mixed: -2 -> vertex 3
    )
    mesh = load(_write(tmp_path / "m.obj", text))
    assert mesh.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    assert mesh.faces.tolist() == [[0, 1, 2], [1, 3, 2], [0, 2, 2]]


def test_obj_indented_and_continued_statements(tmp_path):
    text = "  v 0 0 0\n\tv 1 0 \\\n 0\nv 0 1 0\n   f 1 2 3\n"
    mesh = load(_write(tmp_path / "i.obj", text))
    assert mesh.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    assert mesh.faces.tolist() == [[0, 1, 2]]


def test_quads_and_polygons_are_fan_triangulated_with_a_note(tmp_path):
    square = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 0 0\n2 1 0\n1.5 2 0\n"
    off = _write(tmp_path / "q.off", "OFF\n7 3 0\n" + square + "4 0 1 2 3\n5 1 4 5 6 2\n3 0 2 3\n")
    obj = _write(
        tmp_path / "q.obj",
        "".join(f"v {row}\n" for row in square.splitlines()) + "f 1 2 3 4\nf 2 5 6 7 3\nf 1 3 4\n",
    )
    for path in (off, obj):
        mesh = load(path)
        assert mesh.faces.tolist() == [
            [0, 1, 2],
            [0, 2, 3],
            [1, 4, 5],
            [1, 5, 6],
            [1, 6, 2],
            [0, 2, 3],
        ]
        assert any(
            "triangulated 1 quads and 1 polygons with 5 corners by fans" in note
            for note in mesh.notes
        )
    quads_only = load(
        _write(tmp_path / "only.off", "OFF\n4 1 0\n" + square.split("2 0 0")[0] + "4 0 1 2 3\n")
    )
    assert quads_only.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert "triangulated 1 quads by fans" in quads_only.notes[0]


def test_unreferenced_vertices_drop_keeps_order_and_remaps(tmp_path):
    path = _write(
        tmp_path / "u.off",
        "OFF\n6 2 0\n9 9 9\n0 0 0\n8 8 8\n1 0 0\n0 1 0\n7 7 7\n3 1 3 4\n3 4 3 1\n",
    )
    dropped = load(path)
    assert dropped.vertices.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    assert dropped.faces.tolist() == [[0, 1, 2], [2, 1, 0]]
    assert "dropped 3 unreferenced vertices" in dropped.notes[0]
    kept = load(path, unreferenced="keep")
    assert kept.n_vertices == 6 and kept.faces.tolist() == [[1, 3, 4], [4, 3, 1]]
    assert "kept 3 unreferenced vertices" in kept.notes[0]
    with pytest.raises(ConfigError):
        load(path, unreferenced="merge")


def test_point_cloud_keeps_its_vertices(tmp_path):
    mesh = load(_write(tmp_path / "p.obj", "v 0 0 0\nv 1 2 3\n"))
    assert mesh.n_vertices == 2 and mesh.n_faces == 0
    assert "point cloud" in mesh.notes[0]


# ------------------------------------------------------------------ PLY details


_STRIP_VERTICES = [[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0], [2, 0, 0], [2, 1, 0]]
# Record 1 has a -1 restart and a degenerate tail (5 5 4); record 2 is its own strip.
_STRIP_RECORDS = [[0, 1, 2, 3, -1, 2, 3, 4, 5, 5, 4], [3, 5, 4]]
_STRIP_TRIANGLES = [[0, 1, 2], [2, 1, 3], [2, 3, 4], [4, 3, 5], [3, 5, 4]]


def _strip_ply(fmt: str) -> bytes:
    header = (
        f"ply\nformat {fmt} 1.0\nelement vertex 6\nproperty float x\nproperty float y\n"
        "property float z\nelement tristrips 2\nproperty list int int vertex_indices\n"
        "end_header\n"
    ).encode()
    if fmt == "ascii":
        body = "".join(" ".join(map(str, v)) + "\n" for v in _STRIP_VERTICES)
        body += "".join(f"{len(r)} " + " ".join(map(str, r)) + "\n" for r in _STRIP_RECORDS)
        return header + body.encode()
    body = np.asarray(_STRIP_VERTICES, "<f4").tobytes()
    for record in _STRIP_RECORDS:
        body += np.asarray([len(record), *record], "<i4").tobytes()
    return header + body


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
def test_tristrips_restart_alternating_winding_and_degenerates(tmp_path, fmt):
    mesh = load(_write(tmp_path / "s.ply", _strip_ply(fmt)))
    assert mesh.faces.tolist() == _STRIP_TRIANGLES
    corners = mesh.vertices[mesh.faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    assert np.all(normals[:, 2] < 0)  # one winding across the whole (planar) strip
    assert any("skipped 2 degenerate" in note for note in mesh.notes)


def test_tristrips_with_unsigned_indices_restart_at_the_type_maximum(tmp_path):
    header = _strip_ply("binary_little_endian").split(b"end_header\n")[0]
    header = header.replace(b"list int int", b"list uchar uint") + b"end_header\n"
    body = np.asarray(_STRIP_VERTICES, "<f4").tobytes()
    for record in _STRIP_RECORDS:
        body += bytes([len(record)]) + np.asarray(record, "<i4").astype("<u4").tobytes()
    mesh = load(_write(tmp_path / "u.ply", header + body))
    assert mesh.faces.tolist() == _STRIP_TRIANGLES


def test_big_endian_ply_with_mixed_types_and_extra_properties(tmp_path):
    header = (
        b"ply\nformat binary_big_endian 1.0\ncomment made by hand\nelement vertex 3\n"
        b"property float x\nproperty double y\nproperty int z\nproperty uchar confidence\n"
        b"element face 1\nproperty list uchar uint vertex_indices\nend_header\n"
    )
    rows = [(0.5, 1 / 3, -7, 200), (1.25, 2.0**-40, 3, 1), (-2.0, -0.0, 0, 0)]
    body = b"".join(struct.pack(">fdiB", *row) for row in rows)
    body += struct.pack(">BIII", 3, 2, 0, 1)
    mesh = load(_write(tmp_path / "be.ply", header + body))
    assert np.array_equal(
        _bits(mesh.vertices),
        _bits(np.array([[0.5, 1 / 3, -7], [1.25, 2.0**-40, 3], [-2, -0.0, 0]])),
    )
    assert mesh.faces.tolist() == [[2, 0, 1]]


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_skips_unknown_element_with_lists_before_faces(tmp_path, fmt):
    header = (
        f"ply\nformat {fmt} 1.0\nelement vertex 4\nproperty short x\nproperty short y\n"
        "property short z\nelement material 2\nproperty list uchar int ids\n"
        "property float weight\nelement face 3\nproperty list ushort uint vertex_index\n"
        "property uchar flags\nend_header\n"
    ).encode()
    vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    materials = [([7, 8], 0.5), ([1, 2, 3], 2.0)]
    faces = [[0, 1, 2], [1, 3, 2, 0], [3, 1, 0]]  # lengths vary: the general path
    if fmt == "ascii":
        text = "".join(" ".join(map(str, v)) + "\n" for v in vertices)
        text += "".join(f"{len(ids)} {' '.join(map(str, ids))} {w}\n" for ids, w in materials)
        text += "".join(f"{len(f)} {' '.join(map(str, f))} 1\n" for f in faces)
        body = text.encode()
    else:
        e = "<" if fmt.endswith("little_endian") else ">"
        body = b"".join(struct.pack(e + "hhh", *v) for v in vertices)
        body += b"".join(
            struct.pack(f"{e}B{len(ids)}if", len(ids), *ids, w) for ids, w in materials
        )
        body += b"".join(struct.pack(f"{e}H{len(f)}IB", len(f), *f, 1) for f in faces)
    mesh = load(_write(tmp_path / "x.ply", header + body))
    assert mesh.vertices.tolist() == vertices
    assert mesh.faces.tolist() == [[0, 1, 2], [1, 3, 2], [1, 2, 0], [3, 1, 0]]
    assert any("ignored PLY elements: material (2)" in note for note in mesh.notes)
    assert any("triangulated 1 quads" in note for note in mesh.notes)


def test_ply_crlf_header_and_trailing_unknown_element(tmp_path):
    text = (
        "ply\r\nformat ascii 1.0\r\nelement vertex 3\r\nproperty double x\r\n"
        "property double y\r\nproperty double z\r\nelement face 1\r\n"
        "property list uchar int vertex_indices\r\nelement edge 1\r\nproperty int a\r\n"
        "property int b\r\nend_header\r\n0 0 0\r\n1 0 0\r\n0 1 0\r\n3 0 1 2\r\n0 1\r\n"
    )
    mesh = load(_write(tmp_path / "c.ply", text))
    assert mesh.faces.tolist() == [[0, 1, 2]]


# ------------------------------------------------------------------ bad inputs

_TRI_OFF = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
_PLY_HEAD = (
    "ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\n"
    "property float z\nelement face {nf}\nproperty list uchar int vertex_indices\n"
    "end_header\n"
)

BAD_FILES = [
    ("empty.off", b"", MeshFormatError, "empty"),
    ("empty.ply", b"", MeshFormatError, "empty"),
    ("empty.npz", b"", MeshFormatError, "empty"),
    ("garbage.off", b"hello world\nthis is not a mesh\n", MeshFormatError, "not an OFF file"),
    ("junk.ply", bytes(range(256)) * 4, MeshFormatError, "not a PLY file"),
    ("junk.obj", b"v\x00\x01\x02" * 50, MeshFormatError, "binary data"),
    ("text.obj", b"just some words\nno vertices here\n", MeshFormatError, "no vertex"),
    ("junk.stl", b"\x00\x01\x02", MeshFormatError, "too short"),
    ("junk.npz", b"PK\x03\x04 definitely not a zip", MeshFormatError, "not a valid .npz"),
    ("junk.off.gz", b"not gzip data at all", MeshFormatError, "not a valid gzip"),
    (
        "latin.off",
        "OFF\n3 1 0\n0 0 0\n1 0 0\n0 \xe9 0\n3 0 1 2\n".encode("latin-1"),
        MeshFormatError,
        "vertex 2 \\(line 5\\)",
    ),
    (
        "short_vertices.off",
        b"OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n",
        MeshFormatError,
        "after 3 of the 4 vertices",
    ),
    (
        "claims_faces.off",
        b"OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
        MeshFormatError,
        "after 1 of the 2 faces",
    ),
    (
        "no_faces_at_all.off",
        b"OFF\n3 5 0\n0 0 0\n1 0 0\n0 1 0\n",
        MeshFormatError,
        "after 0 of the 5 faces",
    ),
    (
        "nan.off",
        b"OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n",
        InvalidMeshError,
        "NaN or infinite.*vertex 1",
    ),
    ("inf.obj", b"v 0 0 0\nv 1 inf 0\nv 0 1 0\nf 1 2 3\n", InvalidMeshError, "NaN or infinite"),
    (
        "range.off",
        b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
        InvalidMeshError,
        "refers to vertex 3",
    ),
    (
        "negative_index.off",
        b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n",
        InvalidMeshError,
        "refers to vertex -1",
    ),
    ("range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", InvalidMeshError, "refers to vertex 4"),
    (
        "relative_range.obj",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n",
        InvalidMeshError,
        "refers to vertex -4",
    ),
    ("zero.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", MeshFormatError, "index 0"),
    (
        "float_index.off",
        b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 1.5\n",
        MeshFormatError,
        "'1.5' is not an integer",
    ),
    (
        "word_index.obj",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n",
        MeshFormatError,
        "'x' is not an integer",
    ),
    (
        "two_corners.off",
        b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
        MeshFormatError,
        "face 0 \\(line 6\\) has 2 vertices",
    ),
    (
        "two_corners.obj",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
        MeshFormatError,
        "face 1 \\(line 4\\) has 2 vertices",
    ),
    (
        "too_few_listed.off",
        b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n",
        MeshFormatError,
        "says 4 corners but lists 3",
    ),
    (
        "two_coords.off",
        b"OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n",
        MeshFormatError,
        "has 2 coordinates",
    ),
    (
        "word_coord.obj",
        b"v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n",
        MeshFormatError,
        "'zero' is not a number",
    ),
    ("negative_count.off", b"OFF\n-3 1 0\n0 0 0\n", MeshFormatError, "negative"),
    ("absurd_count.off", b"OFF\n999999999999 1 0\n0 0 0\n", MeshFormatError, "max_vertices"),
    ("nonint_count.off", b"OFF\n3.5 1 0\n0 0 0\n", MeshFormatError, "'3.5' is not an integer"),
    ("4d.off", b"4OFF\n1 0 0\n0 0 0 0\n", MeshFormatError, "not supported"),
    ("binary.off", b"OFF BINARY\n", MeshFormatError, "binary OFF"),
    ("noheader.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n", MeshFormatError, "end_header"),
    (
        "badtype.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n",
        MeshFormatError,
        "unknown PLY type",
    ),
    (
        "noformat.ply",
        b"ply\nelement vertex 1\nproperty float x\nend_header\n0\n",
        MeshFormatError,
        "no 'format'",
    ),
    (
        "badformat.ply",
        b"ply\nformat binary_middle_endian 1.0\nend_header\n",
        MeshFormatError,
        "unknown format",
    ),
    (
        "noxyz.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
        b"property float y\nend_header\n0 0\n",
        MeshFormatError,
        "x, y and z",
    ),
    (
        "novertex.ply",
        b"ply\nformat ascii 1.0\nelement face 0\n"
        b"property list uchar int vertex_indices\nend_header\n",
        MeshFormatError,
        "no 'vertex' element",
    ),
    (
        "noindices.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
        b"property float y\nproperty float z\nelement face 1\nproperty int a\nend_header\n"
        b"0 0 0\n1\n",
        MeshFormatError,
        "vertex_indices",
    ),
    (
        "negative_element.ply",
        b"ply\nformat ascii 1.0\nelement vertex -5\nend_header\n",
        MeshFormatError,
        "negative element count",
    ),
    (
        "truncated_ascii.ply",
        (_PLY_HEAD.format(fmt="ascii", nv=3, nf=2) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").encode(),
        MeshFormatError,
        "truncated",
    ),
    (
        "truncated_vertices.ply",
        (_PLY_HEAD.format(fmt="ascii", nv=30, nf=0) + "0 0 0\n1 0 0\n0 1 0\n" * 5).encode(),
        MeshFormatError,
        "truncated",
    ),
    (
        "truncated_binary.ply",
        _PLY_HEAD.format(fmt="binary_little_endian", nv=3, nf=1).encode()
        + np.zeros(9, "<f4").tobytes()
        + b"\x03"
        + np.arange(2, dtype="<i4").tobytes(),
        MeshFormatError,
        "truncated",
    ),
    (
        "range_binary.ply",
        _PLY_HEAD.format(fmt="binary_little_endian", nv=3, nf=1).encode()
        + np.zeros(9, "<f4").tobytes()
        + b"\x03"
        + np.array([0, 1, 3], "<i4").tobytes(),
        InvalidMeshError,
        "refers to vertex 3",
    ),
    (
        "float_index.ply",
        (_PLY_HEAD.format(fmt="ascii", nv=3, nf=1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 1.5\n").encode(),
        MeshFormatError,
        "non-integer",
    ),
    (
        "bad_strip.ply",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
        b"property float y\nproperty float z\nelement tristrips 1\n"
        b"property list int int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 -2\n",
        InvalidMeshError,
        "strip refers to vertex -2",
    ),
    (
        "short.stl",
        b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n",
        MeshFormatError,
        "exactly 3",
    ),
    (
        "truncated_binary.stl",
        b"\x00" * 80 + struct.pack("<I", 10) + b"\x00" * 100,
        MeshFormatError,
        "truncated",
    ),
    ("missing_arrays.npz", None, MeshFormatError, "lacks vertices and faces"),
    ("polygon_too_small.npz", None, MeshFormatError, "has 2 vertices"),
]


def _npz_bytes(tmp_path: Path, name: str) -> bytes:
    target = tmp_path / ("made_" + name)
    if name == "missing_arrays.npz":
        np.savez(target, points=np.zeros((3, 3)))
    else:
        np.savez(target, vertices=np.eye(3), faces=np.array([[0, 1]]))
    return target.read_bytes()


@pytest.mark.parametrize(
    "filename, content, kind, reason", BAD_FILES, ids=[b[0] for b in BAD_FILES]
)
def test_bad_files_raise_one_line_errors_naming_the_file(tmp_path, filename, content, kind, reason):
    if content is None:
        content = _npz_bytes(tmp_path, filename)
    path = _write(tmp_path / filename, content)
    with pytest.raises(kind) as info:
        load(path)
    message = str(info.value)
    assert message.startswith(str(path) + ": ")
    assert "\n" not in message
    assert re.search(reason, message), message


def test_face_errors_name_the_line(tmp_path):
    path = _write(
        tmp_path / "f.off", "OFF\n# one comment\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n\n3 0 1 2\n2 0 1\n"
    )
    with pytest.raises(MeshFormatError, match=r"face 1 \(line 9\) has 2 vertices"):
        load(path)
    path = _write(tmp_path / "f.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 z\n")
    with pytest.raises(MeshFormatError, match=r"face 2 \(line 5\).*'z' is not an integer"):
        load(path)


def test_missing_file_directory_and_unknown_extension(tmp_path):
    with pytest.raises(MeshFormatError, match="no such file") as info:
        load(tmp_path / "absent.ply")
    assert str(tmp_path / "absent.ply") in str(info.value)
    folder = tmp_path / "folder.off"
    folder.mkdir()
    with pytest.raises(MeshFormatError, match="directory"):
        load(folder)
    other = _write(tmp_path / "mesh.xyz", _TRI_OFF)
    with pytest.raises(MeshFormatError) as info:
        load(other)
    assert str(other) in str(info.value)
    for ext in SUPPORTED_READ:
        assert ext in str(info.value)
    with pytest.raises(MeshFormatError, match=".ply"):
        load(_write(tmp_path / "noext", _TRI_OFF))


def test_huge_header_fails_fast_without_allocating(tmp_path):
    header = _PLY_HEAD.format(fmt="binary_little_endian", nv=10**12, nf=10**12)
    path = _write(tmp_path / "huge.ply", header.encode() + b"\x00" * 64)
    start = time.perf_counter()
    with pytest.raises(MeshFormatError, match="max_vertices") as info:
        load(path)
    assert str(path) in str(info.value)
    # Even with the limits raised, the file size gives it away.
    with pytest.raises(MeshFormatError, match="truncated or corrupt"):
        load(path, max_vertices=10**13, max_faces=10**13)
    ascii_path = _write(
        tmp_path / "huge_ascii.ply", _PLY_HEAD.format(fmt="ascii", nv=10**12, nf=1) + "0 0 0\n"
    )
    with pytest.raises(MeshFormatError, match="truncated or corrupt"):
        load(ascii_path, max_vertices=10**13)
    off = _write(tmp_path / "huge.off", "OFF\n1000000000 2000000000 0\n0 0 0\n")
    with pytest.raises(MeshFormatError, match="truncated or corrupt"):
        load(off, max_vertices=10**10, max_faces=10**10)
    strip = _write(
        tmp_path / "huge_list.ply",
        b"ply\nformat binary_little_endian 1.0\n"
        b"element vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
        b"element tristrips 1\nproperty list int int vertex_indices\nend_header\n"
        + struct.pack("<i", 2**31 - 1)
        + b"\x00" * 16,
    )
    with pytest.raises(MeshFormatError, match="truncated"):
        load(strip)
    assert time.perf_counter() - start < 2.0


def test_limits_are_enforced_on_real_sizes(tmp_path):
    path = _write(tmp_path / "m.off", _TRI_OFF)
    with pytest.raises(MeshFormatError, match="max_vertices=2"):
        load(path, max_vertices=2)
    with pytest.raises(MeshFormatError, match="max_faces=0"):
        load(_write(tmp_path / "m.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), max_faces=0)
    with pytest.raises(MeshFormatError, match="max_bytes=10"):
        load(path, max_bytes=10)
    packed = tmp_path / "m.off.gz"
    packed.write_bytes(gzip.compress(_TRI_OFF.encode() * 10))
    with pytest.raises(MeshFormatError, match="decompresses to more than max_bytes"):
        load(packed, max_bytes=100)


def _valid_samples(tmp_path: Path) -> dict[str, bytes]:
    mesh = Mesh(
        np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5]]), np.array([[0, 1, 2], [1, 3, 2]])
    )
    samples = {}
    for filename, options in [
        ("s.ply", {}),
        ("a.ply", {"binary": False}),
        ("s.off", {}),
        ("s.obj", {}),
        ("s.stl", {"allow_lossy": True}),
    ]:
        save(mesh, tmp_path / filename, **options)
        samples[filename] = (tmp_path / filename).read_bytes()
    samples["strip.ply"] = _strip_ply("binary_little_endian")
    return samples


def test_corrupted_files_never_raise_raw_python_errors(tmp_path):
    rng = np.random.default_rng(7)
    for filename, data in _valid_samples(tmp_path).items():
        variants = [data[:cut] for cut in range(1, len(data), max(1, len(data) // 30))]
        for _ in range(25):
            corrupt = bytearray(data)
            for position in rng.integers(0, len(data), rng.integers(1, 4)):
                corrupt[position] = int(rng.integers(0, 256))
            variants.append(bytes(corrupt))
        target = tmp_path / ("fuzz_" + filename)
        for variant in variants:
            target.write_bytes(variant)
            try:
                mesh = load(target)
            except MeshmarkError as exc:
                assert str(exc).startswith(str(target)) and "\n" not in str(exc)
            else:
                assert isinstance(mesh, Mesh)


# ------------------------------------------------------------------ save errors / atomicity


def test_save_refuses_directories_missing_parents_and_unknown_formats(tmp_path):
    mesh = _awkward_mesh()
    folder = tmp_path / "out.ply"
    folder.mkdir()
    with pytest.raises(MeshFormatError, match="is a directory"):
        save(mesh, folder)
    missing = tmp_path / "no" / "such" / "m.ply"
    with pytest.raises(MeshFormatError, match="does not exist"):
        save(mesh, missing)
    assert not (tmp_path / "no").exists()
    with pytest.raises(MeshFormatError) as info:
        save(mesh, tmp_path / "m.vtk")
    for ext in SUPPORTED_WRITE:
        assert ext in str(info.value)
    assert sorted(os.listdir(tmp_path)) == ["out.ply"]


@pytest.mark.parametrize(
    "filename, writer",
    [("m.off", "_write_off"), ("m.ply", "_write_ply"), ("m.obj.gz", "_write_obj")],
)
def test_failed_write_leaves_no_file_and_keeps_the_old_one(tmp_path, monkeypatch, filename, writer):
    def half_then_fail(fh, *args):
        fh.write(b"OFF\n3 1 0\n0 0")  # some bytes really reach the temporary file
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(write, writer, half_then_fail)
    target = tmp_path / filename
    with pytest.raises(MeshFormatError, match="No space left") as info:
        save(_awkward_mesh(), target)
    assert str(target) in str(info.value)
    assert os.listdir(tmp_path) == []
    target.write_bytes(b"previous content")
    with pytest.raises(MeshFormatError):
        save(_awkward_mesh(), target)
    assert target.read_bytes() == b"previous content"
    assert os.listdir(tmp_path) == [filename]


def test_save_rejects_non_mesh(tmp_path):
    with pytest.raises(InvalidMeshError):
        save((np.eye(3), np.array([[0, 1, 2]])), tmp_path / "m.ply")


def test_npz_polygons_and_dtypes(tmp_path):
    path = tmp_path / "q.npz"
    np.savez(
        path,
        vertices=np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32),
        faces=np.array([[0, 1, 2, 3]], np.uint16),
    )
    mesh = load(path)
    assert mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert any("float32" in note for note in mesh.notes)
    np.savez(path, vertices=np.eye(3), faces=np.array([[0, 1, 2.5]]))
    with pytest.raises(MeshFormatError, match="non-integer"):
        load(path)
    np.savez(path, vertices=np.eye(3), faces=np.array([["a", "b", "c"]]))
    with pytest.raises(MeshFormatError, match="not numbers"):
        load(path)
