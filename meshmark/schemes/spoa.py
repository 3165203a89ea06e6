"""SPOA: Sectional Principal Object Axis watermarking (Sec. 3, Appendix B).

The key cuts ``[0, π]`` into intervals ``Θ_m = [θ(m), θ(m) + t)`` labelled
``w_m ∈ {−1, +1}``, separated by unlabelled gaps of random length in ``(0, ε)``.  In
each labelled interval the distribution of ``d_r = r − H`` (eq 16) is reshaped on one
side: for ``w = +1`` (G1) vertices with ``d_r > b·σ_l`` are moved into ``(0, b·σ_l)``,
for ``w = −1`` (G2) vertices with ``d_r < −b·σ_r`` into ``(−b·σ_r, 0)`` (eq 17–20).
Detection measures the remaining tail shares (eq 26–27): about ``G(−b)`` on an
unmarked mesh (eq 28; in practice a mesh-dependent level) and near 0 on a marked one
(eq 29).

Readings of the paper (``docs/method.md``):

* ``θ(1)`` is uniform in ``[0, t + ε)`` so that the whole range is used; ε is not given
  in the paper (default ``eps_deg = 0.7``, i.e. t/2).
* Moved vertices are placed at ``d_r = w·deposit·b·σ`` (``deposit = 0.5``: the middle of
  the target interval).  Moving ``r`` changes ``H`` of the neighbours, so the rule is
  re-applied, with the frame, ``H``, ``σ`` and the interval membership recomputed on
  the mesh being watermarked, until no labelled interval has a vertex left in its
  tail or ``max_iterations`` passes have run (the paper says "iterative").
* Intervals with fewer than ``min_interval_vertices`` vertices (near the poles) are
  skipped and counted, at embedding and at detection.

The interval statistics and tail counts are in :mod:`.spoa_tails`, the embedding passes in
:mod:`.spoa_cut`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import compiled
from ..errors import InsufficientVerticesError
from ..keys import KeyLike, key_streams
from ..mesh import Mesh
from ..params import Param, show
from .base import EmbedReport, Scheme, register_scheme
from .common import (
    FRAME,
    MIN_EIGENGAP,
    OPERATOR,
    OPERATOR_PARAMS,
    cached_embedding_operator,
    cached_operator,
    checked_operator_params,
    make_report,
    operator_notes,
    scheme_frame,
)
from .spoa_cut import CutState, SideSums, compiled_cut_passes, cut_passes, tail_thresholds
from .spoa_tails import (
    DIRECT_COUNT_FACTOR,
    TAIL_KERNEL_MIN_VERTICES,
    SpoaPrepared,
    in_prefix_order,
    interval_rows,
    membership,
    prepared_from,
    range_members,
    search_many,
    side_stats,
    tail_counts,
    usable,
)

#: intervals drawn in this process, by (scheme name, t, ε, key)
_INTERVALS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_INTERVALS_MAX = 8192


@register_scheme("spoa")
class SPOA(Scheme):
    """SPOA scheme of Zafeiriou et al. 2005, Sec. 3.

    Parameters
    ----------
    t_deg : float
        Interval length ``t`` in degrees (paper: 1.4).
    b : float
        Tail threshold in units of the one-sided deviation (paper: 0.6).
    eps_deg : float
        Upper bound ``ε`` of the random gaps, degrees (not given in the paper).
    operator : str
        Neighbourhood operator ``H`` (``mean`` eq 11, ``median``, ``knn``, ``quadric``
        eq 15, ``bezier`` eq 14 — the paper's Table 2 used eq 14).
    operator_params : dict, optional
    max_iterations : int
        Limit of embedding passes.
    deposit : float in (0, 1)
        Where a moved vertex lands, as a fraction of ``b·σ``.
    min_interval_vertices : int
        Intervals with fewer vertices are skipped.
    frame : {"vertex", "area", "volume"}
        ``"vertex"`` is the paper's; the others are beyond the paper.
    min_eigengap : float
        See :func:`meshmark.frame.canonical_frame`.

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = data.load("bunny-small")
    >>> scheme = SPOA()
    >>> marked, report = scheme.embed(mesh, "alice-0123456789")
    >>> report.ratio < 0.05
    True
    >>> float(scheme.ratios(scheme.prepare(marked), ["alice-0123456789"])[0]) < 0.05
    True
    """

    higher_is_marked = False

    PARAMETERS = (
        Param("t_deg", "float", 1.4, "the length t of the key's intervals of θ (App. B; paper: 1.4)",
              unit="degrees", low=0, high=90, open_low=True, open_high=True),
        Param("b", "float", 0.6, "tail threshold: d_r beyond b·σ is moved into (0, b·σ) (eq 17-20; "
              "paper: 0.6)", unit="σ", low=0, open_low=True),
        Param("eps_deg", "float", 0.7, "upper bound ε of the random gaps between intervals (not given in "
              "the paper)", unit="degrees", low=0, high=90, open_low=True),
        OPERATOR,
        OPERATOR_PARAMS,
        Param("max_iterations", "int", 60, "limit of embedding passes", low=1),
        Param("deposit", "float", 0.5, "where a moved vertex lands, as a share of b·σ", low=0, high=1,
              open_low=True, open_high=True),
        Param("min_interval_vertices", "int", 8, "intervals with fewer vertices (near the poles) are skipped",
              unit="vertices", low=3),
        FRAME,
        MIN_EIGENGAP,
    )
    SURVIVES = ("similarity, reordering, lossless and float32 files, light noise and quantisation, "
                "subdivision, light decimation (10 %)")
    COSTS = "SNR about 60 dB on the Bunny (README, Which scheme)"
    STRONGER = "a smaller b moves more vertices (a larger t_deg helps a sparse mesh)"

    def __init__(self, **params: Any) -> None:
        self._init_spoa(self.check_params(params))

    def _init_spoa(self, p: dict[str, Any]) -> None:
        """Keep SPOA's own parameters of the checked values ``p``."""
        p["operator_params"] = checked_operator_params(self.name, p["operator"], p["operator_params"])
        self.t = math.radians(p["t_deg"])
        self.eps = math.radians(p["eps_deg"])
        self._params = {spec.name: p[spec.name] for spec in SPOA.PARAMETERS}

    @classmethod
    def parameter_notes(cls) -> list[str]:
        return operator_notes()

    def nothing_embedded_reason(self, report: EmbedReport) -> str:
        if report.details.get("moved_per_pass", [None])[0] == 0:  # the first pass found no tail
            spec = self.parameter_specs()["b"]
            if self._params["b"] == spec.default:  # the default reaches tails on any usable operator
                return (f"no vertex is in the tails (d_r beyond b·σ, b = {show(self._params['b'])}), so "
                        "there is nothing to move: the operator gives d_r at too few vertices; check "
                        f"operator_params ({show(self._params['operator_params'])}), or use a smaller b")
            return (f"b = {show(self._params['b'])} leaves no vertex in the tails (d_r beyond b·σ), so there "
                    f"is nothing to move; use a smaller b (default {spec.shown_default()})")
        return super().nothing_embedded_reason(report)

    # ---- key -> intervals ------------------------------------------------------------
    def intervals(self, key: KeyLike) -> tuple[np.ndarray, np.ndarray]:
        """Start angles (radians) and labels ``w_m`` of the key's labelled intervals (App. B).

        Cached for the process by scheme, ``t``, ``ε`` and key (read-only arrays): the
        reference keys recur on every suspect mesh, whichever scheme object reads it.
        """
        entry = (self.name, self.t, self.eps, key)
        found = _INTERVALS.get(entry)
        if found is None:
            if len(_INTERVALS) >= _INTERVALS_MAX:
                _INTERVALS.clear()
            starts, w = self._draw_intervals(key)
            starts.flags.writeable = w.flags.writeable = False
            found = _INTERVALS[entry] = (starts, w)
        return found

    def _draw_intervals(self, key: KeyLike) -> tuple[np.ndarray, np.ndarray]:
        positions, labels = key_streams(self.name, key)
        count = int(math.ceil(math.pi / self.t)) + 2
        u = positions.uniform(count)
        first = u[0] * (self.t + self.eps)  # θ(1) uniform in [0, t + ε)
        gaps = u[1:] * self.eps  # θ_1(m) in (0, ε)
        starts = first + np.concatenate([[0.0], np.cumsum(self.t + gaps)])
        w = labels.signs(count).astype(np.float64)
        keep = starts < math.pi
        return starts[keep], w[keep]

    # ---- per-mesh state ----------------------------------------------------------------
    def _frame(self, vertices: np.ndarray, faces: np.ndarray, name: str):
        return scheme_frame(self, vertices, faces, name)

    def _operator(self, mesh: Mesh):
        return cached_operator(self, mesh)

    #: whether an operator that is not linear in ``r`` is linearised again every round (False keeps
    #: the weights found on the original for the whole embedding: only for measuring what the
    #: relinearisation does, ``meshmark operators --linearisation``)
    relinearise = True

    def _exact_after_round(self, mesh: Mesh, V: np.ndarray, frame) -> tuple[np.ndarray, Any] | None:
        """``H`` at the vertices ``V`` (relative to ``frame``) as the operator's weights found anew
        there would give it, for an operator that is not linear in ``r``, and a function returning
        the operator with those weights, for another round (None: keep ``op``)."""
        base = self._operator(mesh)
        return base.values_then_linearised(V - frame.centre) if base.linearises and self.relinearise else None

    def _embedding_operator(self, mesh: Mesh, frame):
        """The operator embedding uses: linear in ``r``, its weights found on ``mesh`` (eq 14's
        patch weights, :meth:`~meshmark.operators.NeighbourhoodOperator.linearised`)."""
        return cached_embedding_operator(self, mesh, frame.centre)

    def prepare(self, mesh: Mesh) -> SpoaPrepared:
        return self._prepare_with(mesh, self._operator(mesh))

    def _prepare_with(self, mesh: Mesh, op, divisor: np.ndarray | None = None) -> SpoaPrepared:
        """:meth:`prepare` with the operator ``op``; ``divisor``: per vertex, what each ``d_r`` is
        divided by before it is read (positive; ``spoa-robust``'s ``whiten``)."""
        frame = self._frame(mesh.vertices, mesh.faces, mesh.name)
        r, theta = frame.polar(mesh.vertices)
        d = r - op(mesh.vertices - frame.centre)  # eq 16
        if divisor is not None:
            with np.errstate(invalid="ignore", divide="ignore"):
                d = d / divisor
        return prepared_from(theta, d, op.valid, mesh.name)

    def info(self, prepared: SpoaPrepared) -> dict:
        return {"n_valid": prepared.n_valid, "n_unused": prepared.n_unused}

    # ---- detection (eq 26-27), vectorised over keys ------------------------------------
    def _interval_stats(self, theta: np.ndarray, prefix: np.ndarray, starts: np.ndarray, orientation: int,
                        order: np.ndarray | None = None):
        """Each interval's range of the θ order and its side statistics (``order``: the argsort
        of ``starts``, if known)."""
        lo = search_many(theta, starts, "left", order)
        hi = search_many(theta, starts + self.t, "left", order)  # x ↦ x + t keeps the order
        lo_p, hi_p = in_prefix_order(lo, hi, theta.size, orientation)
        n_neg, n_pos, ss_neg, ss_pos, s_l, s_r = side_stats(prefix, lo_p, hi_p)
        return lo, hi, n_neg, n_pos, s_l, s_r

    def _usable(self, count, n_neg, n_pos, w):
        return usable(count, n_neg, n_pos, w, self._params["min_interval_vertices"])

    def interval_ratios(self, prepared: SpoaPrepared, key: KeyLike, orientation: int = 0):
        """Per-interval ratios ``d(Θ_j)`` (eq 26) of one key; NaN for skipped intervals."""
        starts, w = self.intervals(key)
        theta, d, prefix = (
            prepared.theta_sorted[orientation], prepared.d_sorted[orientation],
            prepared.prefix,
        )
        lo, hi, n_neg, n_pos, s_l, s_r = self._interval_stats(theta, prefix, starts, orientation)
        out = np.full(starts.size, np.nan)
        b = self._params["b"]
        use = np.flatnonzero(self._usable(hi - lo, n_neg, n_pos, w))
        size = hi[use] - lo[use]
        rows, members = range_members(lo[use], size)
        thr = np.where(w[use] > 0, b * s_l[use], -b * s_r[use])
        seg, limit, plus = d[members], thr[rows], w[use][rows] > 0
        tail = np.where(plus, seg > limit, seg < limit)  # eq 26: d_r > bσ_l, or d_r < −bσ_r
        out[use] = np.bincount(rows, weights=tail, minlength=use.size) / size
        return out

    def _concatenated_intervals(self, keys: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The intervals of many keys in one array: starts, labels and the key of each."""
        per_key = [self.intervals(k) for k in keys]
        starts = np.concatenate([s for s, _ in per_key])
        w = np.concatenate([x for _, x in per_key])
        return starts, w, np.repeat(np.arange(len(keys)), [s.size for s, _ in per_key])

    def ratios_by_orientation(self, prepared: SpoaPrepared, keys: Sequence[KeyLike]) -> np.ndarray:
        return self._tail_ratios(prepared, keys, (self._params["b"],))[0]

    def _tail_ratios(
        self, prepared: SpoaPrepared, keys: Sequence[KeyLike], thresholds: Sequence[float],
        contrast: bool = False,
    ) -> np.ndarray:
        """``D_w`` (eq 26–27) of each key and orientation with each ``b`` of ``thresholds``,
        shape (len(thresholds), len(keys), 2); the intervals' statistics are read once, and the
        tails of both orientations, every threshold and every key are counted in one call.

        ``contrast`` (beyond the paper): per interval, the labelled tail's share minus the
        opposite tail's, the members of the other side beyond ``b`` times the labelled side's
        deviation (``d_r < −bσ_r`` where eq 26 counts ``d_r > bσ_l``, and the reverse), over the
        intervals whose two sides both have a deviation."""
        keys = list(keys)
        starts, w, key_of = self._concatenated_intervals(keys)
        n = prepared.theta_sorted[0].size
        order = np.argsort(starts) if starts.size >= 1024 else None  # shared by all four lookups
        ranges, groups, tails = [], [], []
        for o in (0, 1):
            lo, hi, n_neg, n_pos, s_l, s_r = self._interval_stats(prepared.theta_sorted[o], prepared.prefix,
                                                                  starts, o, order)
            use = self._usable(hi - lo, n_neg, n_pos, w)
            if contrast:
                use &= (n_neg >= 2) & (n_pos >= 2)
            ranges.append(in_prefix_order(lo[use], hi[use], n, o))  # the same members in orientation 0
            groups.append(o * len(keys) + key_of[use])
            plus = w[use] > 0
            # (upper tail?, the deviation that bounds it): the labelled tail (eq 26), then the opposite
            labelled = [(plus, np.where(plus, s_l[use], s_r[use]))]
            tails.append(labelled + ([(~plus, np.where(plus, s_r[use], s_l[use]))] if contrast else []))
        lo_u = np.concatenate([r[0] for r in ranges])
        hi_u = np.concatenate([r[1] for r in ranges])
        group = np.concatenate(groups)
        tail_sides = [tuple(np.concatenate([t[i][k] for t in tails]) for k in (0, 1))
                      for i in range(len(tails[0]))]
        size = hi_u - lo_u
        n_members = int(size.sum())
        # the compiled counts run while numba is loaded, and load it once this process has spent
        # as long in numpy counts as loading costs (the rule of meshmark.compiled)
        kernel = compiled.wanted(n, TAIL_KERNEL_MIN_VERTICES, by_size=False)
        direct = (prepared._counter is None and not kernel
                  and n_members * len(thresholds) * len(tail_sides) <= DIRECT_COUNT_FACTOR * 2 * n)
        started = time.perf_counter()
        members = None
        if direct:  # few keys: compare each member, cheaper than building the range counter
            rows, positions = range_members(lo_u, size)
            members = (rows, prepared.d_sorted[0][positions])
        counts = tail_counts(prepared, lo_u, hi_u, members, tail_sides, thresholds)
        if not kernel:
            compiled.record_numpy(n, time.perf_counter() - started, TAIL_KERNEL_MIN_VERTICES)
        n_int = np.bincount(group, minlength=2 * len(keys))
        out = np.full((len(thresholds), len(keys), 2), np.nan)
        for t, count in enumerate(counts):
            tail = count[0] - count[1] if contrast else count[0]
            ratio = tail / size  # eq 26
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.bincount(group, weights=ratio, minlength=2 * len(keys)) / n_int  # eq 27
            out[t] = mean.reshape(2, len(keys)).T
        return out

    # ---- embedding (eq 20, G1/G2) -------------------------------------------------------
    def embed(self, mesh: Mesh, key: KeyLike) -> tuple[Mesh, EmbedReport]:
        started = time.perf_counter()
        p = self._params
        b, deposit = p["b"], p["deposit"]
        starts, w = self.intervals(key)
        fast = compiled.wanted(mesh.n_vertices)  # first: it may load numba for the operator too
        V = mesh.vertices.copy()
        F = mesh.faces
        frame = self._frame(V, F, mesh.name)
        anchor = frame.centre
        op = self._embedding_operator(mesh, frame)
        linear = op.radial_weights_t is not None  # H = W r: the points themselves are not needed
        # compiled passes for operators linear in r, i.e. with W (the same watermark)
        run = compiled_cut_passes if fast and linear else cut_passes
        converged = False
        history: list[int] = []
        passes = 0
        # Outer rounds: the frame and the interval membership of the mesh being marked.
        # Inner passes: G1/G2 re-applied with H and σ recomputed, membership frozen.
        # after a round with eq 14's weights: H at the moved vertices, and the weights there for
        # the next round's operator
        exact = None
        while passes < p["max_iterations"]:
            r, theta, H, valid, member = self._members(V, frame, op, starts, w, exact)
            idx = np.flatnonzero(member >= 0)
            j = member[idx]
            wj = w[j]
            d = r[idx] - H[idx]  # eq 16
            value = d * wj  # > bσ exactly in the tail: G1 d_r > bσ_l, G2 d_r < −bσ_r
            # per interval, members come in vertex order both here and grouped below, so the
            # sums (and σ) are the same bits either way
            sums = SideSums(j, d, starts.size)
            s_l, s_r = sums.sigmas()
            if not np.any(value > tail_thresholds(s_l, s_r, w, b)[j]):
                # clean on a fresh frame and membership: a pass that moves nothing
                passes += 1
                history.append(0)
                converged = True
                break
            if exact is not None:  # another round: it needs the weights at V, found with exact's H
                op, exact = exact[1](), None
            label = j.astype(np.int16) if starts.size < np.iinfo(np.int16).max else j
            order = np.argsort(label, kind="stable")  # 16-bit ints: numpy's radix sort
            idx, j, wj, d, value = idx[order], j[order], wj[order], d[order], value[order]
            position = np.full(V.shape[0], -1)
            position[idx] = np.arange(idx.size)
            state = CutState(V, anchor, frame, r, H, idx, position, j, wj, d, value, sums, w, b, deposit,
                             linear)
            n_run, moved, s_l, s_r = run(state, op, p["max_iterations"] - passes)
            passes += n_run
            history.extend(moved)
            H = state.H
            frame = self._frame(V, F, mesh.name)
            # an operator that is not linear in r is read again at the moved vertices, so that the
            # convergence test reads the marked mesh as detection will; its weights there are found
            # only if another round follows
            exact = self._exact_after_round(mesh, V, frame)
        if not converged:  # the passes ran out: read the marked mesh in its own frame, as detection does
            r, theta, H, valid, member = self._members(V, frame, op, starts, w, exact)
            inside = np.flatnonzero(member >= 0)
            j, d = member[inside], r[inside] - H[inside]  # eq 16
            wj = w[j]
            s_l, s_r = SideSums(j, d, starts.size).sigmas()
        # nothing moved since this frame, r, θ, H, membership and σ
        used = valid & np.isfinite(r - H) & np.isfinite(theta)  # eq 16
        per_interval = self._member_ratios(j, d, wj, s_l, s_r, starts.size)
        n_unused = int((~used).sum())
        marked = mesh.with_vertices(V, note=f"spoa watermark ({passes} passes)")
        details = {
            **self._interval_details(mesh, per_interval),  # raises if too few intervals were scored
            "moved_per_pass": history,
            "unused_vertices": n_unused,
        }
        ratio = float(np.nanmean(per_interval))
        report = make_report(
            self, mesh, marked, iterations=passes, ratio=ratio, converged=converged,
            centre=anchor, details=details,
        )
        if linear and not fast:
            compiled.record_numpy(mesh.n_vertices, time.perf_counter() - started)
        return marked, report

    def _members(self, V: np.ndarray, frame, op, starts: np.ndarray, w: np.ndarray,
                 exact: tuple[np.ndarray, Any] | None = None):
        """``r``, θ, ``H`` (``exact[0]`` if given, else ``op``'s), the valid vertices and each vertex's
        labelled interval (−1: none) of a mesh being marked, in ``frame``."""
        r, theta = frame.polar(V)
        if exact is not None:
            H = exact[0].copy()
        else:
            H = op.with_radii(V - frame.centre if op.uses_points else None, r)
        member = self._membership(theta, r - H, op.valid, starts, w)  # eq 16 inside
        return r, theta, H, op.valid, member

    def _interval_details(self, mesh: Mesh, per_interval: np.ndarray) -> dict:
        """Embed-report facts about the key's intervals on the marked mesh; raises if fewer
        than 4 intervals could be scored."""
        p = self._params
        n_usable = int(np.isfinite(per_interval).sum())
        if n_usable < 4:
            if per_interval.size < 4:  # too few intervals at all: the intervals are too long
                advice = f"t_deg={p['t_deg']} cuts θ into {per_interval.size}; use a smaller t_deg"
            else:
                advice = (f"the mesh is too small for t_deg={p['t_deg']} (use a larger t_deg or a denser "
                          "mesh)")
            raise InsufficientVerticesError(
                f"{mesh.name}: only {n_usable} of {per_interval.size} SPOA intervals have "
                f"{p['min_interval_vertices']} or more vertices, and scoring needs 4; {advice}"
            )
        return {
            "intervals": int(per_interval.size),
            "intervals_scored": n_usable,
            "intervals_skipped": int(per_interval.size - n_usable),
            "interval_ratios": [None if not np.isfinite(x) else float(x) for x in per_interval],
        }

    def _member_ratios(self, j, d, wj, s_l, s_r, n_intervals) -> np.ndarray:
        """Per-interval ratios (eq 26) from the embedding's members grouped by interval:
        what :meth:`interval_ratios` reads on the marked mesh, without re-sorting it."""
        b = self._params["b"]
        tail = (d * wj) > np.where(wj > 0, b * s_l[j], b * s_r[j])  # eq 26
        mass = np.ones(j.size)
        total = np.bincount(j, weights=mass, minlength=n_intervals)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.bincount(j, weights=tail * mass, minlength=n_intervals) / total
        out[np.bincount(j, minlength=n_intervals) == 0] = np.nan  # skipped intervals
        return out

    def _interval_lookup(self, starts: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """``searchsorted(starts, θ, "right") − 1``, through a table of cells of width t."""
        return interval_rows(starts, theta, self.t)[0] - 1

    def _membership(self, theta, d, valid, starts, w):
        """Interval index of each vertex: −1 outside labelled, usable intervals."""
        return membership(theta, d, valid, starts, w, self.t, self._params["min_interval_vertices"])
