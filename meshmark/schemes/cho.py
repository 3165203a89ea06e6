"""Cho, Prost and Jung 2007: watermarking the distribution of vertex norms.

The field's blind baseline ("An Oblivious Watermarking for 3-D Polygonal Meshes Using
Distribution of Vertex Norms", IEEE Trans. Signal Processing 55(1):142–155, 2007).

The vertex norms ``ρ_i = ‖v_i − c‖`` about the centre of gravity ``c`` are split by
magnitude into ``N`` bins of equal width on ``[ρ_min, ρ_max]``; each bin carries one
bit.  Inside bin ``n`` the norms are mapped to ``[0, 1]`` by the bin's bounds,
``ρ̃ = (ρ − ρ_min,n) / (ρ_max,n − ρ_min,n)``; on a smooth surface they are roughly
uniform there.

* Method I (``cho-1``) moves the bin's mean of ``ρ̃`` above ``1/2 + α`` (bit +1) or
  below ``1/2 − α`` (bit −1) with the histogram mapping ``ρ̃' = ρ̃^k``.
* Method II (``cho-2``) maps the bin to ``[−1, 1]`` (``x = 2ρ̃ − 1``) and moves the
  variance of ``x`` above ``(1 + α)/3`` or below ``(1 − α)/3`` (uniform: 1/3) with
  ``x' = sign(x)·|x|^k``.

``k < 1`` raises the statistic, ``k > 1`` lowers it; the vertices move along rays from
the centre, ``v' = c + (ρ'/ρ)(v − c)``.  Detection is blind: the bins are rebuilt on
the suspect mesh and each bit is the sign of ``mean − 1/2`` (method I) or
``variance − 1/3`` (method II).

Here the scheme is zero-bit: the key's label stream gives the ``N`` bits, and the
score of a key is the correlation of the extracted bits with the key's bits,
``mean(b_extracted · b_key) = 2·(share of matching bits) − 1`` in ``[−1, 1]`` (a bin
with too few vertices abstains with 0), so the calibrated z-score of
:meth:`~meshmark.schemes.base.Scheme.detect` applies.  :meth:`ChoScheme.bit_error_rate`
gives the paper's figure of merit.

Readings of the paper (its text was not at hand; the method as the field summarises it):

* ``ρ_min,n`` and ``ρ_max,n`` are the bin's bounds, so ``ρ̃ ∈ [0, 1]``; the mappings
  fix 0 and 1 (method I) and −1, 0, 1 (method II), so no vertex leaves its bin and
  ``ρ_min``/``ρ_max`` are kept.
* The paper searches ``k`` by steps ``Δk`` from 1 until the target is passed; here
  ``k`` is found by bisection on ``log2 k`` for all bins at once, which gives the
  ``k`` closest to 1 that passes the target (the least distortion).
* The centre of gravity moves a little when the norms change.  Beyond the paper, the
  bins are re-checked on the marked mesh's own centre and the bins that fell short
  of their target are mapped again (moving along rays from the original centre),
  up to ``max_passes`` passes; ``k`` is solved for the targets of ``α·(1 + 0.02)``
  so that this shift rarely undoes a bin.
* A bin with fewer than ``min_bin_vertices`` vertices makes embedding fail with
  :class:`~meshmark.errors.InsufficientVerticesError`; at detection it abstains.
* ``frame="vertex"`` (the vertex mean) is the paper's centre.  It is what breaks
  first under decimation: removing vertices unevenly moves the vertex mean by one to
  several bin widths, while the area-weighted centroid (``frame="area"``) hardly moves
  (``docs/comparison.md``).
* Defaults ``n_bins = 64`` (the 64-bit capacity used for this method on the
  meshben benchmark) and ``α = 0.05`` for both methods; they are parameters.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import InsufficientVerticesError
from ..frame import Frame, canonical_frame
from ..keys import KeyLike, key_streams
from ..mesh import Mesh
from ..params import Param
from .base import EmbedReport, Scheme, register_scheme
from .common import FRAME, make_report, radial_move

#: bracket of the bisection on log2 k: k in [2^-LOG2_K_LIMIT, 2^LOG2_K_LIMIT]
LOG2_K_LIMIT = 20.0
#: bisection steps (the bracket shrinks to 40 · 2^-36 in log2 k)
BISECTION_STEPS = 36
#: embedding aims at the targets of α·(1 + AIM_OVERSHOOT), so that the small shift of
#: the centre caused by the embedding itself leaves the statistics past the targets of α
AIM_OVERSHOOT = 0.02


@dataclass
class ChoPrepared:
    """Per-mesh detection state: the per-bin statistic and the extracted bits.

    Attributes
    ----------
    statistic : (N,) array
        Bin mean of ``ρ̃`` (method I) or variance of ``2ρ̃ − 1`` (method II); NaN for
        bins with too few vertices.
    counts : (N,) int array
        Vertices per bin.
    bits : (N,) int8 array
        Extracted bits, 0 for a bin that abstains.
    centre : (3,) array
    rho_min, rho_max : float
    name : str
    """

    statistic: np.ndarray
    counts: np.ndarray
    bits: np.ndarray
    centre: np.ndarray
    rho_min: float
    rho_max: float
    name: str

    @property
    def n_usable(self) -> int:
        return int(np.count_nonzero(np.isfinite(self.statistic)))


@dataclass
class _Bins:
    """Vertex norms about a centre, split into equal-width bins."""

    centre: np.ndarray
    rho: np.ndarray
    index: np.ndarray  # bin of each vertex, 0..N-1
    unit: np.ndarray  # ρ̃ in [0, 1]
    counts: np.ndarray
    rho_min: float
    width: float


def bin_vertex_norms(vertices: np.ndarray, centre: np.ndarray, n_bins: int) -> _Bins:
    """Split the vertex norms about ``centre`` into ``n_bins`` equal-width bins.

    Returns the norms ``ρ``, each vertex's bin and its norm mapped to ``[0, 1]`` by
    the bin's bounds (the global ``ρ_max`` goes to the last bin, at 1).

    Examples
    --------
    >>> import numpy as np
    >>> V = np.array([[1.0, 0, 0], [2.0, 0, 0], [2.5, 0, 0], [3.0, 0, 0]])
    >>> bins = bin_vertex_norms(V, np.zeros(3), 2)
    >>> bins.index.tolist(), bins.unit.tolist()
    ([0, 1, 1, 1], [0.0, 0.0, 0.5, 1.0])
    """
    rho = np.linalg.norm(np.asarray(vertices, dtype=np.float64) - centre, axis=1)
    rho_min, rho_max = float(rho.min()), float(rho.max())
    span = rho_max - rho_min
    scaled = (rho - rho_min) / span * n_bins if span > 0 else np.zeros_like(rho)
    index = np.minimum(np.floor(scaled).astype(np.int64), n_bins - 1)
    unit = np.clip(scaled - index, 0.0, 1.0)  # ρ̃ = (ρ − ρ_min,n)/(ρ_max,n − ρ_min,n)
    counts = np.bincount(index, minlength=n_bins)
    return _Bins(centre, rho, index, unit, counts, rho_min, span / n_bins)


def cho_parameters(alpha_limit: float) -> tuple[Param, ...]:
    """The parameters of Cho et al.'s methods (``alpha`` below ``alpha_limit``)."""
    return (
        Param("n_bins", "int", 64, "number N of norm bins = bits", unit="bins", low=2, high=65536),
        Param("alpha", "float", 0.05, "strength: the margin of the bin statistic about its reference value",
              low=0, high=alpha_limit, open_low=True, open_high=True),
        Param("min_bin_vertices", "int", 3, "embedding refuses a mesh with a bin this sparse; at detection "
              "such a bin abstains", unit="vertices", low=1),
        Param("max_passes", "int", 5, "limit of mapping passes (later ones repair bins the centre's shift "
              "undid)", low=1),
        replace(FRAME, meaning="where the centre comes from: vertex (the vertex mean, the paper's), area or "
                "volume"),
    )


