"""Embedding changes vertex positions and nothing else: what a file holds besides positions and
triangles passes through ``meshmark embed`` (OBJ, PLY, OFF, glTF/GLB), normals are turned with the
surface or kept, and the watermark is detected in what was written."""

from __future__ import annotations

import json
import struct
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import meshmark
from experiments.cli import main
from meshmark import data
from meshmark.errors import MeshFormatError, MissingExtraError
from meshmark.io import load, save
from meshmark.mesh import Mesh

KEY = "passthrough-test-key-2026-Qx7"


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def _unit_normals(mesh: Mesh) -> np.ndarray:
    corners = mesh.vertices[mesh.faces]
    per_face = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = np.zeros_like(mesh.vertices)
    for k in range(3):
        np.add.at(normals, mesh.faces[:, k], per_face)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)


def _polygon_normals(vertices: np.ndarray, polygons: list[tuple[int, ...]]) -> np.ndarray:
    """At every vertex, the unit sum of the area-weighted normals of the polygons that use it."""
    normals = np.zeros_like(vertices)
    for polygon in polygons:
        p = vertices[list(polygon)]
        area = sum(np.cross(p[j] - p[0], p[j + 1] - p[0]) for j in range(1, len(polygon) - 1))
        normals[list(polygon)] += area
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def _obj_polygons(path) -> list[tuple[int, ...]]:
    return [tuple(int(c.split("/")[0]) - 1 for c in line.split()[1:])
            for line in Path(path).read_text().splitlines() if line.startswith("f ")]


def _quads(faces: np.ndarray) -> list[tuple[int, ...]]:
    """Pairs of triangles that share an edge, as quads; the rest stay triangles."""
    by_edge: dict[tuple[int, int], list[int]] = {}
    for t, (a, b, c) in enumerate(faces.tolist()):
        for u, v in ((a, b), (b, c), (c, a)):
            by_edge.setdefault((min(u, v), max(u, v)), []).append(t)
    used, polygons = set(), []
    for t, (a, b, c) in enumerate(faces.tolist()):
        if t in used:
            continue
        used.add(t)
        for u, v, w in ((a, b, c), (b, c, a), (c, a, b)):
            other = next((s for s in by_edge[(min(u, v), max(u, v))] if s not in used), None)
            if other is not None:
                d = next(x for x in faces[other].tolist() if x not in (u, v))
                used.add(other)
                polygons.append((w, u, d, v))  # the quad across edge (u, v)
                break
        else:
            polygons.append((a, b, c))
    return polygons


@pytest.fixture(scope="module")
def textured_obj(tmp_path_factory) -> str:
    """The small Bunny as an asset: UVs, normals, two materials, groups, quads and comments."""
    mesh = data.load("bunny-small")
    polygons = _quads(mesh.faces)
    normals = _polygon_normals(mesh.vertices, polygons)  # the geometric normals, as an exporter writes them
    uv = (mesh.vertices[:, :2] - mesh.vertices[:, :2].min(axis=0)) / np.ptp(mesh.vertices[:, :2], axis=0)
    lines = ["# an asset as a modeller writes it", "mtllib bunny.mtl", "o bunny"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in mesh.vertices.tolist()]
    lines += [f"vt {u:.5f} {v:.5f}" for u, v in uv.tolist()]
    lines += [f"vn {x!r} {y!r} {z!r}" for x, y, z in normals.tolist()]
    half = len(polygons) // 2
    lines += ["g body", "usemtl fur", "s 1"]
    for k, polygon in enumerate(polygons):
        if k == half:
            lines += ["g ears", "usemtl pink", "s off"]
        lines.append("f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in polygon))
    path = tmp_path_factory.mktemp("obj") / "bunny.obj"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def _differing(a: list[str], b: list[str]) -> set[str]:
    assert len(a) == len(b)
    return {x.split()[0] for x, y in zip(a, b, strict=True) if x != y}


def test_an_obj_asset_passes_through_embed_with_only_positions_changed(textured_obj, tmp_path, capsys):
    source = load(textured_obj)
    assert any("faces as given" in k for k in source.source.kept) and any("quads" in n for n in source.notes)
    kept_normals = tmp_path / "kept.obj"
    status, out, err = _cli(capsys, "embed", textured_obj, str(kept_normals), "--key", KEY, "--keep-normals")
    assert status == 0, err
    assert "kept from" in out and "texture coordinates (vt)" in out and "normals: written as read" in out
    before = Path(textured_obj).read_text().splitlines()
    after = kept_normals.read_text().splitlines()
    assert _differing(before, after) == {"v"}  # every vt, vn, mtllib, usemtl, o, g, s, f and comment as given
    assert sum(x != y for x, y in zip(before, after, strict=True)) > 100
    status, out, _ = _cli(capsys, "detect", str(kept_normals), "--key", KEY)
    assert status == 0 and out.startswith("marked: ")


def test_an_obj_asset_normals_are_turned_with_the_surface_by_default(textured_obj, tmp_path, capsys):
    turned = tmp_path / "turned.obj"
    status, out, err = _cli(capsys, "embed", textured_obj, str(turned), "--key", KEY, "--json")
    assert status == 0, err
    written = json.loads(out)["written"]
    assert written["normals"] == "turned" and written["normals_turned"] > 100
    before = Path(textured_obj).read_text().splitlines()
    after = turned.read_text().splitlines()
    assert _differing(before, after) == {"v", "vn"}
    normals = np.array([line.split()[1:] for line in after if line.startswith("vn ")], dtype=float)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-4)
    old = np.array([line.split()[1:] for line in before if line.startswith("vn ")], dtype=float)
    changed = np.any(normals != old, axis=1)
    marked = load(turned)
    # the input's normals were the surface's: turned with it, they are the new surface's (to float32)
    surface = _polygon_normals(marked.vertices, _obj_polygons(turned))
    assert changed.sum() > 100 and np.allclose(normals, surface, atol=1e-6)
    assert meshmark.detect(marked, key=KEY).detected


