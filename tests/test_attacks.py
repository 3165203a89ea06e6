"""Tests of the attack suite: each attack changes what it says and nothing else."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import attacks
from meshmark.errors import ConfigError, InvalidMeshError
from meshmark.keys import derive_seed
from meshmark.mesh import Mesh
from meshmark.metrics import snr_db

MESHES = Path(__file__).resolve().parents[1] / "meshmark" / "data" / "meshes"


def load_off(path: Path) -> Mesh:
    """Minimal OFF reader (triangles only) so these tests do not depend on meshmark.io."""
    tokens = [
        line.split("#")[0].split() for line in path.read_text().splitlines() if line.split("#")[0]
    ]
    tokens = [t for t in tokens if t]
    assert tokens[0][0] == "OFF"
    n_vertices, n_faces = int(tokens[1][0]), int(tokens[1][1])
    vertices = np.array(tokens[2 : 2 + n_vertices], dtype=np.float64)
    faces = np.array(tokens[2 + n_vertices : 2 + n_vertices + n_faces], dtype=np.int64)
    assert np.all(faces[:, 0] == 3)
    return Mesh(vertices, faces[:, 1:], path.name)


@pytest.fixture(scope="module")
def bunny_small() -> Mesh:
    return load_off(MESHES / "igl_bunny.off")


@pytest.fixture(scope="module")
def bunny_large() -> Mesh:
    return load_off(MESHES / "vhacd_bunny.off")


def icosphere(subdivisions: int, stretch=(1.0, 1.5, 2.5)) -> Mesh:
    """A closed manifold ellipsoid (stretched so its principal axis is well defined)."""
    sphere = trimesh.creation.icosphere(subdivisions)
    return Mesh(np.asarray(sphere.vertices) * stretch + [0.3, -0.2, 1.0], sphere.faces, "ico")


def n_edges(faces: np.ndarray) -> int:
    return np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0).shape[0]


def face_corner_coordinates(mesh: Mesh) -> np.ndarray:
    """Faces as rows of their 9 corner coordinates, rows sorted (order-free comparison)."""
    rows = mesh.vertices[mesh.faces].reshape(-1, 9)
    return rows[np.lexsort(rows.T[::-1])]


def sorted_rows(vertices: np.ndarray) -> np.ndarray:
    return vertices[np.lexsort(vertices.T[::-1])]


def neighbour_mean_roughness(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean ‖mean(neighbours) − v‖, computed independently of attacks.signal_processing."""
    edges = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    sums = np.zeros_like(vertices)
    counts = np.zeros(vertices.shape[0])
    for a, b in (edges.T, edges[:, ::-1].T):
        np.add.at(sums, a, vertices[b])
        np.add.at(counts, a, 1)
    used = counts > 0
    return float(np.linalg.norm(sums[used] / counts[used, None] - vertices[used], axis=1).mean())


# A representative level per attack, run on a small closed ellipsoid.
REPRESENTATIVE = {
    "similarity": (2.0, {}),
    "reorder": (None, {}),
    "noise": (40.0, {}),
    "none": (0, {}),
    "simplify": (0.3, {}),
    "smooth": (5, {}),
    "quantize": (7, {}),
    "subdivide": (1, {}),
    "crop": (0.2, {}),
    "remesh": (8.0, {"iterations": 2}),
    "file": ("obj6", {}),
}

BAD_LEVELS = {
    "similarity": [0.05, 11.0, "big"],
    "none": [1, 0.5],
    "reorder": [1],
    "noise": [-1.0, 201.0],
    "simplify": [0.95, -0.1],
    "smooth": [-1, 2.5, 1001],
    "quantize": [0, 33, 8.5],
    "subdivide": [0, 4],
    "crop": [0.91, -0.01],
    "remesh": [0.1, 50.0],
    "file": ["stl64", 3],
}


@pytest.fixture(scope="module")
def ellipsoid() -> Mesh:
    return icosphere(3)


# ------------------------------------------------------------------------- registry


