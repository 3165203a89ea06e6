"""POA: Principal Object Axis watermarking (Sec. 2, Appendix A).

The key gives angles ``θ_i^w ∈ [0, π]`` and bits ``w_i ∈ {−1, +1}``.  For each angle
the vertex whose θ is nearest is marked, unless it is already labelled (marked, or
label 2 = in the neighbourhood of a marked vertex), in which case the next angle is
taken (App. A).  A marked vertex gets ``r' = f(a)·H(u)`` with ``f(a) = 1 + a·w``
(eq 3–5), so that the sign of ``r − H`` carries the bit (eq 8); its neighbourhood is
labelled 2 and left unchanged.  Detection rebuilds the labels with the key on the
suspect mesh and counts matching signs (eq 9–10): about 0.5 unmarked, near 1 marked.

Readings of the paper (``docs/method.md``):

* Label 2 is given to the operator's whole support (the ring-1 neighbours for the
  paper's eq-11 operator), so a marked vertex's ``H`` stays exactly as embedded.
* Embedding shifts the frame slightly, enough to change which vertex is nearest an
  angle; the marks are therefore re-embedded in the watermarked mesh's own frame until
  the labels are a fixed point (``max_passes``), always starting from the original
  positions.
* ``snr_db`` finds ``a`` by bisection (Sec. 4: "a is iteratively increased until a
  specified SNR is achieved"); since ``r'`` is set relative to ``H``, the SNR barely
  depends on ``a`` and a high target may be unreachable, which is reported.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..errors import ConfigError, InsufficientVerticesError
from ..geometry import row_pointers, sorted_pairs
from ..keys import KeyLike, key_streams
from ..mesh import Mesh
from ..metrics import snr_db
from ..params import Param, show
from .base import EmbedReport, Scheme, register_scheme
from .common import (
    FRAME,
    MIN_EIGENGAP,
    OPERATOR,
    OPERATOR_PARAMS,
    cached_operator,
    checked_operator_params,
    make_report,
    operator_notes,
    radial_move,
    scheme_frame,
)

if TYPE_CHECKING:  # imported where used: detection needs no scipy.sparse of its own
    import scipy.sparse as sp


@dataclass
class PoaPrepared:
    """Per-mesh detection state for both axis signs."""

    theta: tuple[np.ndarray, np.ndarray]  # θ of valid vertices (NaN elsewhere), per orientation
    order: tuple[np.ndarray, np.ndarray]  # valid vertex ids sorted by θ
    sign: np.ndarray  # sign(r − H) per vertex (eq 8), 0 where undefined
    support: Pattern | sp.csr_matrix
    with_self: Pattern  # support plus the identity (conflicts of App. A)
    n_valid: int
    n_unused: int
    name: str


def label_vertices(
    theta_sorted: np.ndarray,
    order: np.ndarray,
    support: Pattern | sp.csr_matrix,
    angles: np.ndarray,
    bits: np.ndarray,
    n_marks: int,
    with_self: Pattern | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Appendix A labelling: marked vertex ids and their bits, in marking order.

    ``theta_sorted``/``order`` hold the θ of the usable vertices in ascending order and
    their ids.  For each angle the nearest vertex is taken; a labelled one (marked or
    in a marked vertex's support) makes the procedure advance to the next angle.
    """
    if with_self is None:
        with_self = _with_self(support)
    # decisions never depend on later angles: decide a prefix, lengthen it only if needed
    size = min(angles.size, 2 * n_marks)
    while True:
        nearest = _nearest(theta_sorted, order, angles[:size])
        accepted = _greedy_in_order(nearest, with_self)
        if accepted.sum() >= n_marks or size == angles.size:
            break
        size = min(angles.size, 2 * size)
    chosen = np.flatnonzero(accepted)[:n_marks]
    return nearest[chosen].astype(np.int64), bits[chosen].astype(np.int8)