PLY_VERTEX = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
                       ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1"), ("confidence", "<f4"),
                       ("label", "<i4")])
PLY_FACE = np.dtype([("n", "u1"), ("vertex_indices", "<i4", (3,)), ("region", "<u2")])


def _ply_header(n_vertices: int, n_faces: int, encoding: str = "binary_little_endian") -> bytes:
    lines = ["ply", f"format {encoding} 1.0", "comment scanned by a test rig", "obj_info rig 7",
             f"element vertex {n_vertices}"]
    lines += [f"property {'double' if n in 'xyz' else 'float' if PLY_VERTEX[n].kind == 'f' else 'uchar' if PLY_VERTEX[n].itemsize == 1 else 'int'} {n}"  # noqa: E501
              for n in PLY_VERTEX.names]
    lines += [f"element face {n_faces}", "property list uchar int vertex_indices", "property ushort region",
              "element camera 1", "property double focal", "end_header"]
    return ("\n".join(lines) + "\n").encode()


@pytest.fixture(scope="module")
def coloured_ply(tmp_path_factory) -> str:
    mesh = data.load("bunny-small")
    rng = np.random.default_rng(7)
    table = np.zeros(mesh.n_vertices, PLY_VERTEX)
    for axis, name in enumerate("xyz"):
        table[name] = mesh.vertices[:, axis]
    for axis, name in enumerate(("nx", "ny", "nz")):
        table[name] = _unit_normals(mesh)[:, axis]
    for name in ("red", "green", "blue", "alpha"):
        table[name] = rng.integers(0, 256, mesh.n_vertices)
    table["confidence"] = rng.random(mesh.n_vertices)
    table["label"] = rng.integers(-5, 5, mesh.n_vertices)
    faces = np.zeros(mesh.n_faces, PLY_FACE)
    faces["n"], faces["vertex_indices"], faces["region"] = 3, mesh.faces, np.arange(mesh.n_faces) % 9
    path = tmp_path_factory.mktemp("ply") / "scan.ply"
    path.write_bytes(_ply_header(mesh.n_vertices, mesh.n_faces) + table.tobytes() + faces.tobytes()
                     + struct.pack("<d", 0.031))
    return str(path)


def _ply_tables(path) -> tuple[bytes, np.ndarray, np.ndarray, bytes]:
    content = Path(path).read_bytes()
    header, body = content.split(b"end_header\n", 1)
    n = int(header.split(b"element vertex ")[1].split()[0])
    vertices = np.frombuffer(body, PLY_VERTEX, n)
    faces = np.frombuffer(body, PLY_FACE, (len(body) - n * PLY_VERTEX.itemsize - 8) // PLY_FACE.itemsize,
                          n * PLY_VERTEX.itemsize)
    return header, vertices, faces, body[-8:]