def test_registry_lists_every_attack_with_documented_default_levels():
    assert set(attacks.attack_names()) == set(REPRESENTATIVE)
    for name in attacks.attack_names():
        info = attacks.attack_info(name)
        doc = attacks.get_attack(name).__doc__
        assert "Parameters" in doc and "Returns" in doc and "Examples" in doc, name
        assert info.levels, name
        for level in info.levels:
            info.check_level(level)  # every default level is valid


def test_unknown_attack_name_is_a_config_error_listing_the_names(ellipsoid):
    for call in (
        lambda: attacks.get_attack("smoothen"),
        lambda: attacks.apply_attack(ellipsoid, "smoothen", 3),
        lambda: attacks.parse_attack_spec("smoothen:3"),
    ):
        with pytest.raises(ConfigError, match="unknown attack 'smoothen'") as error:
            call()
        assert "smooth" in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize("name", sorted(BAD_LEVELS))
def test_level_outside_range_is_rejected_with_a_precise_message(name, ellipsoid):
    info = attacks.attack_info(name)
    for level in BAD_LEVELS[name]:
        with pytest.raises(ConfigError) as error:
            attacks.apply_attack(ellipsoid, name, level)
        message = str(error.value)
        assert f"'{name}'" in message and repr(level) in message and "\n" not in message
        assert info.valid_levels_text() in message


def test_unknown_or_invalid_params_are_config_errors(ellipsoid):
    suggestion = r"unknown parameter lamda = 0.3 \(did you mean lam\?\).*lam, method, mu; see meshmark"
    with pytest.raises(ConfigError, match=suggestion):
        attacks.apply_attack(ellipsoid, "smooth", 5, lamda=0.3)
    bad_values = [
        ("smooth", 5, {"method": "gaussian"}),
        ("smooth", 5, {"lam": 0.0}),
        ("smooth", 5, {"method": "taubin", "mu": 0.0}),
        ("noise", 40, {"distribution": "cauchy"}),
        ("noise", 40, {"mode": "energy"}),
        ("noise", 101, {"mode": "amplitude"}),
        ("simplify", 0.3, {"backend": "vtk"}),
        ("simplify", 0.3, {"preserve_topology": True}),  # pymeshlab-only option
        ("simplify", 0.3, {"backend": "pymeshlab", "aggressiveness": 5}),
        ("simplify", 0.3, {"tolerance": 0.0}),
        ("similarity", 2.0, {"axis": (0, 0, 0)}),
        ("similarity", 2.0, {"translation": (1, 2)}),
        ("crop", 0.2, {"axis": "w"}),
        ("subdivide", 1, {"method": "sqrt3"}),
        ("remesh", 2.0, {"iterations": 0}),
        ("remesh", 2.0, {"adaptive": "yes"}),
        ("file", "stl", {"format": "obj6"}),
        ("file", None, {}),
    ]
    for name, level, params in bad_values:
        with pytest.raises(ConfigError) as error:
            attacks.apply_attack(ellipsoid, name, level, **params)
        assert f"'{name}'" in str(error.value) and "\n" not in str(error.value), params


def test_seed_must_be_a_non_negative_integer(ellipsoid):
    for seed in (-1, 1.5, True, "0"):
        with pytest.raises(ConfigError, match="seed"):
            attacks.apply_attack(ellipsoid, "noise", 40, seed=seed)


def test_surface_attacks_refuse_point_clouds():
    cloud = Mesh(np.random.default_rng(0).normal(size=(50, 3)), np.zeros((0, 3)))
    for name, level in (("smooth", 3), ("simplify", 0.3), ("subdivide", 1), ("remesh", 2.0)):
        with pytest.raises(InvalidMeshError, match=f"'{name}' needs a triangle mesh"):
            attacks.apply_attack(cloud, name, level)


