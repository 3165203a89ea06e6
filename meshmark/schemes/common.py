"""Pieces shared by the schemes: radial moves and the embedding report."""

from __future__ import annotations

import weakref

import numpy as np

from ..frame import Frame, canonical_frame
from ..mesh import Mesh
from ..metrics import distortion
from ..operators import build_operator
from ..rows import norms
from .base import EmbedReport


def radial_move(
    vertices: np.ndarray,
    index: np.ndarray,
    new_radius: np.ndarray,
    anchor: np.ndarray,
    frame: Frame,
) -> None:
    """Move ``vertices[index]`` in place along rays from ``anchor`` so that their distance
    from ``frame.centre`` becomes ``new_radius``.

    Moving along rays from a fixed anchor (the original mesh's centre) keeps the
    embedding a pure change of ``r`` even when the frame of the mesh being
    watermarked drifts slightly between passes; to first order the change of the
    distance from the drifted centre equals the move.
    """
    v = vertices[index]
    ray = v - anchor
    ray_len = norms(ray)
    unit = ray / ray_len[:, None]
    rel = v - frame.centre
    r_now = norms(rel)
    cosine = np.einsum("ij,ij->i", unit, rel) / r_now
    step = (new_radius - r_now) / cosine
    vertices[index] = anchor + unit * (ray_len + step)[:, None]


def make_report(
    scheme, original: Mesh, marked: Mesh, *, iterations: int, ratio: float, converged: bool,
    centre: np.ndarray, details: dict,
) -> EmbedReport:
    moved = distortion(original, marked)
    return EmbedReport(
        scheme=scheme.name,
        params=dict(scheme.params),
        snr_db=moved["snr_db"],
        centred_snr_db=moved["centred_snr_db"],
        rms_displacement=moved["rms"],
        max_displacement=moved["max"],
        moved_vertices=moved["moved"],
        iterations=int(iterations),
        ratio=float(ratio),
        converged=bool(converged),
        centre=[float(x) for x in centre],
        details=details,
    )


def cached_operator(scheme, mesh: Mesh):
    """The scheme's neighbourhood operator for ``mesh``, built once per mesh object.

    A sweep embeds many keys in one mesh; meshes are immutable, so the cache is keyed by
    identity and an entry dies with its mesh.
    """
    cache = scheme.__dict__.setdefault("_operator_cache", weakref.WeakKeyDictionary())
    op = cache.get(mesh)
    if op is None:
        params = scheme.params
        op = cache[mesh] = build_operator(
            params["operator"], mesh.vertices, mesh.faces, **params["operator_params"]
        )
    return op


def cached_embedding_operator(scheme, mesh: Mesh, centre: np.ndarray):
    """The operator an embedding of ``mesh`` uses (:meth:`NeighbourhoodOperator.linearised` at the
    mesh's points relative to its frame ``centre``), built once per mesh object."""
    cache = scheme.__dict__.setdefault("_embedding_operator_cache", weakref.WeakKeyDictionary())
    op = cache.get(mesh)
    if op is None:
        op = cache[mesh] = cached_operator(scheme, mesh).linearised(mesh.vertices - centre)
    return op


def scheme_frame(scheme, vertices: np.ndarray, faces: np.ndarray, name: str) -> Frame:
    """The canonical frame a scheme's ``frame`` and ``min_eigengap`` parameters ask for."""
    params = scheme.params
    return canonical_frame(
        vertices, faces, kind=params["frame"], min_eigengap=params["min_eigengap"], name=name
    )
