"""Quadric edge-collapse decimation (Garland–Heckbert) to a share of VERTICES removed.

Both backends count faces, not vertices (fast-simplification's ``target_count`` /
``target_reduction`` and pymeshlab's ``targetfacenum`` / ``targetperc``, the latter two in
opposite senses).  The attack therefore searches the face target: it starts from the
input's faces-per-vertex ratio (≈ 2 on a closed mesh, by Euler's formula) and corrects
it with secant steps on the vertex count reached until that count is within 0.1% of the
target (at most 8 decimations; one or two suffice on the shipped meshes).

fast-simplification's collapses come in an order that does not depend on its face target, so
while numba is loaded :func:`simplify_levels` decimates a mesh once, to the deepest of the levels
asked, and reads every shallower face target off that run (:mod:`attacks.compiled_decimation`):
the same vertices and faces, bit for bit, as one call per target.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from meshmark import compiled
from meshmark.errors import ConfigError, require
from meshmark.geometry import boundary_vertices
from meshmark.mesh import Mesh
from meshmark.params import param

from ._pymeshlab import run_filter
from .base import (
    AttackFailedError,
    RawResult,
    register_attack,
    register_levels,
)
from .helpers import drop_unreferenced, require_faces

BACKENDS = ("fast-simplification", "pymeshlab")
#: the search stops once the vertex count is this close to its target (share of n)
SEARCH_TOLERANCE = 0.001
MAX_DECIMATIONS = 8
#: with numba loaded, meshes this large have their levels read off one decimation
REPLAY_MIN_VERTICES = 2000
#: the one decimation goes this share of faces below the deepest level's first face target, so
#: that the search's next steps are read off it too
REPLAY_MARGIN = 0.01

# fast-simplification keeps state in its C++ module: serialise calls from threads.
_FAST_SIMPLIFICATION_LOCK = threading.Lock()


def _fast_simplification(vertices: np.ndarray, faces: np.ndarray, target_faces: int,
                         options: dict[str, Any], collapses: bool = False):
    fast_simplification = require("fast_simplification", "attack 'simplify'")
    with _FAST_SIMPLIFICATION_LOCK:
        return fast_simplification.simplify(
            vertices,
            faces.astype(np.int32),
            target_count=target_faces,
            agg=options["aggressiveness"],
            preserve_border=options["preserve_boundary"],
            return_collapses=collapses,
        )


def _decimate(
    vertices: np.ndarray,
    faces: np.ndarray,
    target_faces: int,
    backend: str,
    options: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray]:
    if backend == "fast-simplification":
        out_v, out_f = _fast_simplification(vertices, faces, target_faces, options)
        out_v = np.asarray(out_v, dtype=np.float64)
        out_f = np.asarray(out_f, dtype=np.int64).reshape(-1, 3)
    else:
        out_v, out_f = run_filter(
            "simplify",
            vertices,
            faces,
            "meshing_decimation_quadric_edge_collapse",
            targetfacenum=int(target_faces),
            preserveboundary=options["preserve_boundary"],
            preservetopology=options["preserve_topology"],
            optimalplacement=options["optimal_placement"],
            autoclean=True,
        )
    return drop_unreferenced(out_v, out_f)


class _Replay:
    """One fast-simplification run to ``target`` faces, read at any face target at or above it
    (:mod:`attacks.compiled_decimation`).  ``exact`` is whether the replay of all its collapses
    gave the run's own vertices and faces bit for bit; only then is it used."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, target: int, options: dict[str, Any]):
        from . import compiled_decimation as kernels

        self.kernels, self.target = kernels, target
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        n = self.vertices.shape[0]
        out_v, out_f, collapses = _fast_simplification(self.vertices, self.faces, target, options,
                                                       collapses=True)
        self.collapses = np.ascontiguousarray(np.asarray(collapses, dtype=np.int64).reshape(-1, 2))
        border = boundary_vertices(self.faces, n)  # the library's border flags
        self.points = kernels.collapse_positions(self.vertices, self.faces, self.collapses, border)
        self.parent, self.when = kernels.collapse_forest(self.collapses, n)
        self.deaths = kernels.face_deaths(self.faces, self.parent, self.when, self.collapses.shape[0])
        self.sorted_deaths = np.sort(self.deaths)
        run = drop_unreferenced(np.asarray(out_v, dtype=np.float64),
                                np.asarray(out_f, dtype=np.int64).reshape(-1, 3))
        replayed = self.state(self.collapses.shape[0])
        self.exact = all(a.shape == b.shape and np.array_equal(a, b)
                         for a, b in zip(run, replayed, strict=True))

    def collapses_for(self, target: int) -> int:
        """How many collapses a run to ``target`` faces makes: it stops after the first that
        leaves ``target`` faces or fewer."""
        need = self.faces.shape[0] - target
        if need <= 0:
            return 0
        return min(int(self.sorted_deaths[need - 1]) + 1, self.collapses.shape[0])

    def state(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        # the kernel keeps only the vertices its faces use, as drop_unreferenced would
        return self.kernels.state_after(self.vertices, self.faces, self.collapses, self.points,
                                        self.deaths, self.parent, self.when, k)

    def at(self, target: int) -> tuple[np.ndarray, np.ndarray]:
        """What ``_decimate`` gives for ``target`` faces (``target >= self.target``)."""
        return self.state(self.collapses_for(target))


def _backend_options(
    backend: str,
    preserve_boundary: bool,
    preserve_topology: bool | None,
    optimal_placement: bool | None,
    aggressiveness: float | None,
) -> dict[str, Any]:
    if backend == "fast-simplification":
        for name, value in (
            ("preserve_topology", preserve_topology),
            ("optimal_placement", optimal_placement),
        ):
            if value is not None:
                raise ConfigError(
                    f"attack 'simplify': {name} applies only to backend='pymeshlab'"
                )
        agg = 7.0 if aggressiveness is None else aggressiveness
        return {
            "preserve_boundary": preserve_boundary,
            "aggressiveness": float(agg),
        }
    if aggressiveness is not None:
        raise ConfigError(
            "attack 'simplify': aggressiveness applies only to backend='fast-simplification'"
        )
    return {
        "preserve_boundary": preserve_boundary,
        "preserve_topology": False if preserve_topology is None else preserve_topology,
        "optimal_placement": True if optimal_placement is None else optimal_placement,
    }


@register_attack(
    "simplify",
    levels=[0.1, 0.2, 0.3, 0.4, 0.5],
    level_range=(0.0, 0.9),
    level_unit="share of vertices removed",
    randomised=False,
    keeps_vertex_order=False,
    params=[
        param("backend", "str", "the decimator: fast-simplification (Fast Quadric Mesh Simplification) or "
              "pymeshlab (MeshLab's quadric edge collapse)", choices=BACKENDS),
        param("tolerance", "float", "largest accepted |reached - level|, as a share of the vertices",
              low=0, high=0.5, open_low=True),
        param("preserve_boundary", "bool", "keep open boundaries"),
        param("preserve_topology", "bool", "pymeshlab only: refuse collapses that change the topology "
              "(default false)", also=(None,)),
        param("optimal_placement", "bool", "pymeshlab only: put a merged vertex at the quadric's optimum "
              "(default true)", also=(None,)),
        param("aggressiveness", "float", "fast-simplification only: its agg (default 7)", low=0, high=10,
              also=(None,)),
    ],
)
def simplify(
    mesh: Mesh,
    level: float,
    *,
    seed: int = 0,
    backend: str = "fast-simplification",
    tolerance: float = 0.01,
    preserve_boundary: bool = False,
    preserve_topology: bool | None = None,
    optimal_placement: bool | None = None,
    aggressiveness: float | None = None,
) -> RawResult:
    """Quadric edge-collapse decimation removing a share ``level`` of the vertices.

    The output has ``round((1 − level) · n)`` vertices up to the search tolerance (see
    the module docstring); unreferenced vertices are removed (input vertices without a
    face count as removed).  ``level = 0`` returns an unchanged copy.  The output vertex
    order is the backend's, so ``snr_db`` is NaN.  Deterministic: ``seed`` is unused.

    fast-simplification is not thread-safe: calls are serialised by a lock; run
    parallel attacks in processes, not threads.

    Parameters
    ----------
    mesh : Mesh
        A triangle mesh.
    level : float
        Share of vertices removed, 0..0.9 (dimensionless). Default levels 0.1..0.5.
    seed : int
        Unused; recorded in the facts.
    backend : {"fast-simplification", "pymeshlab"}
        ``"fast-simplification"`` (default; Fast Quadric Mesh Simplification) or
        ``"pymeshlab"`` (MeshLab's ``meshing_decimation_quadric_edge_collapse`` with
        ``qualitythr=0.3``, ``planarquadric=False``, ``autoclean=True``).
    tolerance : float
        Largest accepted |reached − level| (absolute share), in (0, 0.5]; default 0.01.
        :class:`~attacks.base.AttackFailedError` is raised if the decimation cannot get
        that close.
    preserve_boundary : bool
        Keep open boundaries (both backends; fast-simplification's ``preserve_border``,
        pymeshlab's ``preserveboundary``). Default False.
    preserve_topology : bool, optional
        pymeshlab only: refuse collapses that change the topology (``preservetopology``).
        Default False.
    optimal_placement : bool, optional
        pymeshlab only: put the merged vertex at the quadric's optimum rather than on an
        endpoint (``optimalplacement``). Default True.
    aggressiveness : float, optional
        fast-simplification only: its ``agg`` in [0, 10]. Default 7.

    Returns
    -------
    (Mesh, dict)
        Facts add ``backend``, ``target_vertices``, ``target_faces`` (the face target of
        the kept decimation), ``target_reduction`` (the same as a face share removed),
        ``face_share_removed``, ``n_decimations`` and ``reached`` = vertex share removed.

    Examples
    --------
    >>> import trimesh
    >>> from meshmark.mesh import Mesh
    >>> sphere = trimesh.creation.icosphere(3)
    >>> out, facts = simplify(Mesh(sphere.vertices, sphere.faces), 0.5)
    >>> abs(facts["reached"] - 0.5) <= 0.01
    True
    """
    require_faces("simplify", mesh)
    options = _backend_options(
        backend, preserve_boundary, preserve_topology, optimal_placement, aggressiveness
    )
    return _search(mesh, level, backend, tolerance,
                   lambda target: _decimate(mesh.vertices, mesh.faces, target, backend, options),
                   preserve_boundary)


def _target_vertices(mesh: Mesh, level: float) -> int:
    return int(round((1.0 - level) * mesh.n_vertices))


def _first_face_target(mesh: Mesh, target_vertices: int) -> tuple[float, int]:
    """The mesh's faces per used vertex and the first face target the search tries."""
    faces_per_vertex = mesh.n_faces / int(mesh.referenced().sum())
    return faces_per_vertex, int(np.clip(round(target_vertices * faces_per_vertex), 1, mesh.n_faces))


def _search(mesh: Mesh, level: float, backend: str, tolerance: float, decimate,
            preserve_boundary: bool) -> RawResult:
    """The decimation whose vertex count is nearest ``level``'s, by secant steps on the face
    target (see the module docstring); ``decimate(target_faces)`` decimates the mesh."""
    n_in, m_in = mesh.n_vertices, mesh.n_faces
    target_vertices = _target_vertices(mesh, level)
    base_facts = {"backend": backend, "target_vertices": target_vertices}
    if level == 0:
        return mesh.vertices.copy(), mesh.faces.copy(), {
            **base_facts,
            "reached": 0.0,
            "reached_unit": "share of vertices removed",
            "target_faces": m_in,
            "target_reduction": 0.0,
            "face_share_removed": 0.0,
            "n_decimations": 0,
            "vertex_order_kept": True,
        }

    faces_per_vertex, target_faces = _first_face_target(mesh, target_vertices)
    stop_within = max(1, int(SEARCH_TOLERANCE * n_in))
    tried: dict[int, int] = {}
    best: tuple[int, int, np.ndarray, np.ndarray] | None = None  # (|error|, target, V, F)
    previous: tuple[int, int] | None = None
    for _ in range(MAX_DECIMATIONS):
        out_v, out_f = decimate(target_faces)
        reached_count = out_v.shape[0]
        tried[target_faces] = reached_count
        error = reached_count - target_vertices
        if best is None or abs(error) < best[0]:
            best = (abs(error), target_faces, out_v, out_f)
        if abs(error) <= stop_within:
            break
        # Secant step on "vertices reached vs face target"; the ratio seeds the slope.
        slope = 1.0 / faces_per_vertex
        if previous is not None and previous[0] != target_faces:
            secant = (reached_count - previous[1]) / (target_faces - previous[0])
            if secant > 0:
                slope = secant
        previous = (target_faces, reached_count)
        next_target = int(np.clip(round(target_faces - error / slope), 1, m_in))
        if next_target in tried:
            step = -1 if error > 0 else 1
            while next_target in tried and 1 <= next_target + step <= m_in:
                next_target += step
            if next_target in tried:
                break
        target_faces = next_target
    assert best is not None
    _, kept_target, out_v, out_f = best
    reached = 1.0 - out_v.shape[0] / n_in
    if abs(reached - level) > tolerance:
        raise AttackFailedError(
            f"attack 'simplify' ({backend}) on {mesh.name} ({n_in:,} vertices): reached a vertex "
            f"share of {reached:.4f} removed after {len(tried)} decimations, more than "
            f"{tolerance:g} from the {level:g} asked; try the other backend"
            + (" or preserve_boundary=False" if preserve_boundary else "")
        )
    return out_v, out_f, {
        **base_facts,
        "reached": reached,
        "reached_unit": "share of vertices removed",
        "target_faces": kept_target,
        "target_reduction": 1.0 - kept_target / m_in,
        "face_share_removed": 1.0 - out_f.shape[0] / m_in,
        "n_decimations": len(tried),
    }


@register_levels("simplify")
def simplify_levels(mesh: Mesh, levels: list[float], *, seeds: list[int], **params: Any) -> list[RawResult]:
    """:func:`simplify` at each of ``levels``, the same results; with fast-simplification and
    numba loaded, from one decimation to the deepest level (see the module docstring).
    ``seeds`` are unused (the decimation is deterministic); ``params``: every parameter of
    :func:`simplify`, checked (``apply_attack_levels`` fills in the defaults)."""
    require_faces("simplify", mesh)
    backend, tolerance = params["backend"], params["tolerance"]
    options = _backend_options(backend, params["preserve_boundary"], params["preserve_topology"],
                               params["optimal_placement"], params["aggressiveness"])

    def direct(target: int) -> tuple[np.ndarray, np.ndarray]:
        return _decimate(mesh.vertices, mesh.faces, target, backend, options)

    decimate = direct
    if (backend == "fast-simplification" and sum(level > 0 for level in levels) > 1
            and compiled.active(mesh.n_vertices, REPLAY_MIN_VERTICES)):
        _, deepest = _first_face_target(mesh, _target_vertices(mesh, max(levels)))
        replay = _Replay(mesh.vertices, mesh.faces, max(1, int(deepest * (1.0 - REPLAY_MARGIN))), options)
        if replay.exact:
            def decimate(target: int) -> tuple[np.ndarray, np.ndarray]:
                return replay.at(target) if target >= replay.target else direct(target)
    boundary = params["preserve_boundary"]
    return [_search(mesh, level, backend, tolerance, decimate, boundary) for level in levels]
