"""Resampling attacks through pymeshlab: ``subdivide`` and ``remesh``."""

from __future__ import annotations

import numpy as np

from meshmark.mesh import Mesh
from meshmark.metrics import bbox_diagonal
from meshmark.params import param

from ._pymeshlab import run_filter
from .base import (
    RawResult,
    register_attack,
)
from .helpers import drop_unreferenced, require_faces

SUBDIVISION_METHODS = ("midpoint", "loop", "butterfly")


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean length of the unique undirected edges (mesh units).

    Examples
    --------
    >>> V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> round(mean_edge_length(V, np.array([[0, 1, 2]])), 6)
    1.138071
    """
    edges = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    return float(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1).mean())


def _midpoint_split(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One midpoint subdivision: every edge split at its middle, each triangle into four.

    The old vertices keep their indices; the midpoints follow, one per unique edge.
    """
    n = vertices.shape[0]
    F = np.asarray(faces, dtype=np.int64)
    first = F.ravel()
    second = F[:, [1, 2, 0]].ravel()
    keys = np.minimum(first, second) * n + np.maximum(first, second)
    unique, inverse = np.unique(keys, return_inverse=True)
    u, v = unique // n, unique % n
    midpoints = 0.5 * (vertices[u] + vertices[v])
    m = (n + inverse).reshape(-1, 3)  # midpoints of edges ab, bc, ca
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = m[:, 0], m[:, 1], m[:, 2]
    new_faces = np.concatenate(
        [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]
    )
    return np.vstack([vertices, midpoints]), new_faces


@register_attack(
    "subdivide",
    levels=[1, 2],
    level_range=(1, 3),
    integer=True,
    level_unit="iterations",
    randomised=False,
    keeps_vertex_order=False,
    params=[param("method", "str", "midpoint (numpy, any triangle mesh), loop or butterfly (pymeshlab, "
                  "two-manifold meshes)", choices=SUBDIVISION_METHODS)],
)
def subdivide(mesh: Mesh, level: int, *, seed: int = 0, method: str = "midpoint") -> RawResult:
    """Subdivision surface: midpoint (numpy), Loop or butterfly (pymeshlab).

    Every edge is split (``threshold=PercentageValue(0)``; pymeshlab's default of 1%
    would leave edges shorter than 1% of the diagonal, i.e. nearly all edges of a dense
    mesh, unsplit), so on a closed manifold mesh each iteration multiplies the faces by
    4 and adds one vertex per edge (``V ← V + E``).  Midpoint keeps the old vertices in
    place; Loop moves them (approximating); butterfly interpolates them.

    Parameters
    ----------
    mesh : Mesh
        A triangle mesh (Loop and butterfly need it two-manifold).
    level : int
        Iterations, 1..3 (each multiplies the face count by 4).
    seed : int
        Unused (deterministic); recorded in the facts.
    method : {"midpoint", "loop", "butterfly"}
        ``"midpoint"`` is computed here and accepts any triangle mesh (pymeshlab's
        midpoint filter refuses non-manifold ones, e.g. the shipped Dino); ``"loop"`` and
        ``"butterfly"`` are pymeshlab's ``meshing_surface_subdivision_<method>`` (Loop
        with its default ``loopweight='Loop'``) and need a two-manifold mesh.

    Returns
    -------
    (Mesh, dict)
        Facts add ``method``, ``vertex_factor`` and ``face_factor`` (output / input
        counts) and ``reached`` = ``face_factor``.

    Examples
    --------
    >>> import trimesh
    >>> from meshmark.mesh import Mesh
    >>> sphere = trimesh.creation.icosphere(1)
    >>> out, facts = subdivide(Mesh(sphere.vertices, sphere.faces), 1, method="loop")
    >>> facts["face_factor"]
    4.0
    """
    require_faces("subdivide", mesh)
    if method == "midpoint":  # numpy: the same surface, and any triangle mesh (non-manifold too)
        out_v, out_f = mesh.vertices, mesh.faces
        for _ in range(int(level)):
            out_v, out_f = _midpoint_split(out_v, out_f)
    else:
        out_v, out_f = run_filter(
            "subdivide",
            mesh.vertices,
            mesh.faces,
            f"meshing_surface_subdivision_{method}",
            iterations=int(level),
            threshold=("percentage", 0.0),
        )
    out_v, out_f = drop_unreferenced(out_v, out_f)
    face_factor = out_f.shape[0] / mesh.n_faces
    return out_v, out_f, {
        "reached": face_factor,
        "reached_unit": "face count factor",
        "method": method,
        "vertex_factor": out_v.shape[0] / mesh.n_vertices,
        "face_factor": face_factor,
    }