def _nearest(theta_sorted: np.ndarray, order: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """The vertex nearest in θ to each angle (the left one on a tie)."""
    pos = np.searchsorted(theta_sorted, angles)
    pos = np.clip(pos, 1, theta_sorted.size - 1)
    left_closer = (angles - theta_sorted[pos - 1]) <= (theta_sorted[pos] - angles)
    return order[np.where(left_closer, pos - 1, pos)]


class Pattern(NamedTuple):
    """A 0/1 sparsity pattern as CSR arrays (columns ascending in each row), built without scipy:
    all that App. A's labelling reads of a support."""

    indptr: np.ndarray
    indices: np.ndarray
    shape: tuple[int, int]


#: operator -> (its support, the support plus the identity): an embedding prepares its mesh at
#: every pass with the same operator
_PATTERNS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _support_patterns(op) -> tuple[Pattern | sp.csr_matrix, Pattern]:
    """The operator's support and the support plus the identity, built once per operator."""
    found = _PATTERNS.get(op)
    if found is None:
        support = _support_pattern(op)
        found = _PATTERNS[op] = (support, _with_self(support))
    return found


def _support_pattern(op) -> Pattern | sp.csr_matrix:
    """The operator's support: from its edge list where it keeps one (the ring-1 mean, without
    importing scipy.sparse), else its sparse matrix."""
    edges = getattr(op, "edges", None)
    if edges is None:
        return op.support.tocsr()
    u, v = edges()
    n = op.valid.size
    rows, cols = sorted_pairs(np.concatenate((u, v)), n, np.concatenate((v, u)), n)  # CSR order
    return Pattern(row_pointers(rows, n), cols, (n, n))


def _with_self(support: Pattern | sp.csr_matrix) -> Pattern:
    """The support plus the identity, columns kept ascending (the conflicts of App. A)."""
    n = support.shape[0]
    indptr, indices = np.asarray(support.indptr, dtype=np.int64), np.asarray(support.indices, dtype=np.int64)
    rows = np.repeat(np.arange(n), np.diff(indptr))
    off = indices != rows
    if not off.all():  # a support that holds its own vertex: the diagonal once
        rows, indices = rows[off], indices[off]
        indptr = row_pointers(rows, n)
    below = np.bincount(rows[indices < rows], minlength=n)  # each row's columns left of the diagonal
    merged = np.insert(indices, indptr[:-1] + below, np.arange(n))
    return Pattern(indptr + np.arange(n + 1), merged, (n, n))


def _conflicts(candidates: np.ndarray, with_self: Pattern) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which candidates repeat an earlier one, and the pairs ``(i, j)``, ``i < j``, of the others
    where ``candidates[j]`` is in the row of ``candidates[i]`` (the stored entries of
    ``with_self[candidates][:, candidates]``, found without building that matrix).

    A repeated vertex is never marked: its first occurrence is marked, or was blocked by an
    earlier marked candidate whose row holds the vertex.  So repeats take no part in the
    pairs, and the rule's outcome is unchanged."""
    by_vertex = np.argsort(candidates, kind="stable")
    ordered = candidates[by_vertex]
    new_vertex = np.ones(candidates.size, dtype=bool)
    new_vertex[1:] = ordered[1:] != ordered[:-1]
    first_seen = by_vertex[new_vertex]  # index of each vertex's first occurrence
    repeat = np.ones(candidates.size, dtype=bool)
    repeat[first_seen] = False
    slot = np.full(with_self.shape[0], -1, dtype=np.int64)
    slot[candidates[first_seen]] = first_seen
    indptr, indices = with_self.indptr, with_self.indices
    start, stop = indptr[candidates[first_seen]], indptr[candidates[first_seen] + 1]
    size = stop - start
    row = np.repeat(first_seen, size)
    later = slot[indices[np.repeat(start - np.cumsum(size) + size, size) + np.arange(int(size.sum()))]]
    earlier = later > row  # also drops the columns that are no candidate (-1)
    return repeat, row[earlier], later[earlier]


def _greedy_in_order(candidates: np.ndarray, with_self: Pattern) -> np.ndarray:
    """Which candidates the sequential rule of App. A marks, computed in vectorised rounds.

    Candidate ``j`` conflicts with an earlier ``i`` when it is the same vertex or in its
    support (label 2; ``with_self`` is the support plus the identity).  ``j`` is marked iff
    no earlier conflicting candidate is marked; a round decides every candidate whose
    earlier conflicts are all decided, so the result equals the one-by-one loop (tested).
    """
    repeat, first, later = _conflicts(candidates, with_self)
    m = candidates.size
    status = np.zeros(m, dtype=np.int8)  # 0 undecided, 1 marked, 2 skipped
    status[repeat] = 2
    while True:
        undecided = status == 0
        if not undecided.any():
            return status == 1
        blocked = np.bincount(later, weights=status[first] == 1, minlength=m) > 0
        waiting = np.bincount(later, weights=status[first] == 0, minlength=m) > 0
        status[undecided & blocked] = 2
        status[undecided & ~blocked & ~waiting] = 1



#: key sequences drawn in this process, by (scheme name, length, key)
_SEQUENCES: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_SEQUENCES_MAX = 4096


@register_scheme("poa")
class POA(Scheme):
    """POA scheme of Zafeiriou et al. 2005, Sec. 2.

    Parameters
    ----------
    n_marks : int
        Number of watermarked vertices ``N_w`` (paper: 300–600).
    power : float, optional
        Embedding power ``a`` in ``f(a) = 1 + a·w`` (paper's Table 1: 0.001).  Default
        0.001 when ``snr_db`` is not given.
    snr_db : float, optional
        Target SNR (eq 30); ``a`` is found by bisection.  Exclusive with ``power``.
    operator, operator_params : neighbourhood operator ``H`` (default ``mean``, eq 11).
    max_passes : int
        Fixed-point passes of re-embedding in the watermarked mesh's own frame.
    draws_per_mark : int
        How many angles the key may draw per requested mark before giving up.
    frame, min_eigengap : see :func:`meshmark.frame.canonical_frame`.

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = data.load("bunny-small")
    >>> scheme = POA(n_marks=100)
    >>> marked, report = scheme.embed(mesh, 7)
    >>> float(scheme.ratios(scheme.prepare(marked), [7])[0]) > 0.9
    True
    """

    higher_is_marked = True

    PARAMETERS = (
        Param("n_marks", "int", 300, "number N_w of watermarked vertices (paper: 300-600)", unit="vertices",
              low=1),
        Param("power", "float", None, "embedding power a of f(a) = 1 + a·w (eq 3-5; paper's Table 1: 0.001); "
              "exclusive with snr_db", low=0, high=1, open_low=True, open_high=True, also=(None,),
              default_text="0.001 unless snr_db is given"),
        Param("snr_db", "float", None, "target SNR (eq 30): the power a is found by bisection; exclusive "
              "with power", unit="dB", low=0, high=400, open_low=True, open_high=True, also=(None,)),
        OPERATOR,
        OPERATOR_PARAMS,
        Param("max_passes", "int", 8, "fixed-point passes of re-embedding in the marked mesh's own frame",
              low=1),
        Param("draws_per_mark", "int", 20, "angles the key may draw per requested mark before giving up",
              low=1, high=10_000),
        FRAME,
        MIN_EIGENGAP,
    )
    SURVIVES = "similarity transforms, reordering, lossless files"
    COSTS = "little distortion: SNR 73-76 dB on the Dino (README, Which scheme)"
    STRONGER = "more marks (n_marks) or a larger power make it stronger"

    def __init__(self, **params: Any) -> None:
        p = self.check_params(params)
        if p["power"] is not None and p["snr_db"] is not None:
            both = f"power = {show(p['power'])} and snr_db = {show(p['snr_db'])}"
            raise self.param_error(f"{both} are both given: give either power or snr_db, not both")
        if p["power"] is None and p["snr_db"] is None:
            p["power"] = 0.001
        p["operator_params"] = checked_operator_params(self.name, p["operator"], p["operator_params"])
        self._params = p

    @classmethod
    def parameter_notes(cls) -> list[str]:
        return operator_notes()

    def sequence(self, key: KeyLike) -> tuple[np.ndarray, np.ndarray]:
        """The key's angles ``θ_i^w`` (radians, uniform in [0, π]) and bits ``w_i`` (Sec. 2.2)."""
        count = self._params["n_marks"] * self._params["draws_per_mark"]
        entry = (self.name, count, key)
        found = _SEQUENCES.get(entry)
        if found is None:  # cached for the process: the reference keys recur on every suspect mesh
            if len(_SEQUENCES) >= _SEQUENCES_MAX:
                _SEQUENCES.clear()
            positions, labels = key_streams(self.name, key)
            angles, bits = positions.uniform(count) * math.pi, labels.signs(count)
            angles.flags.writeable = bits.flags.writeable = False
            found = _SEQUENCES[entry] = (angles, bits)
        return found

    def _frame(self, vertices: np.ndarray, faces: np.ndarray, name: str):
        return scheme_frame(self, vertices, faces, name)

    def _operator(self, mesh: Mesh):
        op = cached_operator(self, mesh)
        if not op.local:
            raise ConfigError(
                f"poa: operator {self._params['operator']!r} reads every vertex's r, its own included; "
                "POA keeps a marked vertex's H by freezing its support, so use a local operator "
                "(mean, median, knn, quadric, bezier)"
            )
        return op

    # ---- detection (eq 8-10) -----------------------------------------------------------
    def _prepare_with(self, mesh: Mesh, op) -> PoaPrepared:
        frame = self._frame(mesh.vertices, mesh.faces, mesh.name)
        r, theta, _ = frame.spherical(mesh.vertices)
        H = op(mesh.vertices - frame.centre)
        valid = op.valid & np.isfinite(H) & np.isfinite(theta)
        sign = np.zeros(mesh.n_vertices, dtype=np.int8)
        sign[valid] = np.sign(r[valid] - H[valid]).astype(np.int8)  # eq 8
        ids = np.flatnonzero(valid)
        thetas, orders = [], []
        for flip in (False, True):
            th = theta if not flip else math.pi - theta
            o = ids[np.argsort(th[ids], kind="stable")]
            thetas.append(th[o])
            orders.append(o)
        return PoaPrepared(
            theta=(thetas[0], thetas[1]), order=(orders[0], orders[1]), sign=sign,
            support=(patterns := _support_patterns(op))[0], with_self=patterns[1],
            n_valid=int(valid.sum()),
            n_unused=int((~valid).sum()), name=mesh.name,
        )

    def prepare(self, mesh: Mesh) -> PoaPrepared:
        return self._prepare_with(mesh, self._operator(mesh))

    def info(self, prepared: PoaPrepared) -> dict:
        return {"n_valid": prepared.n_valid, "n_unused": prepared.n_unused}

    def labels(self, prepared: PoaPrepared, key: KeyLike, orientation: int = 0):
        """Marked vertex ids and bits that the key selects on a prepared mesh."""
        if prepared.theta[orientation].size < 2:
            return np.zeros(0, np.int64), np.zeros(0, np.int8)
        angles, bits = self.sequence(key)
        return label_vertices(
            prepared.theta[orientation], prepared.order[orientation], prepared.support,
            angles, bits, self._params["n_marks"], prepared.with_self,
        )

    def ratios_by_orientation(self, prepared: PoaPrepared, keys: Sequence[KeyLike]) -> np.ndarray:
        out = np.full((len(keys), 2), np.nan)
        for i, key in enumerate(keys):
            for o in (0, 1):
                marked, bits = self.labels(prepared, key, o)
                if marked.size:
                    out[i, o] = np.mean(prepared.sign[marked] == bits)  # eq 9-10
        return out

    # ---- embedding (eq 3-5) ------------------------------------------------------------
    def _embed_power(self, mesh: Mesh, key: KeyLike, power: float, op):
        """Fixed-point embedding at one power.

        Each pass re-embeds the marks into the original positions, labelled in the frame
        of the previous pass's result, and scores that result with the key as detection
        would.  Stops at a fixed point of the labels; otherwise keeps the pass whose
        self-detection ratio is highest.  Returns (mesh, marked, bits, passes, fixed, anchor).
        """
        V0 = mesh.vertices
        anchor = self._frame(V0, mesh.faces, mesh.name).centre
        current, used = mesh, None
        best, best_ratio = None, -1.0
        fixed = False
        passes = 0
        for passes in range(1, self._params["max_passes"] + 1):  # noqa: B007 (read after the loop)
            prepared = self._prepare_with(current, op)
            marked, bits = self.labels(prepared, key, 0)
            if used is not None:
                ratio = float(np.mean(prepared.sign[marked] == bits)) if marked.size else 0.0  # as detected
                if np.array_equal(marked, used[0]) and np.array_equal(bits, used[1]):
                    fixed = True
                    best = (current, used[0], used[1])
                    break
                if ratio > best_ratio:
                    best, best_ratio = (current, used[0], used[1]), ratio
            frame = self._frame(current.vertices, mesh.faces, mesh.name)
            V = V0.copy()
            H = op(V0 - frame.centre)
            target = (1.0 + power * bits) * H[marked]  # eq 3-5: f(a) = 1 + a·w
            radial_move(V, marked, target, anchor, frame)
            current, used = mesh.with_vertices(V), (marked, bits)
        if best is None:
            best = (current, used[0], used[1])
        return best[0], best[1], best[2], passes, fixed, anchor

    def embed(self, mesh: Mesh, key: KeyLike) -> tuple[Mesh, EmbedReport]:
        p = self._params
        if p["n_marks"] > mesh.n_vertices:  # before any work: each mark is one vertex
            raise InsufficientVerticesError(
                f"{mesh.name}: n_marks = {p['n_marks']:,} marks need as many vertices, and the mesh has "
                f"{mesh.n_vertices:,}; lower n_marks or use a denser mesh")
        op = self._operator(mesh)
        if p["power"] is not None:
            power = p["power"]
            result = self._embed_power(mesh, key, power, op)
        else:
            power, result = self._search_power(mesh, key, op, p["snr_db"])
        marked_mesh, marked, bits, passes, fixed, anchor = result
        if marked.size < p["n_marks"]:
            raise InsufficientVerticesError(
                f"{mesh.name}: only {marked.size} of {p['n_marks']} marks fit "
                f"({mesh.n_vertices} vertices, each mark also blocks its neighbours); "
                "lower n_marks or use a denser mesh"
            )
        marked_mesh = mesh.with_vertices(marked_mesh.vertices, note=f"poa watermark ({passes} passes)")
        ratio = float(self.ratios_by_orientation(self.prepare(marked_mesh), [key])[0, 0])
        details = {
            "power": power,
            "marks": int(marked.size),
            "label_fixed_point": fixed,
            "unused_vertices": int((~op.valid).sum()),
        }
        report = make_report(
            self, mesh, marked_mesh, iterations=passes, ratio=ratio, converged=fixed,
            centre=anchor, details=details,
        )
        return marked_mesh, report

    def _search_power(self, mesh: Mesh, key: KeyLike, op, target_db: float):
        """Bisection on log(a) for the largest power whose SNR (eq 30) meets the target."""
        lo, hi = 1e-8, 0.5
        low = self._embed_power(mesh, key, lo, op)
        best_db = snr_db(mesh, low[0])
        if best_db < target_db:
            raise ConfigError(
                f"{mesh.name}: SNR {target_db:g} dB is out of reach for POA: even a→0 gives "
                f"{best_db:.2f} dB, since r' is set relative to H (eq 4-5); lower snr_db"
            )
        best = (lo, low)
        for _ in range(40):
            mid = math.sqrt(lo * hi)
            trial = self._embed_power(mesh, key, mid, op)
            if snr_db(mesh, trial[0]) >= target_db:
                lo, best = mid, (mid, trial)
            else:
                hi = mid
            if hi / lo < 1.001:
                break
        return best
