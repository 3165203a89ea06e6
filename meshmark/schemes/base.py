"""The scheme interface and registry.

A scheme embeds a key into a mesh and scores keys on a suspect mesh.  Per-mesh work
(frame, operator, ``d_r``, sorting by θ) is done once in :meth:`Scheme.prepare`; the
per-key work in :meth:`Scheme.ratios` is vectorised over many keys, which is what
makes the calibrated, blind decision of :meth:`Scheme.detect` cheap: the suspect mesh
is scored with a few hundred reference keys and the claimed key's score is reported as
a z-score against that null.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..keys import Key, canonical_key, reference_keys
from ..mesh import Mesh
from ..registry import class_registrar

#: default false-alarm rate of :meth:`Scheme.detect` (one-sided Gaussian tail of the null)
DEFAULT_P_FA = 1e-6
#: default number of reference keys used to estimate the suspect mesh's null
DEFAULT_N_REFERENCE = 256

_SCHEMES: dict[str, type[Scheme]] = {}


def register_scheme(name: str) -> Callable[[type], type]:
    """Class decorator: register a scheme under ``name`` for :func:`get_scheme`."""
    return class_registrar(_SCHEMES, name)


def scheme_names() -> list[str]:
    return sorted(_SCHEMES)


def get_scheme(name: str, **params: Any) -> Scheme:
    """Instantiate a registered scheme with its parameters.

    Examples
    --------
    >>> scheme = get_scheme("spoa", t_deg=1.4, b=0.6)
    >>> scheme.params["t_deg"]
    1.4
    """
    if isinstance(name, Scheme):
        return name
    if name not in _SCHEMES:
        raise ConfigError(f"unknown scheme {name!r}; choose one of {', '.join(scheme_names())}")
    try:
        return _SCHEMES[name](**params)
    except TypeError as exc:  # an unknown or misspelt parameter
        raise ConfigError(f"scheme {name!r}: {exc}; see help(meshmark.get_scheme({name!r}))") from None


@dataclass
class EmbedReport:
    """What an embedding did.  ``details`` holds scheme-specific facts."""

    scheme: str
    params: dict
    snr_db: float
    centred_snr_db: float
    rms_displacement: float
    max_displacement: float
    moved_vertices: int
    iterations: int
    ratio: float
    converged: bool
    centre: list
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class DetectionResult:
    """Outcome of a blind detection.

    ``score`` is the claimed key's z-score against the reference keys on the same
    mesh (larger = more watermark-like); ``ratio`` is the paper's ``D_w`` (eq 10/27).
    ``detected`` is ``score > threshold`` with ``threshold = Φ⁻¹(1 − p_fa)``.
    """

    scheme: str
    score: float
    detected: bool
    threshold: float
    p_fa: float
    p_value: float
    p_value_empirical: float
    ratio: float
    raw_score: float
    orientation: str
    null_mean: float
    null_std: float
    n_reference: int
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


class Scheme(ABC):
    """Base class of watermarking schemes.

    Subclasses implement :meth:`embed`, :meth:`prepare` and :meth:`ratios` and set
    ``higher_is_marked`` (POA's ``D_w`` rises with the watermark, SPOA's falls).
    """

    name: str = "base"
    higher_is_marked: bool = True

    #: a scheme's parameters as given (validated) in its constructor
    _params: dict

    @property
    def params(self) -> dict:
        """A copy of the scheme's parameters."""
        return dict(self._params)

    @property
    def detection_only_params(self) -> frozenset[str]:
        """Parameters that only detection reads, in this setting.

        Two settings that differ only in these embed the same watermark and prepare a
        suspect mesh alike, so a harness may embed once and read the marked meshes with
        both.  None by default.
        """
        return frozenset()

    @abstractmethod
    def embed(self, mesh: Mesh, key: Key) -> tuple[Mesh, EmbedReport]:
        """Return the watermarked mesh (same faces, count and order) and a report."""

    @abstractmethod
    def prepare(self, mesh: Mesh) -> Any:
        """Per-mesh detection state, reusable for any number of keys."""

    @abstractmethod
    def ratios_by_orientation(self, prepared: Any, keys: Sequence[Key]) -> np.ndarray:
        """The paper's ratio ``D_w`` for each key and orientation, shape (len(keys), 2).

        Column 0 reads the principal axis as +z, column 1 as −z.  NaN where a key
        finds nothing to score.
        """

    def info(self, prepared: Any) -> dict:
        """Scheme-specific facts about a prepared mesh (for reports)."""
        return {}

    def bit_error_rates(self, prepared: Any, keys: Sequence[Key]) -> np.ndarray | None:
        """Each key's bit error rate on a prepared mesh, for schemes whose watermark is a
        string of bits (``cho-1``, ``cho-2``); None (the default) for zero-bit schemes."""
        return None

    # ---- derived, shared by all schemes -------------------------------------------------
    def _orient(self, ratio: np.ndarray) -> np.ndarray:
        return ratio if self.higher_is_marked else -ratio

    def best_orientation(self, prepared: Any, keys: Sequence[Key]) -> tuple[np.ndarray, np.ndarray]:
        """(ratio, orientation index) per key: the more watermark-like of the two axis signs."""
        both = self.ratios_by_orientation(prepared, keys)
        oriented = np.where(np.isnan(both), -np.inf, self._orient(both))
        best = np.argmax(oriented, axis=1)
        return both[np.arange(both.shape[0]), best], best

    def ratios(self, prepared: Any, keys: Sequence[Key]) -> np.ndarray:
        """The paper's ``D_w`` per key, at the more watermark-like axis sign."""
        return self.best_orientation(prepared, keys)[0]

    def scores(self, prepared: Any, keys: Sequence[Key]) -> np.ndarray:
        """Raw scores oriented so that larger = more watermark-like."""
        return self._orient(self.ratios(prepared, keys))

    def detect(
        self,
        mesh: Mesh | Any,
        key: Key,
        *,
        n_reference: int = DEFAULT_N_REFERENCE,
        p_fa: float = DEFAULT_P_FA,
        prepared: Any = None,
    ) -> DetectionResult:
        """Blind detection with a calibrated decision.

        Parameters
        ----------
        mesh : Mesh
            The suspect mesh (ignored when ``prepared`` is given).
        key : int or str
            The claimed key.
        n_reference : int
            Reference keys used to estimate the null on this very mesh (≥ 16).
        p_fa : float
            False-alarm rate of the decision, in (0, 0.5).
        """
        result = self.detect_many(mesh, [key], n_reference=n_reference, p_fa=p_fa, prepared=prepared)[0]
        if math.isnan(result.score):
            raise ConfigError(
                f"{getattr(mesh, 'name', '<mesh>')}: the key found nothing to score on this mesh "
                "(too few usable vertices for the scheme's parameters)"
            )
        return result

    def detect_many(
        self,
        mesh: Mesh | Any,
        keys: Sequence[Key],
        *,
        n_reference: int = DEFAULT_N_REFERENCE,
        p_fa: float = DEFAULT_P_FA,
        prepared: Any = None,
    ) -> list[DetectionResult]:
        """:meth:`detect` for several claimed keys on one mesh, in one vectorised call.

        The reference keys are scored once and shared: every result equals what
        :meth:`detect` returns for that key alone (the reference keys are never a
        claimed key; a reference key that equals one is skipped for all).  A key that
        finds nothing to score on the mesh gets a NaN score and ``detected=False`` (where
        :meth:`detect` raises), so that it does not spoil the others.

        Examples
        --------
        >>> from meshmark import data, get_scheme
        >>> spoa = get_scheme("spoa")
        >>> marked, _ = spoa.embed(data.load("bunny-small"), "alice-0123456789")
        >>> [r.detected for r in spoa.detect_many(marked, ["alice-0123456789", "bob-0123456789"])]
        [True, False]
        """
        if not 0.0 < p_fa < 0.5:
            raise ConfigError(f"p_fa must be in (0, 0.5), got {p_fa!r}")
        if n_reference < 16:
            raise ConfigError(f"n_reference must be at least 16, got {n_reference!r}")
        claimed = [canonical_key(key) for key in keys]
        if not claimed:
            return []
        if prepared is None:
            prepared = self.prepare(mesh)
        taken = set(claimed)
        refs = [k for k in reference_keys(n_reference + len(taken)) if k not in taken][:n_reference]
        ratios, orient = self.best_orientation(prepared, [*claimed, *refs])
        oriented = self._orient(ratios)
        own_all, null = oriented[: len(claimed)], oriented[len(claimed):]
        null = null[np.isfinite(null)]
        if null.size < 2:
            raise ConfigError(
                f"{getattr(mesh, 'name', '<mesh>')}: the reference keys found nothing to score on this "
                "mesh (too few usable vertices for the scheme's parameters)"
            )
        from scipy.special import ndtr, ndtri  # here: scipy.special costs ~0.15 s to import

        mean, std = float(null.mean()), float(null.std(ddof=1))
        threshold = float(ndtri(1.0 - p_fa))
        details = self.info(prepared)
        results = []
        for i, own in enumerate(own_all):
            if not np.isfinite(own):  # this key found nothing to score: no decision
                z = math.nan
            else:
                z = (own - mean) / std if std > 0 else (math.inf if own > mean else 0.0)
            results.append(
                DetectionResult(
                    scheme=self.name,
                    score=float(z),
                    detected=bool(z > threshold),
                    threshold=threshold,
                    p_fa=float(p_fa),
                    p_value=float(ndtr(-z)),
                    p_value_empirical=float((np.sum(null >= own) + 1) / (null.size + 1))
                    if np.isfinite(own) else math.nan,
                    ratio=float(ratios[i]),
                    raw_score=float(own),
                    orientation="+z" if orient[i] == 0 else "-z",
                    null_mean=mean,
                    null_std=std,
                    n_reference=int(null.size),
                    details=dict(details),
                )
            )
        return results
