"""Frame, keys, metrics and mesh validation."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import apply_similarity, random_similarity

import meshmark
from meshmark.errors import ConfigError, InvalidMeshError
from meshmark.frame import axis_angle_deg, canonical_frame
from meshmark.keys import canonical_key, key_fingerprint, key_streams
from meshmark.metrics import centred_snr_db, displacement, distortion, hausdorff, snr_db


def test_snr_eq30_known_values():
    V = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    noisy = V.copy()
    noisy[0, 0] += 0.01  # energy 14, distortion 1e-4
    assert snr_db(V, noisy) == pytest.approx(10 * np.log10(14 / 1e-4))
    assert snr_db(V, noisy, scale=20) == pytest.approx(2 * snr_db(V, noisy))
    centred = V - V.mean(axis=0)
    assert centred_snr_db(V, noisy) == pytest.approx(10 * np.log10(np.sum(centred**2) / 1e-4))
    # eq 30 depends on where the model sits; the centred SNR does not
    assert snr_db(V + 100, noisy + 100) > snr_db(V, noisy)
    assert centred_snr_db(V + 100, noisy + 100) == pytest.approx(centred_snr_db(V, noisy))
    assert snr_db(V, V) == float("inf")
    with pytest.raises(InvalidMeshError, match="same shape"):
        snr_db(V, V[:2])


def test_displacement_and_hausdorff(small_bunny):
    moved = small_bunny.vertices.copy()
    moved[10] += [0.0, 0.0, 0.01]
    other = small_bunny.with_vertices(moved)
    stats = displacement(small_bunny, other)
    diag = np.linalg.norm(np.ptp(small_bunny.vertices, axis=0))
    assert stats["moved"] == 1 and stats["max"] == pytest.approx(0.01 / diag)
    assert stats["rms"] == pytest.approx(0.01 / diag / np.sqrt(small_bunny.n_vertices))
    h = hausdorff(small_bunny, other)
    assert 0 < h <= 0.01 / diag * 1.0001
    assert hausdorff(small_bunny, small_bunny) < 1e-12


def test_distortion_equals_the_single_metrics(small_bunny):
    rng = np.random.default_rng(5)
    other = small_bunny.with_vertices(small_bunny.vertices + rng.normal(0, 1e-3, small_bunny.vertices.shape))
    together = distortion(small_bunny, other)
    assert together["snr_db"] == snr_db(small_bunny, other)
    assert together["centred_snr_db"] == centred_snr_db(small_bunny, other)
    assert {k: together[k] for k in ("rms", "max", "moved")} == displacement(small_bunny, other)
    assert distortion(small_bunny, small_bunny)["snr_db"] == float("inf")
    with pytest.raises(InvalidMeshError, match="distortion needs two"):
        distortion(small_bunny, small_bunny.vertices[:5])


@pytest.mark.parametrize("kind", ["vertex", "area", "volume"])
def test_frame_kinds_are_similarity_equivariant(small_bunny, kind):
    frame = canonical_frame(small_bunny.vertices, small_bunny.faces, kind=kind)
    rotation, translation, scale = random_similarity(np.random.default_rng(3), 7.0)
    moved = apply_similarity(small_bunny, rotation, translation, scale)
    frame2 = canonical_frame(moved.vertices, moved.faces, kind=kind)
    assert np.allclose(frame2.centre, scale * rotation @ frame.centre + translation)
    # solid moments cancel more digits (second moment minus centre outer product)
    assert axis_angle_deg(frame2.principal_axis, rotation @ frame.principal_axis) < 1e-5
    assert np.allclose(frame2.eigenvalues, scale**2 * frame.eigenvalues)


def test_area_frame_is_the_surface_moments(small_bunny):
    """Centre and covariance of kind="area" against the per-face formula written out in (m, 3)
    products: centroid s/3 and second moment (a aᵀ + b bᵀ + c cᵀ + s sᵀ)/12, area-weighted."""
    from meshmark.frame import _moments

    V, F = small_bunny.vertices, small_bunny.faces
    a, b, c = (V[F[:, k]] for k in range(3))
    w = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    s = a + b + c
    centre = w @ s / (3 * w.sum())
    second = sum(np.einsum("i,ij,ik->jk", w, x, x) for x in (a, b, c, s)) / (12 * w.sum())
    got_centre, got_cov = _moments(V, F, "area", "bunny-small")
    np.testing.assert_allclose(got_centre, centre, rtol=0, atol=1e-14 * abs(V).max())
    np.testing.assert_allclose(got_cov, second - np.outer(centre, centre), rtol=0,
                               atol=1e-12 * abs(V).max() ** 2)


def test_volume_frame_needs_closed_mesh(bunny):
    with pytest.raises(ConfigError, match="closed mesh"):
        canonical_frame(bunny.vertices, bunny.faces, kind="volume")
    with pytest.raises(ConfigError, match="unknown frame kind"):
        canonical_frame(bunny.vertices, bunny.faces, kind="nope")


def test_spherical_coordinates_and_flip(small_bunny):
    frame = canonical_frame(small_bunny.vertices)
    r, theta, _ = frame.spherical(small_bunny.vertices)
    _, theta_flipped, _ = frame.spherical(small_bunny.vertices, flip=True)
    assert np.allclose(theta + theta_flipped, np.pi)
    assert np.allclose(r, np.linalg.norm(small_bunny.vertices - frame.centre, axis=1))
    assert theta.min() >= 0 and theta.max() <= np.pi


def test_keys_canonical_and_fingerprint():
    assert canonical_key(42) == canonical_key("42") == "42"
    assert canonical_key(np.int64(7)) == "7"
    for bad in (None, 1.5, True, b"x", ""):
        with pytest.raises(ConfigError):
            canonical_key(bad)
    assert key_fingerprint("alice") != key_fingerprint("bob")
    assert "alice" not in key_fingerprint("alice") and len(key_fingerprint("alice")) == 16
    a = key_streams("spoa", "k")[0].uniform(5)
    b = key_streams("poa", "k")[0].uniform(5)
    assert not np.array_equal(a, b)  # the scheme name is part of the seed
    positions, labels = key_streams("spoa", "k")
    assert not np.array_equal(positions.uniform(5), labels.uniform(5))  # independent streams


def test_mesh_validation_messages():
    with pytest.raises(InvalidMeshError, match="NaN or infinite"):
        meshmark.Mesh(np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), [[0, 1, 2]], "m.off")
    with pytest.raises(InvalidMeshError, match="out of range"):
        meshmark.Mesh(np.eye(3), [[0, 1, 3]])
    with pytest.raises(InvalidMeshError, match="only triangles"):
        meshmark.Mesh(np.eye(4)[:, :3], [[0, 1, 2, 3]])
    with pytest.raises(InvalidMeshError, match="no vertices"):
        meshmark.Mesh(np.zeros((0, 3)), [])
