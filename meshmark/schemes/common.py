"""Pieces shared by the schemes: their common parameters, radial moves and the embedding report."""

from __future__ import annotations

import weakref
from dataclasses import replace

import numpy as np

from ..errors import ConfigError
from ..frame import FRAME_KINDS, Frame, canonical_frame
from ..mesh import Mesh
from ..metrics import distortion
from ..operators import build_operator, operator_choices, operator_parameters
from ..params import Param, did_you_mean, show, table
from ..rows import norms
from .base import EmbedReport

# ---- parameters POA and the SPOA family share ------------------------------------------------
OPERATOR = Param(
    "operator", "str", "mean",
    "the neighbourhood operator H that predicts r: mean (eq 11), bezier (eq 14), quadric (eq 15), "
    "median, knn, heat, cotan", choices=operator_choices,
)
OPERATOR_PARAMS = Param(
    "operator_params", "dict", {},
    "the operator's own parameters, each as operator_params.NAME=VALUE (e.g. operator_params.k=8 "
    "for knn; listed below)",
)
FRAME = Param(
    "frame", "str", "vertex",
    "the canonical frame: vertex (the paper's vertex mean and covariance), area (surface moments) "
    "or volume (solid moments)", choices=FRAME_KINDS,
)
MIN_EIGENGAP = Param(
    "min_eigengap", "float", 1e-3,
    "smallest relative gap of the two largest eigenvalues: below it the principal axis is "
    "ill-defined and the mesh is refused", low=0,
)


def checked_operator_params(owner: str, operator: str, given: dict) -> dict:
    """``operator_params`` checked against the operator's parameters (:func:`operator_parameters`:
    names and values; what depends on the mesh is checked when the operator is built on it); an
    unknown name suggests the nearest one, or names the operators that have it."""
    accepted = operator_parameters(operator)
    checked = {}
    for name, value in given.items():
        if name in accepted:
            spec = replace(accepted[name], name=f"operator_params.{name}")
            normal = spec.check(value, owner, f"meshmark schemes {owner}")
            # a choice in its own case; a number as given (the parameters name the task ids of a sweep)
            checked[name] = normal if isinstance(normal, str) else value
            continue
        hint = did_you_mean(f"operator_params.{name}", [f"operator_params.{k}" for k in accepted])
        if not hint:
            others = [op for op in operator_choices() if name in operator_parameters(op)]
            hint = f" ({name} is a parameter of operator {', '.join(others)})" if others else ""
        listed = ", ".join(f"{k}={show(v.default)}" for k, v in accepted.items()) or "none"
        raise ConfigError(
            f"{owner}: operator {operator} has no parameter {name} (operator_params.{name} = {show(value)})"
            f"{hint}; its parameters: {listed}; see meshmark schemes {owner}"
        )
    return checked


def operator_notes() -> list[str]:
    """Lines for ``meshmark schemes NAME``: every operator and its own parameters."""
    lines = ["", "operators (operator=NAME) and their own parameters (operator_params.NAME=VALUE):"]
    for name in operator_choices():
        own = operator_parameters(name)
        lines.append(f"  {name}:" + ("" if own else " (none)"))
        if own:
            lines.append(table(own.values(), indent="    "))
    return lines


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