@pytest.mark.parametrize("name", sorted(REPRESENTATIVE))
def test_common_facts_describe_the_output(name, ellipsoid):
    level, params = REPRESENTATIVE[name]
    out, facts = attacks.apply_attack(ellipsoid, name, level, seed=5, **params)
    info = attacks.attack_info(name)
    assert facts["attack"] == name and facts["level"] == level and facts["seed"] == 5
    assert facts["n_vertices"] == out.n_vertices and facts["n_faces"] == out.n_faces
    assert facts["n_vertices_in"] == ellipsoid.n_vertices
    assert facts["n_faces_in"] == ellipsoid.n_faces
    assert set(facts["params"]) == set(info.params)  # defaults included
    assert isinstance(facts["reached_unit"], str) and np.isfinite(facts["reached"])
    assert np.isfinite(facts["axis_drift_deg"])
    if info.keeps_vertex_order:
        assert facts["snr_db"] == pytest.approx(snr_db(ellipsoid, out))
    else:
        assert np.isnan(facts["snr_db"]) and np.isnan(facts["centred_snr_db"])
    assert out.name == ellipsoid.name and out.notes[-1].startswith(f"attack {name}")
    # The output is a valid mesh with every vertex referenced by a face.
    assert out.referenced().all()


@pytest.mark.parametrize("name", sorted(REPRESENTATIVE))
def test_attacks_are_deterministic_per_seed(name, ellipsoid):
    level, params = REPRESENTATIVE[name]
    first, _ = attacks.apply_attack(ellipsoid, name, level, seed=11, **params)
    again, _ = attacks.apply_attack(ellipsoid, name, level, seed=11, **params)
    other, _ = attacks.apply_attack(ellipsoid, name, level, seed=12, **params)
    assert np.array_equal(first.vertices, again.vertices)
    assert np.array_equal(first.faces, again.faces)
    same_as_other = first.vertices.shape == other.vertices.shape and np.array_equal(
        first.vertices, other.vertices
    ) and np.array_equal(first.faces, other.faces)
    assert same_as_other != attacks.attack_info(name).randomised


def test_attacks_do_not_touch_the_global_numpy_rng(ellipsoid):
    # The legacy global RNG is exactly what must stay untouched.
    np.random.seed(123)  # noqa: NPY002
    expected = np.random.random(3)  # noqa: NPY002
    np.random.seed(123)  # noqa: NPY002
    for name, (level, params) in REPRESENTATIVE.items():
        attacks.apply_attack(ellipsoid, name, level, **params)
    assert np.array_equal(np.random.random(3), expected)  # noqa: NPY002


# ----------------------------------------------------------------------- similarity


def test_similarity_keeps_shape_up_to_scale(bunny_small):
    out, facts = attacks.similarity(bunny_small, 2.5, seed=3)
    idx = np.random.default_rng(0).integers(0, bunny_small.n_vertices, size=(500, 2))
    idx = idx[idx[:, 0] != idx[:, 1]]
    V = bunny_small.vertices
    before = np.linalg.norm(V[idx[:, 0]] - V[idx[:, 1]], axis=1)
    after = np.linalg.norm(out.vertices[idx[:, 0]] - out.vertices[idx[:, 1]], axis=1)
    np.testing.assert_allclose(after / before, 2.5, rtol=1e-12)
    assert np.array_equal(out.faces, bunny_small.faces)
    shift = out.vertices.mean(axis=0) - bunny_small.vertices.mean(axis=0)
    np.testing.assert_allclose(shift, facts["translation"], atol=1e-12)
    spread = 5 * np.linalg.norm(bunny_small.vertices - bunny_small.vertices.mean(0), axis=1).mean()
    assert np.all(np.abs(facts["translation"]) <= spread) and np.any(shift != 0)


def test_similarity_with_explicit_rotation_and_no_translation(bunny_small):
    out, facts = attacks.similarity(
        bunny_small, 1.0, axis=(0, 0, 2), angle_deg=90.0, translation=(0, 0, 0)
    )
    c = bunny_small.vertices.mean(axis=0)
    d = bunny_small.vertices - c
    expected = c + np.column_stack([-d[:, 1], d[:, 0], d[:, 2]])  # +90° about z
    np.testing.assert_allclose(out.vertices, expected, atol=1e-12)
    assert facts["axis"] == [0.0, 0.0, 1.0] and facts["angle_deg"] == 90.0


