"""Attacks on the coordinate signal: ``noise``, ``smooth``, ``quantize``, ``file``.

All four keep the vertex count, the vertex order and the faces, so their facts carry
the eq-30 SNR of the attack itself.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from meshmark.errors import ConfigError
from meshmark.mesh import Mesh
from meshmark.metrics import bbox_diagonal, snr_db
from meshmark.params import param

from .base import (
    RawResult,
    register_attack,
)
from .helpers import mean_centroid_distance, require_faces

if TYPE_CHECKING:  # imported where used: a sweep's parent checks these attacks without scipy.sparse
    import scipy.sparse as sp

# ------------------------------------------------------------------------------ noise


def _check_noise(level: float, params: dict) -> None:
    """An amplitude is a percentage: at most 100."""
    if params.get("mode") == "amplitude" and level is not None and level > 100.0:
        raise ConfigError(
            f"attack 'noise': level {level!r} is outside the valid range for "
            "mode='amplitude'; valid: numbers 0..100 (% of the mean vertex distance "
            "to the vertex mean)"
        )


@register_attack(
    "noise",
    check=_check_noise,
    levels=[40.0, 50.0, 60.0],
    level_range=(0.0, 200.0),
    level_unit="target SNR in dB (mode='snr') or amplitude in % (mode='amplitude')",
    params=[
        param("distribution", "str", "the noise's shape before scaling (uniform: on [-1, 1] per coordinate)",
              choices=("gaussian", "uniform")),
        param("mode", "str", "how the level is read: snr (the target SNR of eq 30, dB) or amplitude (% of "
              "the mean vertex distance to the vertex mean)", choices=("snr", "amplitude")),
    ],
)
def noise(
    mesh: Mesh,
    level: float,
    *,
    seed: int = 0,
    distribution: str = "gaussian",
    mode: str = "snr",
) -> RawResult:
    """Additive i.i.d. noise on every vertex coordinate.

    Parameters
    ----------
    mesh : Mesh
    level : float
        ``mode="snr"`` (default): the target SNR of eq 30 in dB, 0..200 (raw coordinates,
        ``10·log10(Σ‖v‖² / Σ‖v' − v‖²)``).  The drawn noise is scaled so that
        ``snr_db(original, noisy)`` equals ``level`` (to about 1e-9 dB below 150 dB).
        Default levels 40, 50, 60 dB.
        ``mode="amplitude"``: the amplitude as a percentage (0..100) of the mean vertex
        distance to the vertex mean (meshben levels 0.05, 0.1, 0.3, 0.5); it is the
        per-coordinate standard deviation (gaussian) or half-width (uniform).
    seed : int
        Draws the noise.
    distribution : {"gaussian", "uniform"}
        Shape of the noise before scaling (uniform is on [−1, 1] per coordinate).
    mode : {"snr", "amplitude"}
        How ``level`` is read.

    Returns
    -------
    (Mesh, dict)
        Facts add ``noise_rms`` (RMS per-coordinate displacement, mesh units),
        ``amplitude`` (std or half-width used, mesh units) and ``reached``: the eq-30 SNR
        reached in dB (``mode="snr"``) or the amplitude in % (``mode="amplitude"``).

    Examples
    --------
    >>> import numpy as np
    >>> from meshmark.mesh import Mesh
    >>> mesh = Mesh(np.random.default_rng(0).normal(size=(500, 3)) + 3, np.zeros((0, 3)))
    >>> out, facts = noise(mesh, 45.0, seed=1, distribution="uniform")
    >>> abs(facts["snr_db"] - 45.0) < 1e-9
    True
    """
    rng = np.random.default_rng(seed)
    V = mesh.vertices
    if distribution == "gaussian":
        draw = rng.standard_normal(V.shape)
    else:
        draw = rng.uniform(-1.0, 1.0, size=V.shape)

    if mode == "amplitude":  # at most 100: _check_noise
        amplitude = level / 100.0 * mean_centroid_distance(V)
        noisy = V + amplitude * draw
        reached = float(level)
    else:
        signal = float(np.sum(V * V))  # eq 30 numerator
        if signal == 0.0:
            raise ConfigError(
                f"attack 'noise': {mesh.name} has all vertices at the origin, so eq 30 has "
                "no signal; use mode='amplitude'"
            )
        target_energy = signal / 10.0 ** (level / 10.0)  # eq 30 solved for the noise energy
        amplitude = float(np.sqrt(target_energy / np.sum(draw * draw)))
        noisy = V + amplitude * draw
        # One correction for the rounding of V + noise (matters only at very high SNR).
        actual = noisy - V
        noisy = V + actual * np.sqrt(target_energy / np.sum(actual * actual))
        reached = snr_db(V, noisy)
    displacement = noisy - V
    return noisy, mesh.faces.copy(), {
        "reached": reached,
        "reached_unit": "eq-30 SNR in dB" if mode == "snr" else "amplitude in % of mean radius",
        "amplitude": amplitude,
        "noise_rms": float(np.sqrt(np.mean(displacement * displacement))),
    }


# ----------------------------------------------------------------------------- smooth


def uniform_laplacian(n_vertices: int, faces: np.ndarray) -> sp.csr_matrix:
    """Sparse uniform-weight Laplacian ``L = W − I`` of a triangle mesh.

    ``(L V)_i`` is the mean of vertex ``i``'s edge neighbours minus ``v_i``; rows of
    vertices without neighbours are zero (they never move).

    Examples
    --------
    >>> L = uniform_laplacian(3, np.array([[0, 1, 2]]))
    >>> L.toarray()[0].tolist()
    [-1.0, 0.5, 0.5]
    """
    import scipy.sparse as sp

    edges = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    adjacency = sp.csr_matrix(
        (np.ones(rows.size), (rows, cols)), shape=(n_vertices, n_vertices)
    )
    adjacency.data[:] = 1.0  # an edge shared by two faces was summed twice
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    has_neighbours = degree > 0
    inverse_degree = np.where(has_neighbours, 1.0 / np.where(has_neighbours, degree, 1.0), 0.0)
    mean_of_neighbours = sp.diags(inverse_degree) @ adjacency
    return (mean_of_neighbours - sp.diags(has_neighbours.astype(np.float64))).tocsr()


def laplacian_roughness(vertices: np.ndarray, laplacian: sp.csr_matrix) -> float:
    """Mean ``‖(L V)_i‖`` over vertices, relative to the bounding-box diagonal."""
    return float(np.linalg.norm(laplacian @ vertices, axis=1).mean() / bbox_diagonal(vertices))


@register_attack(
    "smooth",
    levels=[5, 10, 30, 50],
    level_range=(0, 1000),
    integer=True,
    level_unit="iterations",
    randomised=False,
    params=[
        param("method", "str", "laplacian (one λ step per iteration) or taubin (a λ step then a μ step)",
              choices=("laplacian", "taubin")),
        param("lam", "float", "the step λ", low=0, high=1, open_low=True),
        param("mu", "float", "taubin only: the negative step μ that inflates back", low=-1, high=0),
    ],
)
def smooth(
    mesh: Mesh,
    level: int,
    *,
    seed: int = 0,
    method: str = "laplacian",
    lam: float = 0.5,
    mu: float = -0.53,
) -> RawResult:
    """Laplacian or Taubin smoothing with uniform (umbrella) weights.

    One Laplacian iteration is ``V ← V + λ L V`` for all vertices at once (Jacobi), with
    ``L`` from :func:`uniform_laplacian`.  One Taubin iteration is a ``λ`` step followed
    by a ``μ`` step (``μ < 0`` inflates back, so the mesh shrinks much less).

    Parameters
    ----------
    mesh : Mesh
        Must have faces (the neighbourhoods come from the edges).
    level : int
        Number of iterations, 0..1000 (meshben levels 5, 10, 30, 50).
    seed : int
        Unused (deterministic); recorded in the facts.
    method : {"laplacian", "taubin"}
    lam : float
        Step λ in (0, 1]; default 0.5.
    mu : float
        Taubin's negative step μ in [−1, 0); default −0.53. Ignored by ``"laplacian"``.

    Returns
    -------
    (Mesh, dict)
        Facts add ``roughness_in`` and ``roughness_out`` (mean ‖L v‖ relative to the
        bounding-box diagonal) and ``reached`` = iterations done.

    Examples
    --------
    >>> import trimesh
    >>> from meshmark.mesh import Mesh
    >>> sphere = trimesh.creation.icosphere(2)
    >>> mesh = Mesh(sphere.vertices, sphere.faces)
    >>> out, facts = smooth(mesh, 5, method="taubin")
    >>> facts["roughness_out"] <= facts["roughness_in"], out.n_vertices == mesh.n_vertices
    (True, True)
    """
    require_faces("smooth", mesh)
    if method == "taubin" and mu == 0.0:
        raise ConfigError("attack 'smooth': mu=0 is not valid for method='taubin'; need mu < 0")
    L = uniform_laplacian(mesh.n_vertices, mesh.faces)
    steps = (lam,) if method == "laplacian" else (lam, mu)
    V = mesh.vertices.copy()
    for _ in range(level):
        for factor in steps:
            V = V + factor * (L @ V)
    return V, mesh.faces.copy(), {
        "reached": int(level),
        "reached_unit": "iterations",
        "roughness_in": laplacian_roughness(mesh.vertices, L),
        "roughness_out": laplacian_roughness(V, L),
    }


# --------------------------------------------------------------------------- quantize


@register_attack(
    "quantize",
    levels=[11, 10, 9, 8, 7],
    level_range=(1, 32),
    integer=True,
    level_unit="bits per axis",
    randomised=False,
)
def quantize(mesh: Mesh, level: int, *, seed: int = 0) -> RawResult:
    """Uniform coordinate quantisation to ``2**level`` levels per bounding-box axis.

    ``q = round((x − min) / (max − min) · (2^b − 1))`` per axis, mapped back to
    ``min + q · (max − min) / (2^b − 1)``; so each axis takes at most ``2^b`` distinct
    values and the bounding box is kept.  An axis with ``max == min`` is left alone.

    Parameters
    ----------
    mesh : Mesh
    level : int
        Bits ``b`` per axis, 1..32 (meshben levels 11, 10, 9, 8, 7).
    seed : int
        Unused (deterministic); recorded in the facts.

    Returns
    -------
    (Mesh, dict)
        Facts add ``step`` (quantisation step per axis, mesh units), ``distinct_per_axis``
        and ``reached`` = the largest number of distinct values on an axis.

    Examples
    --------
    >>> import numpy as np
    >>> from meshmark.mesh import Mesh
    >>> mesh = Mesh(np.random.default_rng(0).normal(size=(300, 3)), np.zeros((0, 3)))
    >>> out, facts = quantize(mesh, 3)
    >>> facts["reached"] <= 8
    True
    """
    V = mesh.vertices
    lo, hi = V.min(axis=0), V.max(axis=0)
    extent = hi - lo
    n_steps = 2.0**level - 1.0
    flat = extent == 0
    step = np.where(flat, 1.0, extent) / n_steps
    q = np.round((V - lo) / step)
    out = np.where(flat, V, lo + q * step)
    distinct = [int(np.unique(out[:, k]).size) for k in range(3)]
    return out, mesh.faces.copy(), {
        "reached": max(distinct),
        "reached_unit": "max distinct values per axis",
        "step": np.where(flat, 0.0, step).tolist(),
        "distinct_per_axis": distinct,
    }


# ------------------------------------------------------------------------------- file

FILE_FORMATS = ("stl", "ply32", "obj6")


def round_trip_coordinates(vertices: np.ndarray, file_format: str) -> np.ndarray:
    """Coordinates exactly as written to and read back from ``file_format``.

    ``"stl"`` and ``"ply32"`` store IEEE float32: a float64 → float32 → float64 cast.
    ``"obj6"`` writes each coordinate with ``'%.6g'`` (6 significant digits) and parses
    it back.

    Examples
    --------
    >>> round_trip_coordinates(np.array([[0.1234567891, 1.0, 2.0]]), "obj6").tolist()
    [[0.123457, 1.0, 2.0]]
    """
    if file_format in ("stl", "ply32"):
        return vertices.astype(np.float32).astype(np.float64)
    if file_format == "obj6":
        return np.char.mod("%.6g", vertices).astype(np.float64)
    raise ConfigError(f"unknown file format {file_format!r}; use one of {', '.join(FILE_FORMATS)}")


def _check_file(level: str | None, params: dict) -> None:
    """The format is given once: as the level or as ``format``."""
    given = params.get("format")
    if level is None and given is None:
        raise ConfigError(
            "attack 'file' needs a format, e.g. 'file:stl'; valid: one of "
            + ", ".join(repr(f) for f in FILE_FORMATS)
        )
    if level is not None and given is not None and level != given:
        raise ConfigError(
            f"attack 'file': level {level!r} and format={given!r} disagree; give only one (in a "
            "config, format with levels: [null], or the formats as levels)"
        )


@register_attack(
    "file",
    check=_check_file,
    levels=list(FILE_FORMATS),
    level_choices=FILE_FORMATS,
    level_unit="file format",
    randomised=False,
    params=[param("format", "str", "the format, as the level gives it (for configs that give it as a "
                  "parameter)", choices=FILE_FORMATS, also=(None,))],
)
def file(mesh: Mesh, level: str | None, *, seed: int = 0, format: str | None = None) -> RawResult:
    """Round trip through a lossy file format, simulated in memory (no disk I/O).

    ``"stl"``: binary STL stores float32 triangle corners; ``"ply32"``: PLY with float32
    vertices; ``"obj6"``: OBJ with 6 significant digits (``'%.6g'``).  Only the coordinate
    rounding is applied: the vertex count and order and the faces are kept.  For STL this
    means the indexed mesh is kept, as if the reader welded exactly equal corners back
    into the original vertices (a real STL loses the indexing; distinct vertices that
    round to the same float32 would be welded by a real reader but stay apart here).

    Parameters
    ----------
    mesh : Mesh
    level : {"stl", "ply32", "obj6"} or None
        The format; None takes it from ``format``.
    seed : int
        Unused (deterministic); recorded in the facts.
    format : {"stl", "ply32", "obj6"}, optional
        Same as ``level`` (for configs that give the format as a parameter).

    Returns
    -------
    (Mesh, dict)
        Facts add ``format`` and ``reached`` = max absolute coordinate change relative to
        the bounding-box diagonal.

    Examples
    --------
    >>> import numpy as np
    >>> from meshmark.mesh import Mesh
    >>> mesh = Mesh(np.random.default_rng(0).normal(size=(10, 3)), np.zeros((0, 3)))
    >>> out, facts = file(mesh, "ply32")
    >>> bool(np.all(out.vertices == mesh.vertices.astype(np.float32)))
    True
    """
    file_format = level if level is not None else format  # given once: _check_file
    out = round_trip_coordinates(mesh.vertices, file_format)
    change = float(np.abs(out - mesh.vertices).max())
    diagonal = bbox_diagonal(mesh.vertices)
    return out, mesh.faces.copy(), {
        "reached": change / diagonal if diagonal > 0 else float("nan"),
        "reached_unit": "max |coordinate change| / bbox diagonal",
        "format": file_format,
    }