@pytest.mark.parametrize("keep", [True, False], ids=["keep-normals", "turn-normals"])
def test_a_ply_scan_passes_through_embed_property_by_property(coloured_ply, tmp_path, capsys, keep):
    out = tmp_path / "marked.ply"
    status, _, err = _cli(capsys, "embed", coloured_ply, str(out), "--key", KEY, *(["--keep-normals"] * keep))
    assert status == 0, err
    header, before, faces_before, tail = _ply_tables(coloured_ply)
    header_after, after, faces_after, tail_after = _ply_tables(out)
    assert header_after == header and tail_after == tail  # comments, obj_info, the camera element
    assert np.array_equal(faces_after, faces_before)  # vertex_indices and region of every face
    normals = ("nx", "ny", "nz")
    for name in PLY_VERTEX.names:
        same = np.array_equal(after[name], before[name])
        if name in "xyz":
            assert not same
        elif name in normals:
            assert same == keep, name
        else:
            assert same, name
    if not keep:  # the input's normals were the geometric ones: they still are, to float32
        turned = np.column_stack([after[n] for n in normals]).astype(float)
        expected = _unit_normals(load(out))
        moved = np.any(turned != np.column_stack([before[n] for n in normals]), axis=1)
        assert moved.sum() > 100
        assert np.allclose(turned[moved], expected[moved], atol=2e-6)
    status, text, _ = _cli(capsys, "detect", str(out), "--key", KEY)
    assert status == 0 and text.startswith("marked: ")


def test_an_ascii_ply_with_float_positions_is_widened_to_double_and_keeps_its_tokens(tmp_path):
    mesh = data.load("bunny-small")
    rows = [f"{x:.6g} {y:.6g} {z:.6g} {k % 256} 0.5" for k, (x, y, z) in enumerate(mesh.vertices.tolist())]
    head = (f"ply\nformat ascii 1.0\nelement vertex {mesh.n_vertices}\nproperty float x\nproperty float y\n"
            "property float z\nproperty uchar grey\nproperty float q\n"
            f"element face {mesh.n_faces}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = [f"3 {a} {b} {c}" for a, b, c in mesh.faces.tolist()]
    path = tmp_path / "a.ply"
    path.write_text(head + "\n".join(rows + faces) + "\n")
    marked, _ = meshmark.embed(load(path), key=KEY)
    assert save(marked, tmp_path / "b.ply") == []
    text = (tmp_path / "b.ply").read_text()
    assert "property double x" in text and "property float q" in text and "format ascii" in text
    lines_before, lines_after = path.read_text().splitlines(), text.splitlines()
    body = slice(lines_before.index("end_header") + 1, None)
    for a, b in zip(lines_before[body], lines_after[body], strict=True):
        assert a.split()[3:] == b.split()[3:] if len(a.split()) == 5 else a == b
    assert np.array_equal(load(tmp_path / "b.ply").vertices, marked.vertices)


def test_off_colours_and_polygons_pass_through(tmp_path):
    mesh = data.load("bunny-small")
    lines = ["COFF", "# coloured", f"{mesh.n_vertices} {mesh.n_faces} 0"]
    lines += [f"{x!r} {y!r} {z!r} 200 {k % 256} 10 255" for k, (x, y, z) in enumerate(mesh.vertices.tolist())]
    lines += [f"3 {a} {b} {c} 1 2 3" for a, b, c in mesh.faces.tolist()]
    path = tmp_path / "c.off"
    path.write_text("\n".join(lines) + "\n")
    marked, _ = meshmark.embed(load(path), key=KEY)
    assert save(marked, tmp_path / "d.off") == []
    after = (tmp_path / "d.off").read_text().splitlines()
    assert [x.split()[3:] for x in after] == [x.split()[3:] for x in lines]  # colours; faces as given
    assert meshmark.detect(load(tmp_path / "d.off"), key=KEY).detected


def test_unreferenced_vertices_and_another_format(tmp_path):
    path = tmp_path / "t.obj"
    path.write_text("v 0 0 0\nv 9 9 9\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 3/1 4/1\n")
    mesh = load(path)
    assert mesh.n_vertices == 3 and mesh.source.rows.tolist() == [0, 2, 3]
    save(mesh.with_vertices(mesh.vertices + 0.5), tmp_path / "u.obj")
    expected = "v 0.5 0.5 0.5\nv 9 9 9\nv 1.5 0.5 0.5\nv 0.5 1.5 0.5\nvt 0 0\nf 1/1 3/1 4/1\n"
    assert (tmp_path / "u.obj").read_text() == expected  # the unreferenced vertex as read
    warnings = save(mesh, tmp_path / "u.ply")
    assert len(warnings) == 1 and "texture coordinates (vt)" in warnings[0]
    bare = load(path, keep_source=False)
    assert bare.source is None and save(bare, tmp_path / "v.obj") == []


# ---- glTF / GLB ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def textured_glb(tmp_path_factory) -> str:
    import trimesh
    from PIL import Image

    mesh = data.load("bunny-small")
    uv = (mesh.vertices[:, :2] - mesh.vertices[:, :2].min(axis=0)) / np.ptp(mesh.vertices[:, :2], axis=0)
    image = Image.fromarray((np.random.default_rng(0).random((8, 8, 3)) * 255).astype(np.uint8))
    material = trimesh.visual.material.PBRMaterial(name="fur", baseColorTexture=image,
                                                   baseColorFactor=[200, 180, 160, 255])
    asset = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False,
                            visual=trimesh.visual.TextureVisuals(uv=uv, material=material))
    path = tmp_path_factory.mktemp("glb") / "bunny.glb"
    asset.export(path)
    return str(path)


