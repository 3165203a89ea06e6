"""Cho, Prost, Jung 2007 (cho-1: bin mean, cho-2: bin variance): embedding, blind detection."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import apply_similarity, moved_along_rays, random_similarity

import attacks
import meshmark
from meshmark.errors import ConfigError, InsufficientVerticesError
from meshmark.schemes import get_scheme, scheme_names
from meshmark.schemes.cho import ChoMean, ChoVariance, bin_vertex_norms

KEY = "alice-2026-Qx7-cho"
METHODS = ["cho-1", "cho-2"]


@pytest.fixture(scope="module", params=METHODS)
def marked(request, bunny):
    scheme = get_scheme(request.param)
    mesh, report = scheme.embed(bunny, KEY)
    return scheme, mesh, report


def test_registered_under_both_names():
    assert {"cho-1", "cho-2"} <= set(scheme_names())
    assert isinstance(get_scheme("cho-1"), ChoMean)
    assert isinstance(get_scheme("cho-2"), ChoVariance)
    assert get_scheme("cho-1").params["n_bins"] == 64
    assert get_scheme("cho-2", n_bins=32, alpha=0.2).params == {
        "n_bins": 32, "alpha": 0.2, "min_bin_vertices": 3, "max_passes": 5, "frame": "vertex",
    }


def test_bins_split_the_norm_range_evenly():
    rng = np.random.default_rng(3)
    V = rng.normal(size=(2000, 3))
    centre = V.mean(axis=0)
    bins = bin_vertex_norms(V, centre, 10)
    rho = np.linalg.norm(V - centre, axis=1)
    width = (rho.max() - rho.min()) / 10
    assert bins.counts.sum() == 2000 and bins.index.min() == 0 and bins.index.max() == 9
    np.testing.assert_allclose(rho, rho.min() + (bins.index + bins.unit) * width, rtol=0, atol=1e-12)
    assert np.all((bins.unit >= 0) & (bins.unit <= 1))


def test_embed_keeps_faces_and_moves_only_radially(bunny, marked):
    scheme, mesh, report = marked
    assert mesh.n_vertices == bunny.n_vertices
    assert np.array_equal(mesh.faces, bunny.faces)
    assert mesh.vertices.dtype == np.float64
    centre = np.array(report.centre)
    np.testing.assert_allclose(centre, bunny.vertices.mean(axis=0), rtol=0, atol=1e-12)
    before, after, moved = moved_along_rays(bunny.vertices, mesh.vertices, centre)
    assert np.all(np.einsum("ij,ij->i", before[moved], after[moved]) > 0)  # same side of the centre
    assert 50 < report.snr_db < 90


def test_every_bin_passes_its_target_on_the_marked_mesh(marked):
    scheme, mesh, report = marked
    prepared = scheme.prepare(mesh)
    bits = scheme.key_bits(KEY)
    assert report.converged and report.ratio == 1.0
    assert scheme.bit_error_rate(prepared, KEY) == 0.0
    assert np.array_equal(prepared.bits, bits)
    # the paper's targets (1/2 ± α or (1 ± α)/3), checked on the marked mesh's own centre
    assert np.all(bits * (prepared.statistic - scheme.targets(bits)) > 0)
    exponents = np.array(report.details["exponents"])
    changed = exponents != 1.0
    assert changed.sum() > scheme.params["n_bins"] // 2
    assert np.all(exponents[changed & (bits > 0)] < 1) and np.all(exponents[changed & (bits < 0)] > 1)


def test_unmarked_statistics_sit_near_the_uniform_reference(bunny):
    # the method's premise: bin means near 1/2, variances near 1/3, bits close to coin flips
    for name, reference in (("cho-1", 0.5), ("cho-2", 1 / 3)):
        prepared = get_scheme(name).prepare(bunny)
        deviation = np.abs(prepared.statistic / reference - 1.0)
        assert np.median(deviation) < 0.1 and np.percentile(deviation, 90) < 0.2
        assert abs(np.median(prepared.statistic) / reference - 1.0) < 0.03
        assert 16 < np.sum(prepared.bits > 0) < 48


def test_detects_the_key_and_rejects_wrong_keys_and_the_original(bunny, marked):
    scheme, mesh, _ = marked
    prepared = scheme.prepare(mesh)
    result = scheme.detect(mesh, KEY, prepared=prepared)
    assert result.detected and result.score > result.threshold and result.raw_score == 1.0
    wrong = [f"wrong-{i}" for i in range(40)]
    assert not any(scheme.detect(mesh, k, prepared=prepared, n_reference=64).detected for k in wrong[:8])
    scores = scheme.scores(prepared, wrong)
    assert scores.max() < 0.6 and abs(scores.mean()) < 0.1
    original = scheme.detect(bunny, KEY)
    assert not original.detected and abs(original.score) < 3.5


def test_scores_are_the_bit_correlation_for_many_keys(marked):
    scheme, mesh, _ = marked
    prepared = scheme.prepare(mesh)
    keys = [KEY] + [f"k{i}" for i in range(30)]
    both = scheme.ratios_by_orientation(prepared, keys)
    assert both.shape == (31, 2) and np.array_equal(both[:, 0], both[:, 1])
    expected = [1.0 - 2.0 * scheme.bit_error_rate(prepared, k) for k in keys]
    np.testing.assert_allclose(both[:, 0], expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("scale", [0.01, 1.0, 100.0])
def test_score_is_similarity_invariant(marked, scale):
    scheme, mesh, _ = marked
    rotation, translation, s = random_similarity(np.random.default_rng(int(scale * 100)), scale)
    moved = apply_similarity(mesh, rotation, translation, s)
    a, b = scheme.prepare(mesh), scheme.prepare(moved)
    assert np.array_equal(a.bits, b.bits)
    np.testing.assert_allclose(a.statistic, b.statistic, rtol=0, atol=1e-9)
    assert scheme.detect(moved, KEY, prepared=b).detected


def test_survives_light_noise(marked):
    scheme, mesh, _ = marked
    noisy, _ = attacks.apply_attack(mesh, "noise", 0.1, mode="amplitude")
    prepared = scheme.prepare(noisy)
    assert scheme.bit_error_rate(prepared, KEY) < 0.15
    assert scheme.detect(noisy, KEY, prepared=prepared).detected


def test_area_centre_survives_decimation_where_the_vertex_mean_does_not(bunny):
    # decimation moves the vertex mean by about a bin width; the area centroid stays put
    results = {}
    for frame in ("vertex", "area"):
        scheme = get_scheme("cho-1", frame=frame)
        mesh, _ = scheme.embed(bunny, KEY)
        decimated, _ = attacks.apply_attack(mesh, "simplify", 0.3)
        results[frame] = scheme.bit_error_rate(scheme.prepare(decimated), KEY)
    assert results["area"] < 0.15
    assert results["area"] < results["vertex"]


def test_embedding_is_deterministic_and_key_dependent(small_bunny):
    scheme = get_scheme("cho-1")
    a, _ = scheme.embed(small_bunny, 7)
    b, _ = get_scheme("cho-1").embed(small_bunny, "7")  # the same key, as the CLI passes it
    c, _ = scheme.embed(small_bunny, 8)
    assert np.array_equal(a.vertices, b.vertices)
    assert not np.array_equal(a.vertices, c.vertices)
    assert not np.array_equal(scheme.key_bits(7), get_scheme("cho-2").key_bits(7))


@pytest.mark.filterwarnings("ignore:a plain key records no settings")  # settings given on purpose
def test_stronger_alpha_distorts_more(small_bunny):
    weak = meshmark.embed(small_bunny, KEY, scheme="cho-2", alpha=0.05)[1]
    strong = meshmark.embed(small_bunny, KEY, scheme="cho-2", alpha=0.3)[1]
    assert strong.snr_db < weak.snr_db - 3


@pytest.mark.parametrize(
    ("name", "params", "match"),
    [
        ("cho-1", {"n_bins": 1}, "n_bins"),
        ("cho-1", {"n_bins": 12.5}, "n_bins"),
        ("cho-1", {"alpha": 0.0}, "alpha"),
        ("cho-1", {"alpha": 0.5}, "alpha"),
        ("cho-2", {"alpha": 1.0}, "alpha"),
        ("cho-2", {"min_bin_vertices": 0}, "min_bin_vertices"),
        ("cho-2", {"max_passes": 0}, "max_passes"),
        ("cho-1", {"frame": "nope"}, "frame"),
    ],
)
def test_parameter_validation(name, params, match):
    with pytest.raises(ConfigError, match=match):
        get_scheme(name, **params)


def test_cho2_accepts_alpha_beyond_cho1_range():
    assert get_scheme("cho-2", alpha=0.6).params["alpha"] == 0.6


def test_too_few_vertices_per_bin_is_refused(small_bunny):
    sphere = meshmark.data.load("sphere")  # 642 vertices, nearly equal norms: empty bins
    with pytest.raises(InsufficientVerticesError, match=r"fewer than 3 vertices.*n_bins=64"):
        get_scheme("cho-1").embed(sphere, KEY)
    with pytest.raises(InsufficientVerticesError, match="use fewer bins"):
        get_scheme("cho-2", n_bins=512).embed(small_bunny, KEY)


def test_detection_with_no_readable_bin_is_an_error(small_bunny):
    scheme = get_scheme("cho-1", min_bin_vertices=10**6)
    prepared = scheme.prepare(small_bunny)
    assert prepared.n_usable == 0 and not prepared.bits.any()
    with pytest.raises(ConfigError, match="nothing to score"):
        scheme.detect(small_bunny, KEY, prepared=prepared)