# -------------------------------------------------------------------------- reorder


def test_reorder_is_a_pure_permutation(bunny_small):
    out, facts = attacks.reorder(bunny_small, seed=2)
    assert not np.array_equal(out.vertices, bunny_small.vertices)
    assert np.array_equal(sorted_rows(out.vertices), sorted_rows(bunny_small.vertices))
    # Same triangles, same corner order: the geometry of every face is unchanged.
    assert np.array_equal(face_corner_coordinates(out), face_corner_coordinates(bunny_small))
    assert facts["reached"] > 0.99 and np.isnan(facts["snr_db"])
    _, other = attacks.reorder(bunny_small, seed=3)
    assert other["vertex_permutation_sha256"] != facts["vertex_permutation_sha256"]
    assert facts["axis_drift_deg"] == pytest.approx(0.0, abs=1e-6)


# ---------------------------------------------------------------------------- noise


@pytest.mark.parametrize("distribution", ["gaussian", "uniform"])
@pytest.mark.parametrize("target", [20.0, 45.0, 80.0])
def test_noise_hits_the_target_snr(bunny_small, distribution, target):
    out, facts = attacks.noise(bunny_small, target, seed=4, distribution=distribution)
    assert abs(snr_db(bunny_small, out) - target) < 1e-6
    assert facts["reached"] == pytest.approx(target, abs=1e-6)
    assert np.array_equal(out.faces, bunny_small.faces)
    displacement = out.vertices - bunny_small.vertices
    peak_over_rms = np.abs(displacement).max() / np.sqrt(np.mean(displacement**2))
    if distribution == "uniform":  # bounded: peak ≤ √3 · rms
        assert peak_over_rms <= np.sqrt(3) * (1 + 1e-9)
    else:  # 10k Gaussian draws exceed 3 sigma almost surely
        assert peak_over_rms > 3.0


def test_noise_amplitude_mode(bunny_small):
    V = bunny_small.vertices
    amplitude = 0.3 / 100 * np.linalg.norm(V - V.mean(0), axis=1).mean()
    gauss, facts = attacks.noise(bunny_small, 0.3, mode="amplitude", seed=1)
    assert facts["amplitude"] == pytest.approx(amplitude)
    assert np.std(gauss.vertices - V) == pytest.approx(amplitude, rel=0.05)
    uniform, _ = attacks.noise(bunny_small, 0.3, mode="amplitude", distribution="uniform")
    delta = np.abs(uniform.vertices - V)
    assert delta.max() <= amplitude * (1 + 1e-9) and delta.max() > 0.99 * amplitude


# ------------------------------------------------------------------------- simplify


@pytest.mark.parametrize("backend", ["fast-simplification", "pymeshlab"])
@pytest.mark.parametrize("level", [0.1, 0.3, 0.5, 0.9])
def test_simplify_lands_within_one_percent_of_the_vertex_share(bunny_large, backend, level):
    out, facts = attacks.simplify(bunny_large, level, backend=backend)
    reached = 1 - out.n_vertices / bunny_large.n_vertices
    assert abs(reached - level) <= 0.01
    assert facts["reached"] == pytest.approx(reached)
    assert facts["n_vertices"] == out.n_vertices and facts["n_faces"] == out.n_faces
    assert out.n_faces < bunny_large.n_faces and out.referenced().all()
    assert facts["backend"] == backend and np.isnan(facts["snr_db"])


