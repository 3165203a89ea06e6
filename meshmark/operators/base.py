"""The neighbourhood operator interface and registry (Sec. 2.6): ``H`` predicts a vertex's ``r``
from its neighbours.

Every operator is built once per mesh (connectivity, neighbour lists) and then applied
to vertex positions as often as needed: SPOA's embedding moves vertices and
recomputes ``H`` many times.  Positions are given relative to the frame centre, so an
operator sees only rotation-invariant quantities and satisfies eq 6,
``H(γ·mesh) = γ·H(mesh)``.  A vertex without a neighbourhood gets ``NaN`` and takes no
part in embedding or detection.

Registered names: ``mean`` (eq 11), ``median`` and ``knn`` (:mod:`.ring`), ``quadric`` (eq 15,
:mod:`.surface`), ``bezier`` (eq 12–14, :mod:`.bezier`) and, beyond the paper, ``heat``
(:mod:`.heat`).

Examples
--------
>>> from meshmark import data
>>> mesh = data.load("bunny-small")
>>> H = build_operator("mean", mesh.vertices, mesh.faces)
>>> points = mesh.vertices - mesh.vertices.mean(axis=0)
>>> h = H(points)
>>> h.shape == (mesh.n_vertices,)
True
"""

from __future__ import annotations

import importlib
import inspect
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError, InvalidMeshError
from ..params import Param, with_defaults
from ..registry import class_registrar
from ..rows import norms

if TYPE_CHECKING:  # imported where used: a detection with the ring-1 mean needs no scipy.sparse
    import scipy.sparse as sp

_OPERATORS: dict[str, type[NeighbourhoodOperator]] = {}


def check_length_share(operator: str, scale: object) -> float:
    """``scale`` of a surface operator (a length as a share of √(surface area)), checked: a number
    in (0, 1]; else a :class:`ConfigError` naming the operator."""
    if not isinstance(scale, (int, float)) or isinstance(scale, bool) or not 0 < scale <= 1:
        raise ConfigError(f"{operator} operator: scale must be a number in (0, 1], got {scale!r}")
    return float(scale)


def register_operator(name: str) -> Callable[[type], type]:
    """Class decorator: make an operator available to :func:`build_operator` by name."""
    return class_registrar(_OPERATORS, name)


#: operators registered by modules imported only when named: a default embedding (``mean``)
#: then loads no more than it needs
_BUILTIN_MODULES = {
    "mean": "ring",
    "median": "ring",
    "knn": "ring",
    "quadric": "surface",
    "bezier": "bezier",
    "heat": "heat",
    "cotan": "cotan",
}


def operator_names() -> list[str]:
    """Names of the registered operators."""
    for module in set(_BUILTIN_MODULES.values()):
        _load_builtin(module)
    return sorted(_OPERATORS)


def operator_choices() -> list[str]:
    """The names :func:`build_operator` accepts, without importing the built-in operators' modules."""
    return sorted(set(_OPERATORS) | set(_BUILTIN_MODULES))


