"""Shared fixtures: shipped meshes, and helpers for similarity transforms and radial moves."""

from __future__ import annotations

import numpy as np
import pytest

import meshmark
from meshmark import data


@pytest.fixture(scope="session")
def bunny() -> meshmark.Mesh:
    return data.load("bunny")


@pytest.fixture(scope="session")
def small_bunny() -> meshmark.Mesh:
    return data.load("bunny-small")


def random_similarity(rng: np.random.Generator, scale: float):
    """A random rotation matrix, translation and the given uniform scale."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q, rng.normal(size=3) * 10.0, scale


def apply_similarity(mesh: meshmark.Mesh, rotation, translation, scale) -> meshmark.Mesh:
    return mesh.with_vertices(scale * mesh.vertices @ rotation.T + translation)


def moved_along_rays(original: np.ndarray, marked: np.ndarray, centre) -> np.ndarray:
    """Assert that vertices moved only along rays from ``centre``, with some but not all
    moved; return (before, after, moved mask) relative to the centre."""
    centre = np.asarray(centre, dtype=np.float64)
    before, after = original - centre, marked - centre
    moved = np.linalg.norm(after - before, axis=1) > 0
    assert 0 < moved.sum() < original.shape[0]
    # moved only along rays from the centre: the cross product vanishes
    cross = np.linalg.norm(np.cross(before[moved], after[moved]), axis=1)
    scale = np.linalg.norm(before[moved], axis=1) * np.linalg.norm(after[moved], axis=1)
    assert np.max(cross / scale) < 1e-12
    return before, after, moved