@pytest.mark.parametrize("backend", ["fast-simplification", "pymeshlab"])
def test_simplify_corrects_the_face_target_on_an_open_mesh(backend):
    # A wavy open grid has many boundary vertices, so faces ≠ 2 × vertices.
    x, y = np.meshgrid(np.linspace(0, 1, 40), np.linspace(0, 1, 25))
    z = 0.1 * np.sin(6 * x) * np.cos(5 * y)
    V = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    ids = np.arange(V.shape[0]).reshape(25, 40)
    a, b = ids[:-1, :-1].ravel(), ids[:-1, 1:].ravel()
    c, d = ids[1:, :-1].ravel(), ids[1:, 1:].ravel()
    F = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    grid = Mesh(V, F, "grid")
    for level in (0.2, 0.6):
        out, facts = attacks.simplify(grid, level, backend=backend)
        assert abs(1 - out.n_vertices / grid.n_vertices - level) <= 0.01


def test_simplify_level_zero_is_an_unchanged_copy_and_unreferenced_vertices_go():
    mesh = icosphere(2)
    out, facts = attacks.simplify(mesh, 0.0)
    assert np.array_equal(out.vertices, mesh.vertices) and out.vertices is not mesh.vertices
    assert facts["snr_db"] == np.inf
    with_orphan = Mesh(np.vstack([mesh.vertices, [[9.0, 9.0, 9.0]]]), mesh.faces)
    for backend in ("fast-simplification", "pymeshlab"):
        out, _ = attacks.simplify(with_orphan, 0.3, backend=backend)
        assert out.referenced().all() and not np.any(np.all(out.vertices == 9.0, axis=1))


def _wavy_grid() -> Mesh:
    x, y = np.meshgrid(np.linspace(0, 1, 40), np.linspace(0, 1, 25))
    V = np.column_stack([x.ravel(), y.ravel(), 0.1 * (np.sin(6 * x) * np.cos(5 * y)).ravel()])
    ids = np.arange(V.shape[0]).reshape(25, 40)
    a, b, c, d = ids[:-1, :-1].ravel(), ids[:-1, 1:].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel()
    return Mesh(V, np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])]), "grid")


def _marked_like(mesh: Mesh) -> Mesh:
    """The mesh with every vertex moved a little, as a watermark moves it."""
    rng = np.random.default_rng(5)
    return Mesh(mesh.vertices * (1 + 1e-4 * rng.standard_normal((mesh.n_vertices, 1))), mesh.faces, mesh.name)


@pytest.mark.parametrize("boundary", [False, True], ids=["collapse-boundary", "preserve-boundary"])
@pytest.mark.parametrize("which", ["bunny", "open-grid", "with-an-orphan"])
def test_simplify_levels_give_each_levels_decimation_bit_for_bit(bunny_small, which, boundary, monkeypatch):
    pytest.importorskip("numba")
    from attacks import decimation

    mesh = _marked_like(bunny_small if which != "open-grid" else _wavy_grid())
    if which == "with-an-orphan":  # a vertex no face uses: both ways drop it
        mesh = Mesh(np.vstack([mesh.vertices[:7], [[9.0, 9.0, 9.0]], mesh.vertices[7:]]),
                    np.where(mesh.faces >= 7, mesh.faces + 1, mesh.faces), mesh.name)
    levels, seeds = [0.0, 0.1, 0.3, 0.5, 0.7], [3, 1, 4, 1, 5]
    monkeypatch.setenv("MESHMARK_COMPILED", "never")
    one_by_one = [attacks.simplify(mesh, level, seed=seed, preserve_boundary=boundary)
                  for level, seed in zip(levels, seeds, strict=True)]
    calls = []
    original = decimation._fast_simplification
    monkeypatch.setattr(decimation, "_fast_simplification",
                        lambda *a, **k: calls.append(k) or original(*a, **k))
    monkeypatch.setenv("MESHMARK_COMPILED", "always")
    at_once = attacks.apply_attack_levels(mesh, "simplify", levels, seeds, preserve_boundary=boundary)
    tried = sum(facts["n_decimations"] for _, facts in one_by_one)
    assert len(calls) < tried and calls[0].get("collapses")  # one run read at every level
    for (expected, expected_facts), (out, facts) in zip(one_by_one, at_once, strict=True):
        assert np.array_equal(out.vertices, expected.vertices) and np.array_equal(out.faces, expected.faces)
        assert out.notes == expected.notes
        assert facts.keys() == expected_facts.keys()
        for name, value in expected_facts.items():
            if name != "seconds":
                assert facts[name] == value or (np.isnan(value) and np.isnan(facts[name])), name