class ChoScheme(Scheme):
    """Common part of Cho et al.'s methods I and II (see the module docstring).

    Subclasses define the per-bin variable (``_to_unit``/``_from_unit``), the mapping
    with exponent ``k``, the bin statistic, its reference value and targets.
    """

    higher_is_marked = True
    #: value of the bin statistic for uniformly distributed norms
    reference: float = 0.5

    SURVIVES = ("heavier noise, coarser quantisation and light smoothing better than the SPOA family; "
                "not decimation")
    STRONGER = "a larger alpha or fewer n_bins make it stronger"

    def __init__(self, **params: Any) -> None:
        self._params = self.check_params(params)

    # ---- method-specific pieces ----------------------------------------------------------
    def _to_unit(self, unit: np.ndarray) -> np.ndarray:
        return unit

    def _from_unit(self, x: np.ndarray) -> np.ndarray:
        return x

    def _map(self, x: np.ndarray, k: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _statistic(self, x: np.ndarray, index: np.ndarray, n_bins: int) -> np.ndarray:
        raise NotImplementedError

    def targets(self, bits: np.ndarray, alpha: float | None = None) -> np.ndarray:
        """The value each bin's statistic must pass for its bit (``alpha`` defaults to
        the scheme's)."""
        raise NotImplementedError

    # ---- key -> bits ---------------------------------------------------------------------
    def key_bits(self, key: KeyLike) -> np.ndarray:
        """The key's ``N`` watermark bits in {−1, +1} (int8), one per bin, from its label
        stream.  Cached per scheme instance (the reference keys recur on every mesh)."""
        cache = self.__dict__.setdefault("_bits_cache", {})
        found = cache.get(key)
        if found is None:
            if len(cache) > 4096:
                cache.clear()
            _, labels = key_streams(self.name, key)
            found = cache[key] = labels.signs(self._params["n_bins"])
        return found

    # ---- per-mesh state --------------------------------------------------------------------
    def centre(self, vertices: np.ndarray, faces: np.ndarray, name: str = "<mesh>") -> np.ndarray:
        """Centre of the norms: the vertex mean (the paper's centre of gravity) for
        ``frame="vertex"``, else the centre of :func:`~meshmark.frame.canonical_frame`."""
        if self._params["frame"] == "vertex":
            if vertices.shape[0] == 0:
                raise InsufficientVerticesError(f"{name}: the mesh has no vertices")
            shift = vertices[0]
            return (vertices - shift).mean(axis=0) + shift
        frame = canonical_frame(vertices, faces, kind=self._params["frame"], min_eigengap=0.0, name=name)
        return frame.centre

    def _bins(self, vertices: np.ndarray, faces: np.ndarray, name: str) -> _Bins:
        return bin_vertex_norms(vertices, self.centre(vertices, faces, name), self._params["n_bins"])

    def _extract(self, bins: _Bins) -> tuple[np.ndarray, np.ndarray]:
        """Per-bin statistic (NaN where a bin abstains) and bits (0 there)."""
        n_bins = self._params["n_bins"]
        stat = self._statistic(self._to_unit(bins.unit), bins.index, n_bins)
        stat[bins.counts < self._params["min_bin_vertices"]] = np.nan
        bits = np.sign(np.nan_to_num(stat - self.reference, nan=0.0)).astype(np.int8)
        return stat, bits

    def prepare(self, mesh: Mesh) -> ChoPrepared:
        bins = self._bins(mesh.vertices, mesh.faces, mesh.name)
        stat, bits = self._extract(bins)
        return ChoPrepared(
            statistic=stat, counts=bins.counts, bits=bits, centre=bins.centre,
            rho_min=bins.rho_min, rho_max=bins.rho_min + bins.width * self._params["n_bins"],
            name=mesh.name,
        )

    def info(self, prepared: ChoPrepared) -> dict:
        return {"n_bins": self._params["n_bins"], "bins_usable": prepared.n_usable}

    # ---- detection ---------------------------------------------------------------------------
    def ratios_by_orientation(self, prepared: ChoPrepared, keys: Sequence[KeyLike]) -> np.ndarray:
        """Correlation of the extracted bits with each key's bits, in both columns (the
        norms do not depend on the sign of an axis); NaN if no bin can be read."""
        n_bins = self._params["n_bins"]
        if prepared.n_usable == 0:
            score = np.full(len(keys), np.nan)
        else:
            score = self._key_bit_matrix(keys).astype(np.float64) @ prepared.bits.astype(np.float64) / n_bins
        return np.column_stack([score, score])

    def _key_bit_matrix(self, keys: Sequence[KeyLike]) -> np.ndarray:
        """The keys' bits as rows, shape (len(keys), n_bins), int8."""
        bits = np.array([self.key_bits(k) for k in keys], dtype=np.int8)
        return bits.reshape(len(keys), self._params["n_bins"])

    def bit_error_rates(self, prepared: ChoPrepared, keys: Sequence[KeyLike]) -> np.ndarray:
        """:meth:`bit_error_rate` of each key (one comparison of every key's bits at once)."""
        return np.mean(self._key_bit_matrix(keys) != prepared.bits, axis=1)

    def bit_error_rate(self, prepared: ChoPrepared, key: KeyLike) -> float:
        """Share of the key's bits not read back (an abstaining bin counts as an error).

        Examples
        --------
        >>> from meshmark import data
        >>> scheme = ChoMean()
        >>> marked, _ = scheme.embed(data.load("bunny-small"), "alice")
        >>> scheme.bit_error_rate(scheme.prepare(marked), "alice")
        0.0
        """
        return float(self.bit_error_rates(prepared, [key])[0])

    # ---- embedding ------------------------------------------------------------------------------
    def _solve_exponents(
        self, x: np.ndarray, index: np.ndarray, bits: np.ndarray, target: np.ndarray, need: np.ndarray
    ) -> np.ndarray:
        """Per-bin ``k`` closest to 1 whose mapping passes the target, by bisection on
        ``log2 k`` vectorised over the bins (the statistic falls as ``k`` grows)."""
        n_bins = bits.size
        plus = bits > 0
        # bit +1 needs k < 1 (log2 k in [−L, 0]); bit −1 needs k > 1 (log2 k in [0, L])
        lo = np.where(plus, -LOG2_K_LIMIT, 0.0)
        hi = np.where(plus, 0.0, LOG2_K_LIMIT)
        member = need[index]
        xs, idx = x[member], index[member]
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            stat = self._statistic(self._map(xs, np.exp2(mid)[idx]), idx, n_bins)
            passed = bits * (stat - target) > 0
            raise_lo = need & (passed == plus)  # +1 passed: try a k nearer 1; −1 failed: larger k
            lo = np.where(raise_lo, mid, lo)
            hi = np.where(need & ~raise_lo, mid, hi)
        k = np.exp2(np.where(plus, lo, hi))  # the bracket end that passes
        return np.where(need, k, 1.0)

    def embed(self, mesh: Mesh, key: KeyLike) -> tuple[Mesh, EmbedReport]:
        p = self._params
        n_bins, min_count = p["n_bins"], p["min_bin_vertices"]
        bits = self.key_bits(key).astype(np.float64)
        target = self.targets(bits)
        aim = self.targets(bits, p["alpha"] * (1.0 + AIM_OVERSHOOT))
        V = mesh.vertices.copy()
        bins = self._bins(V, mesh.faces, mesh.name)
        sparse = np.flatnonzero(bins.counts < min_count)
        if sparse.size:
            worst = int(sparse[np.argmin(bins.counts[sparse])])
            raise InsufficientVerticesError(
                f"{mesh.name}: {sparse.size} of {n_bins} norm bins have fewer than {min_count} "
                f"vertices (bin {worst} has {int(bins.counts[worst])}); the mesh "
                f"({mesh.n_vertices} vertices) is too small or too uneven for n_bins={n_bins} "
                "(use fewer bins or a denser mesh)"
            )
        anchor = bins.centre
        before, _ = self._extract(bins)
        exponents = np.ones(n_bins)
        passes, converged, short_per_pass = 0, False, []
        while True:
            x = self._to_unit(bins.unit)
            stat = self._statistic(x, bins.index, n_bins)
            # the paper's targets: mean > 1/2 + α for bit +1, < 1/2 − α for −1 (method I);
            # variance > (1 + α)/3, < (1 − α)/3 (method II)
            need = ~(bits * (stat - target) > 0)
            need &= bins.counts >= min_count
            short_per_pass.append(int(need.sum()))
            if not need.any():
                converged = True
                break
            if passes == p["max_passes"]:
                break
            k = self._solve_exponents(x, bins.index, bits, aim, need)
            exponents *= k
            mapped = self._map(x, k[bins.index])  # ρ̃' = ρ̃^k (I), sign(x)|x|^k (II)
            move = np.flatnonzero(need[bins.index] & (mapped != x))
            new_rho = bins.rho_min + (bins.index[move] + self._from_unit(mapped[move])) * bins.width
            # v' = c + (ρ'/ρ)(v − c), along rays from the original centre
            radial_move(V, move, new_rho, anchor, _centre_frame(bins.centre))
            passes += 1
            bins = self._bins(V, mesh.faces, mesh.name)
        marked = mesh.with_vertices(V, note=f"{self.name} watermark ({passes} passes)")
        prepared = self.prepare(marked)
        ratio = float(self.ratios(prepared, [key])[0])
        details = {
            "n_bins": n_bins,
            "bin_counts": prepared.counts.tolist(),
            "statistic_before": _floats(before),
            "statistic_after": _floats(prepared.statistic),
            "exponents": exponents.tolist(),
            "bins_short_per_pass": short_per_pass,
            "bit_error_rate": self.bit_error_rate(prepared, key),
        }
        report = make_report(
            self, mesh, marked, iterations=passes, ratio=ratio, converged=converged,
            centre=anchor, details=details,
        )
        return marked, report


def _centre_frame(centre: np.ndarray) -> Frame:
    """A frame holding only a centre (:func:`radial_move` reads nothing else)."""
    return Frame(centre=centre, axes=np.eye(3), eigenvalues=np.ones(3))


def _floats(values: np.ndarray) -> list:
    return [None if not np.isfinite(v) else float(v) for v in values]


def _bin_mean_and_variance(x: np.ndarray, index: np.ndarray, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    count = np.bincount(index, minlength=n_bins).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(index, weights=x, minlength=n_bins) / count
        second = np.bincount(index, weights=x * x, minlength=n_bins) / count
    return mean, np.maximum(second - mean * mean, 0.0)


@register_scheme("cho-1")
class ChoMean(ChoScheme):
    """Cho et al. 2007, method I: the bin mean of the normalised vertex norms.

    Bit +1 moves the mean of ``ρ̃`` in the bin above ``1/2 + α``, bit −1 below
    ``1/2 − α``, by ``ρ̃' = ρ̃^k``; detection reads ``sign(mean − 1/2)``.

    Parameters
    ----------
    n_bins : int
        Number ``N`` of norm bins = bits (default 64).
    alpha : float in (0, 0.5)
        Strength: the margin of the mean about 1/2 (default 0.05).
    min_bin_vertices : int
        Embedding refuses a mesh with a bin this sparse
        (:class:`~meshmark.errors.InsufficientVerticesError`); at detection such a bin
        abstains.
    max_passes : int
        Limit of mapping passes (the first is the paper's; later ones repair bins
        that the shift of the centre pushed below their target).
    frame : {"vertex", "area", "volume"}
        Where the centre comes from; ``"vertex"`` (the vertex mean) is the paper's.

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = data.load("bunny-small")
    >>> scheme = ChoMean()
    >>> marked, report = scheme.embed(mesh, "alice")
    >>> report.converged, report.ratio
    (True, 1.0)
    >>> scheme.detect(marked, "alice").detected, scheme.detect(mesh, "alice").detected
    (True, False)
    """

    reference = 0.5
    PARAMETERS = cho_parameters(0.5)
    COSTS = "SNR about 63 dB on the Bunny (README, Which scheme)"

    def _map(self, x: np.ndarray, k: np.ndarray) -> np.ndarray:
        return np.power(x, k)  # ρ̃' = ρ̃^k

    def _statistic(self, x: np.ndarray, index: np.ndarray, n_bins: int) -> np.ndarray:
        return _bin_mean_and_variance(x, index, n_bins)[0]

    def targets(self, bits: np.ndarray, alpha: float | None = None) -> np.ndarray:
        alpha = self._params["alpha"] if alpha is None else alpha
        return self.reference + alpha * np.asarray(bits, dtype=np.float64)  # 1/2 ± α


@register_scheme("cho-2")
class ChoVariance(ChoScheme):
    """Cho et al. 2007, method II: the bin variance of the normalised vertex norms.

    In each bin ``x = 2ρ̃ − 1 ∈ [−1, 1]`` (variance 1/3 if uniform); bit +1 moves the
    variance above ``(1 + α)/3``, bit −1 below ``(1 − α)/3``, by
    ``x' = sign(x)·|x|^k``; detection reads ``sign(variance − 1/3)``.

    Parameters
    ----------
    n_bins : int
        Number ``N`` of norm bins = bits (default 64).
    alpha : float in (0, 1)
        Strength: the relative margin of the variance about 1/3 (default 0.05).
    min_bin_vertices, max_passes, frame
        As for :class:`ChoMean`.

    Examples
    --------
    >>> from meshmark import data
    >>> mesh = data.load("bunny-small")
    >>> scheme = ChoVariance()
    >>> marked, report = scheme.embed(mesh, "alice")
    >>> report.ratio, scheme.bit_error_rate(scheme.prepare(marked), "alice")
    (1.0, 0.0)
    """

    reference = 1.0 / 3.0
    PARAMETERS = cho_parameters(1.0)
    COSTS = "SNR about 77 dB on the Bunny at the default alpha 0.05, 63 dB at 0.3 (the comparison's setting)"

    def _to_unit(self, unit: np.ndarray) -> np.ndarray:
        return 2.0 * unit - 1.0

    def _from_unit(self, x: np.ndarray) -> np.ndarray:
        return 0.5 * (x + 1.0)

    def _map(self, x: np.ndarray, k: np.ndarray) -> np.ndarray:
        return np.sign(x) * np.power(np.abs(x), k)  # x' = sign(x)|x|^k

    def _statistic(self, x: np.ndarray, index: np.ndarray, n_bins: int) -> np.ndarray:
        return _bin_mean_and_variance(x, index, n_bins)[1]

    def targets(self, bits: np.ndarray, alpha: float | None = None) -> np.ndarray:
        alpha = self._params["alpha"] if alpha is None else alpha
        return self.reference * (1.0 + alpha * np.asarray(bits, dtype=np.float64))  # (1 ± α)/3