def operator_parameters(name: str) -> dict[str, Param]:
    """An operator's own parameters (what ``operator_params`` may give), each a
    :class:`~meshmark.params.Param` with the constructor's default; ``{}`` for an unknown name.

    Examples
    --------
    >>> operator_parameters("knn")["k"].default, operator_parameters("mean")
    (8, {})
    """
    if name not in _OPERATORS and name in _BUILTIN_MODULES:
        _load_builtin(_BUILTIN_MODULES[name])
    cls = _OPERATORS.get(name)
    if cls is None:
        return {}
    skip = {"self", "vertices", "faces"}
    defaults = {p.name: p.default for p in inspect.signature(cls.__init__).parameters.values()
                if p.name not in skip and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    return with_defaults(defaults, cls.PARAMETERS, f"operator {name!r}")


def _load_builtin(module: str) -> None:
    """Import a module of :data:`_BUILTIN_MODULES`, which registers its operators."""
    importlib.import_module(f"{__package__}.{module}")


def build_operator(name: str, vertices: np.ndarray, faces: np.ndarray, **params) -> NeighbourhoodOperator:
    """Build a registered operator for one mesh.

    Parameters
    ----------
    name : str
        A registered operator (:func:`operator_names`).
    vertices, faces : arrays of the mesh (faces may be empty for ``knn``).
    **params : operator options (e.g. ``k`` for ``knn``).
    """
    if name not in _OPERATORS and name in _BUILTIN_MODULES:
        _load_builtin(_BUILTIN_MODULES[name])
    if name not in _OPERATORS:
        raise ConfigError(f"unknown operator {name!r}; choose one of {', '.join(operator_choices())}")
    if getattr(_OPERATORS[name], "needs_faces", True) and len(faces) == 0:
        raise InvalidMeshError(f"operator {name!r} reads each vertex's neighbours from the triangles, and "
                               "this mesh has no faces (a point cloud); use operator=knn, or give a mesh "
                               "with faces")
    try:
        return _OPERATORS[name](np.asarray(vertices, np.float64), np.asarray(faces), **params)
    except TypeError as exc:
        raise ConfigError(f"operator {name!r}: {exc}") from None


class NeighbourhoodOperator(ABC):
    """Base class: ``H(points) -> (n,)`` with NaN where a vertex has no neighbourhood.

    Attributes
    ----------
    support : (n, n) CSR 0/1 matrix
        Symmetric: which vertices ``H`` of each vertex reads.  POA labels a marked
        vertex's support 2 so that its ``H`` stays exactly as embedded.
    valid : (n,) bool
        Vertices with a neighbourhood.
    """

    name: str = "base"
    #: the operator's own parameters (``operator_params``): kind, valid values and meaning of each
    #: (:func:`meshmark.params.param`; the defaults are the constructor's)
    PARAMETERS: tuple = ()
    support: sp.csr_matrix
    valid: np.ndarray
    #: for operators linear in ``r`` (``H = W @ r``): ``W.T`` as CSR, so that a change of
    #: a few radii updates ``H`` in time proportional to their neighbourhoods; else None
    radial_weights_t: sp.csr_matrix | None = None

    @abstractmethod
    def __call__(self, points: np.ndarray) -> np.ndarray: ...

    def describe(self) -> dict:
        return {"operator": self.name}

    #: False when ``H`` depends on the radii alone, so that :meth:`with_radii` takes
    #: ``points=None``
    uses_points: bool = True
    #: whether the neighbourhoods come from the triangles (all but ``knn``)
    needs_faces: bool = True

    #: True when ``H`` of a vertex reads only its ``support`` and not its own ``r`` (POA needs
    #: that); False for operators whose weights reach every vertex (``heat``)
    local: bool = True

    def with_radii(self, points: np.ndarray | None, radii: np.ndarray) -> np.ndarray:
        """``H(points)`` when the caller already has ``radii = |points|`` (same result);
        ``points`` may be None if :attr:`uses_points` is False."""
        return self(points)

    #: True when :meth:`linearised` builds a new, linear operator (else it returns the operator)
    linearises: bool = False

    def linearised(self, points: np.ndarray) -> NeighbourhoodOperator:
        """The operator an embedding uses on the mesh at ``points``: the operator itself, or, for
        one that is not linear in ``r`` (``bezier``), a linear one with its weights found at
        ``points`` and kept fixed (embedding moves vertices by a relative 1e-6…1e-4)."""
        return self

    def linearised_values(self, points: np.ndarray) -> np.ndarray:
        """``H`` at ``points`` as :meth:`linearised` at ``points`` reads it there (``bezier``: the
        patch itself, which equals ``W r`` to rounding)."""
        return self.values_then_linearised(points)[0]

    def values_then_linearised(
        self, points: np.ndarray
    ) -> tuple[np.ndarray, Callable[[], NeighbourhoodOperator]]:
        """``H`` at ``points`` as :meth:`linearised` at ``points`` reads it, and a function that
        returns that operator (the same, bit for bit) without fitting again: for an embedding that
        reads ``H`` after a round and needs the weights only if another round follows."""
        fixed = self.linearised(points)
        return fixed(points), lambda: fixed

    def update(self, H: np.ndarray, points: np.ndarray, moved: np.ndarray, delta_r: np.ndarray) -> np.ndarray:
        """``H`` after the radii of ``moved`` changed by ``delta_r``, and the vertices it changed
        (possibly repeated).

        Linear operators update in place in time proportional to the moved vertices'
        neighbourhoods; the others recompute ``H`` from ``points`` (already moved).
        """
        Wt = self.radial_weights_t
        if Wt is None:
            return self(points), np.arange(H.size)
        lo, hi = Wt.indptr[moved], Wt.indptr[moved + 1]
        counts = hi - lo
        flat = np.repeat(lo - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
        targets = Wt.indices[flat]
        change = Wt.data[flat] * np.repeat(delta_r, counts)
        if targets.size > H.size // 16:  # many moves: one bincount beats np.add.at
            H += np.bincount(targets, weights=change, minlength=H.size)
        else:
            np.add.at(H, targets, change)
        return H, targets


class LinearisedOperator(NeighbourhoodOperator):
    """``H = W r`` with a fixed sparse ``W``: a surface operator's weights found once on a mesh.

    Parameters
    ----------
    W : (n, n) sparse
        Row ``i`` holds the weights of the radii that ``H`` of vertex ``i`` reads.
    support : (n, n) CSR 0/1
        The operator's neighbourhoods (the source operator's ``support``).
    valid : (n,) bool
    source : dict
        The source operator's :meth:`describe`.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> W = sp.csr_matrix(np.array([[0.0, 1.0], [0.5, 0.0]]))
    >>> op = LinearisedOperator(W, (W != 0).astype(np.int8), np.array([True, True]), {"operator": "x"})
    >>> op.with_radii(None, np.array([2.0, 4.0])).tolist()
    [4.0, 1.0]
    """

    uses_points = False

    def __init__(self, W: sp.spmatrix, support: sp.csr_matrix, valid: np.ndarray, source: dict) -> None:
        import scipy.sparse as sp

        self.W = sp.csr_matrix(W)
        self.W.sort_indices()
        self.radial_weights_t = self.W.T.tocsr()
        self.support = support
        self.valid = np.asarray(valid, dtype=bool)
        self.name = source.get("operator", "linearised")
        self._source = dict(source)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.with_radii(points, _radii(points))

    def with_radii(self, points: np.ndarray | None, radii: np.ndarray) -> np.ndarray:
        return np.where(self.valid, self.W @ np.asarray(radii, dtype=np.float64), np.nan)

    def describe(self) -> dict:
        return {**self._source, "linearised": True}


def _radii(points: np.ndarray) -> np.ndarray:
    return norms(points)