def test_a_replayed_decimation_equals_a_direct_call_at_every_face_target(bunny_small):
    pytest.importorskip("numba")
    from attacks.decimation import _decimate, _Replay

    rng = np.random.default_rng(2)
    for mesh in (_marked_like(bunny_small), _wavy_grid()):
        for options in ({"aggressiveness": 7.0, "preserve_boundary": False},
                        {"aggressiveness": 5.0, "preserve_boundary": True}):
            replay = _Replay(mesh.vertices, mesh.faces, mesh.n_faces // 3, options)
            assert replay.exact
            targets = [mesh.n_faces, mesh.n_faces - 1, replay.target,
                       *rng.integers(replay.target, mesh.n_faces, 6)]
            for target in targets:
                V, F = replay.at(int(target))
                direct_V, direct_F = _decimate(mesh.vertices, mesh.faces, int(target),
                                               "fast-simplification", options)
                assert np.array_equal(V, direct_V) and np.array_equal(F, direct_F)


def test_attack_levels_of_an_attack_without_a_shared_run_are_its_calls(bunny_small):
    levels, seeds = [0.001, 0.003], [7, 8]
    at_once = attacks.apply_attack_levels(bunny_small, "noise", levels, seeds)
    for (out, _), level, seed in zip(at_once, levels, seeds, strict=True):
        assert np.array_equal(out.vertices, attacks.noise(bunny_small, level, seed=seed)[0].vertices)
    with pytest.raises(ConfigError, match="2 levels but 1 seeds"):
        attacks.apply_attack_levels(bunny_small, "simplify", levels, [1])
    with pytest.raises(ConfigError, match="level"):
        attacks.apply_attack_levels(bunny_small, "simplify", [0.1, 2.0], [0, 0])


# --------------------------------------------------------------------------- smooth


@pytest.mark.parametrize("method", ["laplacian", "taubin"])
def test_smooth_reduces_roughness_and_keeps_counts(bunny_small, method):
    rough_in = neighbour_mean_roughness(bunny_small.vertices, bunny_small.faces)
    previous = rough_in
    for level in (5, 10):
        out, facts = attacks.smooth(bunny_small, level, method=method)
        rough_out = neighbour_mean_roughness(out.vertices, out.faces)
        assert rough_out < previous
        previous = rough_out
        assert out.n_vertices == bunny_small.n_vertices
        assert np.array_equal(out.faces, bunny_small.faces)
        assert facts["roughness_out"] < facts["roughness_in"]
    unchanged, _ = attacks.smooth(bunny_small, 0, method=method)
    assert np.array_equal(unchanged.vertices, bunny_small.vertices)


def test_taubin_shrinks_less_than_laplacian():
    mesh = icosphere(3)

    def mean_radius(m: Mesh) -> float:
        return float(np.linalg.norm(m.vertices - m.vertices.mean(0), axis=1).mean())

    laplacian, _ = attacks.smooth(mesh, 30, method="laplacian")
    taubin, _ = attacks.smooth(mesh, 30, method="taubin")
    shrink_laplacian = 1 - mean_radius(laplacian) / mean_radius(mesh)
    shrink_taubin = 1 - mean_radius(taubin) / mean_radius(mesh)
    assert abs(shrink_taubin) < 0.2 * shrink_laplacian


# ------------------------------------------------------------------------- quantize


@pytest.mark.parametrize("bits", [11, 10, 9, 8, 7])
def test_quantize_leaves_at_most_two_to_the_bits_values_per_axis(bunny_small, bits):
    out, facts = attacks.quantize(bunny_small, bits)
    V = bunny_small.vertices
    for k in range(3):
        assert np.unique(out.vertices[:, k]).size <= 2**bits
    assert np.unique(out.vertices[:, 0]).size < np.unique(V[:, 0]).size
    step = (V.max(0) - V.min(0)) / (2**bits - 1)
    assert np.all(np.abs(out.vertices - V) <= step / 2 * (1 + 1e-9))
    np.testing.assert_allclose(out.vertices.min(0), V.min(0), atol=1e-15)
    np.testing.assert_allclose(out.vertices.max(0), V.max(0), rtol=1e-12)
    assert facts["reached"] <= 2**bits


# ------------------------------------------------------------------------ subdivide


@pytest.mark.parametrize("method", ["midpoint", "loop", "butterfly"])
def test_subdivide_multiplies_the_counts(method):
    mesh = icosphere(1)
    n_v, n_f = mesh.n_vertices, mesh.n_faces
    edges = n_edges(mesh.faces)
    once, facts = attacks.subdivide(mesh, 1, method=method)
    assert (once.n_vertices, once.n_faces) == (n_v + edges, 4 * n_f)
    twice, _ = attacks.subdivide(mesh, 2, method=method)
    assert (twice.n_vertices, twice.n_faces) == (
        once.n_vertices + n_edges(once.faces),
        16 * n_f,
    )
    assert facts["face_factor"] == 4.0
    if method == "midpoint":  # the old vertices stay where they were
        assert set(map(tuple, mesh.vertices)) <= set(map(tuple, once.vertices))


def test_subdivide_splits_every_edge_of_a_dense_mesh(bunny_small):
    out, _ = attacks.subdivide(bunny_small, 1)
    assert out.n_faces == 4 * bunny_small.n_faces


# ----------------------------------------------------------------------------- crop


@pytest.mark.parametrize("level", [0.1, 0.3, 0.5, 0.9])
def test_crop_removes_the_requested_share_beyond_a_plane(bunny_small, level):
    for kwargs in ({"seed": 7}, {"axis": "-y"}):
        out, facts = attacks.crop(bunny_small, level, **kwargs)
        V = bunny_small.vertices
        assert abs(1 - out.n_vertices / bunny_small.n_vertices - level) <= 0.01
        assert facts["reached"] == pytest.approx(1 - out.n_vertices / bunny_small.n_vertices)
        normal = np.asarray(facts["normal"])
        projection = (V - V.mean(0)) @ normal
        kept_rows = set(map(tuple, out.vertices))
        survivors = np.array([i for i, row in enumerate(map(tuple, V)) if row in kept_rows])
        assert survivors.size == out.n_vertices
        assert np.array_equal(out.vertices, V[survivors])  # survivors keep their order
        # Every survivor lies on the kept side of the k-th largest projection.
        k = int(round(level * V.shape[0]))
        assert projection[survivors].max() <= np.sort(projection)[-k]
    assert facts["normal"] == [0.0, -1.0, 0.0]


# --------------------------------------------------------------------------- remesh


def test_remesh_moves_the_mean_edge_length_toward_the_target(bunny_small):
    from attacks.surface import mean_edge_length

    diagonal = np.linalg.norm(bunny_small.vertices.max(0) - bunny_small.vertices.min(0))
    start = 100 * mean_edge_length(bunny_small.vertices, bunny_small.faces) / diagonal  # ≈ 1.86
    for target in (1.4, 4.0):
        out, facts = attacks.remesh(bunny_small, target, iterations=4)
        reached = 100 * mean_edge_length(out.vertices, out.faces) / diagonal
        assert abs(reached - target) < 0.5 * abs(start - target)
        assert facts["reached"] == pytest.approx(reached)
        assert (out.n_vertices > bunny_small.n_vertices) == (target < start)


# ----------------------------------------------------------------------------- file


def test_file_round_trips_are_exact_casts(bunny_small):
    V = bunny_small.vertices * 1.2345678901  # make sure float32 actually rounds
    mesh = Mesh(V, bunny_small.faces)
    for file_format in ("stl", "ply32"):
        out, facts = attacks.file(mesh, file_format)
        assert np.array_equal(out.vertices, V.astype(np.float32).astype(np.float64))
        assert np.array_equal(out.faces, mesh.faces) and facts["reached"] > 0
    out, _ = attacks.file(mesh, None, format="obj6")
    expected = np.array([[float(f"{x:.6g}") for x in row] for row in V])
    assert np.array_equal(out.vertices, expected)
    assert not np.array_equal(out.vertices, V)


# --------------------------------------------------------------------------- chains


def test_parse_attack_spec():
    assert attacks.parse_attack_spec("smooth:10") == ("smooth", 10)
    assert isinstance(attacks.parse_attack_spec("smooth:10")[1], int)
    assert attacks.parse_attack_spec("simplify:0.3") == ("simplify", 0.3)
    assert attacks.parse_attack_spec(" noise : 45 ") == ("noise", 45)
    assert attacks.parse_attack_spec("file:STL") == ("file", "STL")
    assert attacks.parse_attack_spec("reorder") == ("reorder", None)
    for bad in ("smooth", "smooth:", "smooth:ten", "simplify:0.95", ""):
        with pytest.raises(ConfigError):
            attacks.parse_attack_spec(bad)


def test_apply_chain_runs_steps_with_derived_seeds(bunny_small):
    steps = [("noise", 50.0), "smooth:3", ("crop", 0.2, {"axis": "z"}), ("quantize", 9)]
    out, facts = attacks.apply_chain(bunny_small, steps, seed=21)
    assert [f["attack"] for f in facts] == ["noise", "smooth", "crop", "quantize"]
    assert [f["step"] for f in facts] == [0, 1, 2, 3]
    assert [f["seed"] for f in facts] == [derive_seed(21, i) for i in range(4)]
    assert len({f["seed"] for f in facts}) == 4
    assert facts[0]["snr_db"] == pytest.approx(50.0, abs=1e-6)
    assert facts[2]["n_vertices_in"] == bunny_small.n_vertices
    assert facts[3]["n_vertices"] == out.n_vertices
    manual = bunny_small
    for index, (name, level, params) in enumerate(
        [("noise", 50.0, {}), ("smooth", 3, {}), ("crop", 0.2, {"axis": "z"}), ("quantize", 9, {})]
    ):
        manual, _ = attacks.apply_attack(
            manual, name, level, seed=derive_seed(21, index), **params
        )
    assert np.array_equal(manual.vertices, out.vertices)
    other, _ = attacks.apply_chain(bunny_small, steps, seed=22)
    assert not np.array_equal(other.vertices, out.vertices)


def test_apply_chain_validates_every_step_before_running(bunny_small, monkeypatch):
    calls = []
    monkeypatch.setattr(attacks.base, "apply_attack", lambda *a, **k: calls.append(a))
    with pytest.raises(ConfigError, match="'smooth'"):
        attacks.apply_chain(bunny_small, [("noise", 40.0), ("smooth", 2.5)])
    with pytest.raises(ConfigError, match="unknown parameter"):
        attacks.apply_chain(bunny_small, [("noise", 40.0), ("smooth", 2, {"lamb": 1})])
    assert calls == []


def test_midpoint_subdivision_accepts_non_manifold_meshes():
    from meshmark import data

    dino = data.load("dino")  # non-manifold faces: pymeshlab's midpoint filter refuses it
    out, facts = attacks.apply_attack(dino, "subdivide", 1)
    assert facts["face_factor"] == 4.0
    n = dino.n_vertices
    assert np.array_equal(out.vertices[:n], dino.vertices)  # old vertices stay in place
    new = out.vertices[n:]
    # every new vertex is the midpoint of an edge of the input
    edges = np.sort(dino.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    midpoints = 0.5 * (dino.vertices[edges[:, 0]] + dino.vertices[edges[:, 1]])
    assert {tuple(p) for p in new} <= {tuple(p) for p in midpoints}