@register_attack(
    "remesh",
    levels=[1.0, 2.0],
    level_range=(0.2, 10.0),
    level_unit="target edge length in % of the bbox diagonal",
    randomised=False,
    keeps_vertex_order=False,
    params=[
        param("iterations", "int", "remeshing passes", low=1, high=100),
        param("feature_deg", "float", "crease angle above which edges are kept as features", unit="degrees",
              low=0, high=180),
        param("adaptive", "bool", "let the edge length adapt to curvature"),
    ],
)
def remesh(
    mesh: Mesh,
    level: float,
    *,
    seed: int = 0,
    iterations: int = 10,
    feature_deg: float = 30.0,
    adaptive: bool = False,
) -> RawResult:
    """Isotropic explicit remeshing (split / collapse / flip / relax / reproject) by pymeshlab.

    Calls ``meshing_isotropic_explicit_remeshing`` with ``targetlen`` =
    ``PercentageValue(level)`` (pymeshlab's percentages are of the bounding-box
    diagonal) and its other defaults (surface distance checked, max 1% of the diagonal).
    Every vertex is resampled, so the count and order change (``snr_db`` is NaN).
    Small targets on large meshes are slow: 0.5% on a 3.5k-vertex bunny takes ~8 s.

    Parameters
    ----------
    mesh : Mesh
        A triangle mesh.
    level : float
        Target edge length in % of the bounding-box diagonal, 0.2..10 (e.g. 0.5..5).
        Default levels 1 and 2.
    seed : int
        Unused (deterministic); recorded in the facts.
    iterations : int
        Remeshing passes, 1..100 (pymeshlab default 10).
    feature_deg : float
        Crease angle in degrees (0..180) above which edges are kept as features.
    adaptive : bool
        Let the edge length adapt to curvature (pymeshlab's ``adaptive``).

    Returns
    -------
    (Mesh, dict)
        Facts add ``target_edge_length`` (mesh units), ``mean_edge_length_in`` and
        ``mean_edge_length_out`` (mesh units) and ``reached`` = the output's mean edge
        length in % of the input's bounding-box diagonal.

    Examples
    --------
    >>> import trimesh
    >>> from meshmark.mesh import Mesh
    >>> sphere = trimesh.creation.icosphere(3)
    >>> out, facts = remesh(Mesh(sphere.vertices, sphere.faces), 5.0, iterations=3)
    >>> bool(facts["mean_edge_length_out"] > facts["mean_edge_length_in"])
    True
    """
    require_faces("remesh", mesh)
    out_v, out_f = run_filter(
        "remesh",
        mesh.vertices,
        mesh.faces,
        "meshing_isotropic_explicit_remeshing",
        targetlen=("percentage", float(level)),
        iterations=iterations,
        featuredeg=feature_deg,
        adaptive=adaptive,
    )
    out_v, out_f = drop_unreferenced(out_v, out_f)
    diagonal = bbox_diagonal(mesh.vertices)
    length_out = mean_edge_length(out_v, out_f)
    return out_v, out_f, {
        "reached": 100.0 * length_out / diagonal,
        "reached_unit": "mean edge length in % of the bbox diagonal",
        "target_edge_length": level / 100.0 * diagonal,
        "mean_edge_length_in": mean_edge_length(mesh.vertices, mesh.faces),
        "mean_edge_length_out": length_out,
    }