def _glb_parts(path) -> tuple[dict, bytes]:
    content = Path(path).read_bytes()
    size = struct.unpack_from("<I", content, 12)[0]
    document = json.loads(content[20:20 + size])
    return document, content[28 + size:]


def test_glb_is_refused_without_allow_lossy_and_keeps_materials_and_uvs(textured_glb, tmp_path, capsys):
    mesh = load(textured_glb)
    assert {"attributes: TEXCOORD_0", "materials: 1", "images: 1"} <= set(mesh.source.kept)
    marked, _ = meshmark.embed(mesh, key=KEY)
    with pytest.raises(MeshFormatError, match="GLB stores float32 coordinates.*allow_lossy"):
        save(marked, tmp_path / "m.glb")
    status, _, err = _cli(capsys, "embed", textured_glb, str(tmp_path / "cli.glb"), "--key", KEY)
    assert status == 2 and "--allow-lossy" in err
    warnings = save(marked, tmp_path / "m.glb", allow_lossy=True)
    assert len(warnings) == 1 and "float32 (GLB)" in warnings[0]
    document, blob = _glb_parts(textured_glb)
    document_after, blob_after = _glb_parts(tmp_path / "m.glb")
    for part in ("materials", "images", "textures", "samplers"):
        assert document_after.get(part) == document.get(part), part
    position = document["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    view = document["bufferViews"][document["accessors"][position]["bufferView"]]
    start, end = view.get("byteOffset", 0), view.get("byteOffset", 0) + view["byteLength"]
    assert blob_after[:start] == blob[:start] and blob_after[end:] == blob[end:]  # UVs, indices, the image
    assert blob_after[start:end] != blob[start:end]
    again = load(tmp_path / "m.glb")
    assert np.array_equal(again.vertices, marked.vertices.astype(np.float32).astype(np.float64))
    import trimesh

    scene = trimesh.load(tmp_path / "m.glb", process=False)
    (geometry,) = scene.geometry.values()
    assert geometry.visual.uv.shape == (mesh.n_vertices, 2)


def test_the_watermark_survives_the_glb_round_trip_for_20_keys(textured_glb, tmp_path):
    """Measured: 20 of 20 keys detected after the float32 round trip (default scheme, small Bunny),
    z-scores within 0.002 of the float64 ones."""
    mesh = load(textured_glb)
    before, after = [], []
    for i in range(20):
        key = f"gltf-round-trip-key-{i:02d}-Qx7"
        marked, _ = meshmark.embed(mesh, key=key)
        save(marked, tmp_path / "m.glb", allow_lossy=True)
        before.append(meshmark.detect(marked, key=key).score)
        result = meshmark.detect(load(tmp_path / "m.glb"), key=key)
        after.append(result.score if result.detected else -np.inf)
    assert min(after) > 10 and np.max(np.abs(np.array(after) - before)) < 0.01


def test_gltf_with_a_buffer_file_beside_it_and_hostile_uris(textured_glb, tmp_path):
    document, blob = _glb_parts(textured_glb)
    (tmp_path / "bunny data.bin").write_bytes(blob)
    document["buffers"][0]["uri"] = "bunny%20data.bin"
    (tmp_path / "bunny.gltf").write_text(json.dumps(document))
    mesh = load(tmp_path / "bunny.gltf")
    assert np.array_equal(mesh.vertices, load(textured_glb).vertices)
    marked, _ = meshmark.embed(mesh, key=KEY)
    save(marked, tmp_path / "out.gltf", allow_lossy=True)
    written = json.loads((tmp_path / "out.gltf").read_text())
    assert written["buffers"][0]["uri"].startswith("data:application/octet-stream;base64,")
    assert meshmark.detect(load(tmp_path / "out.gltf"), key=KEY).detected
    for uri in ("../bunny data.bin", "/etc/passwd", "http://example.org/x.bin", "missing.bin"):
        document["buffers"][0]["uri"] = uri
        (tmp_path / "hostile.gltf").write_text(json.dumps(document))
        with pytest.raises(MeshFormatError) as caught:
            load(tmp_path / "hostile.gltf")
        message = str(caught.value)
        assert message.startswith(f"{tmp_path / 'hostile.gltf'}: buffer file") and "\n" not in message


def test_a_mesh_without_source_is_written_as_a_new_gltf(tmp_path):
    mesh = data.load("bunny-small", keep_source=False)
    for name in ("new.glb", "new.gltf"):
        assert len(save(mesh, tmp_path / name, allow_lossy=True)) == 1
        again = load(tmp_path / name)
        assert np.array_equal(again.faces, mesh.faces)
        assert np.array_equal(again.vertices, mesh.vertices.astype(np.float32).astype(np.float64))


# ---- converters -------------------------------------------------------------------------------------
def test_trimesh_converters_keep_vertex_order_and_values():
    mesh = data.load("bunny-small")
    there = mesh.to_trimesh()
    assert np.array_equal(there.vertices, mesh.vertices) and np.array_equal(there.faces, mesh.faces)
    back = Mesh.from_trimesh(there, name="round trip")
    assert np.array_equal(back.vertices, mesh.vertices) and back.name == "round trip"
    with pytest.raises(meshmark.InvalidMeshError, match="needs a trimesh.Trimesh, got str"):
        Mesh.from_trimesh("not a mesh")


def _fake_open3d() -> types.ModuleType:
    """Enough of Open3D's API (geometry.TriangleMesh, utility vectors) to run the converters."""
    o3d = types.ModuleType("open3d")

    class TriangleMesh:
        def __init__(self, vertices, triangles):
            self.vertices, self.triangles = vertices, triangles

    o3d.geometry = types.SimpleNamespace(TriangleMesh=TriangleMesh)
    o3d.utility = types.SimpleNamespace(Vector3dVector=lambda a: np.array(a, dtype=np.float64),
                                        Vector3iVector=lambda a: np.array(a, dtype=np.int32))
    return o3d


def test_open3d_converters_with_open3d_present(monkeypatch):
    monkeypatch.setitem(sys.modules, "open3d", _fake_open3d())
    mesh = data.load("bunny-small")
    there = mesh.to_open3d()
    assert there.triangles.dtype == np.int32
    back = Mesh.from_open3d(there)
    assert np.array_equal(back.vertices, mesh.vertices) and np.array_equal(back.faces, mesh.faces)


@pytest.mark.parametrize("module, call, install", [
    ("trimesh", lambda m: m.to_trimesh(), "pip install 'meshmark[trimesh]'"),
    ("trimesh", lambda m: Mesh.from_trimesh(object()), "pip install 'meshmark[trimesh]'"),
    ("open3d", lambda m: m.to_open3d(), "pip install open3d"),
    ("open3d", lambda m: Mesh.from_open3d(object()), "pip install open3d"),
    ("pygltflib", lambda m: save(m, "/tmp/never-written.glb", allow_lossy=True),
     "pip install 'meshmark[gltf]'"),
], ids=["to_trimesh", "from_trimesh", "to_open3d", "from_open3d", "glb"])
def test_a_missing_package_is_one_line_naming_it(monkeypatch, module, call, install):
    monkeypatch.setitem(sys.modules, module, None)  # import fails as if not installed
    with pytest.raises(MissingExtraError) as caught:
        call(Mesh(np.eye(3), np.array([[0, 1, 2]])))
    message = str(caught.value)
    assert f"needs {module}, which is not installed: {install}" in message and "\n" not in message


def test_positions_changed_in_place_are_written(tmp_path):
    mesh = load(data.path("spot"))
    vertices = mesh.vertices  # the mesh's own array, changed in place
    vertices[0] += 0.25
    save(mesh.with_vertices(vertices), tmp_path / "moved.obj")
    assert np.array_equal(load(tmp_path / "moved.obj").vertices[0], vertices[0])
