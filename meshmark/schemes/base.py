"""The scheme interface and registry.

A scheme embeds a key into a mesh and scores keys on a suspect mesh.  Per-mesh work
(frame, operator, ``d_r``, sorting by θ) is done once in :meth:`Scheme.prepare`; the
per-key work in :meth:`Scheme.ratios` is vectorised over many keys, which is what
makes the calibrated, blind decision of :meth:`Scheme.detect` cheap: the suspect mesh
is scored with a few hundred reference keys and the claimed key's score is reported as
a z-score against that null.
"""

from __future__ import annotations

import inspect
import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..errors import ConfigError, EmbedVerificationError
from ..keys import KeyLike, canonical_key, reference_keys
from ..mesh import Mesh
from ..params import Param, resolve, table, unknown_entry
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
    """The registered schemes' names, sorted."""
    return sorted(_SCHEMES)


def scheme_class(name: str) -> type[Scheme]:
    """The class registered as ``name``; an unknown name suggests the nearest one."""
    if not isinstance(name, str) or name not in _SCHEMES:
        raise unknown_entry("scheme", name, scheme_names(), "meshmark schemes")
    return _SCHEMES[name]


def normal_sf(z: float) -> float:
    """``P(Z > z)`` of a standard normal (``scipy.special.ndtr(−z)`` to ~1e-10 relative; without
    scipy.special, which costs a command ~0.2 s to import).

    >>> round(normal_sf(0.0), 12), normal_sf(40.0) < 1e-300
    (0.5, True)
    """
    return 0.5 * math.erfc(z / math.sqrt(2.0))


#: the most reference keys a detection scores (each costs about a key's detection)
MAX_N_REFERENCE = 100_000


def check_detection_args(p_fa: Any, n_reference: Any) -> None:
    """Raise :class:`ConfigError` unless ``p_fa`` is a number in (0, 0.5) and ``n_reference`` an
    integer in [16, :data:`MAX_N_REFERENCE`].

    >>> check_detection_args(1e-300, 16)
    >>> check_detection_args("1e-6", 64)
    Traceback (most recent call last):
    ...
    meshmark.errors.ConfigError: p_fa must be a number in (0, 0.5), got '1e-6'
    """
    number = isinstance(p_fa, numbers.Real) and not isinstance(p_fa, bool)
    if not (number and 0.0 < float(p_fa) < 0.5):
        raise ConfigError(f"p_fa must be a number in (0, 0.5), got {p_fa!r}")
    integer = isinstance(n_reference, numbers.Integral) and not isinstance(n_reference, bool)
    if not (integer and 16 <= int(n_reference) <= MAX_N_REFERENCE):
        raise ConfigError(f"n_reference must be an integer from 16 to {MAX_N_REFERENCE:,}, got "
                          f"{n_reference!r}")


def normal_quantile(p: float) -> float:
    """The standard normal quantile of ``p`` in (0, 1) (``scipy.special.ndtri`` to ~1e-15).

    >>> round(normal_quantile(1 - 1e-6), 4)
    4.7534
    """
    from statistics import NormalDist

    return float(NormalDist().inv_cdf(p))


def get_scheme(name: str, **params: Any) -> Scheme:
    """Instantiate a registered scheme with its parameters.

    Every parameter is checked against the scheme's table (:attr:`Scheme.PARAMETERS`): an error
    names the parameter and the value, says what is valid and points to ``meshmark schemes
    NAME``.

    Examples
    --------
    >>> scheme = get_scheme("spoa", t_deg=1.4, b=0.6)
    >>> scheme.params["t_deg"]
    1.4
    >>> get_scheme("spoa", tdeg=1.4)
    Traceback (most recent call last):
    ...
    meshmark.errors.ConfigError: spoa: unknown parameter tdeg = 1.4 (did you mean t_deg?); valid \
parameters: t_deg, b, eps_deg, operator, operator_params, max_iterations, deposit, min_interval_vertices, \
frame, min_eigengap; see meshmark schemes spoa
    """
    if isinstance(name, Scheme):
        return name
    cls = scheme_class(name)
    if not cls.PARAMETERS:  # a plugin without a table: its signature names the parameters
        cls.check_params(params)
    try:
        return cls(**params)
    except TypeError as exc:  # a plugin's own constructor refused a parameter
        raise ConfigError(f"{name}: {exc}; see meshmark schemes {name}") from None


def describe_scheme(name: str) -> str:
    """What ``meshmark schemes NAME`` prints: the scheme, what it survives and costs, and its
    parameters (type, unit, valid values, default, meaning).

    Examples
    --------
    >>> print(describe_scheme("spoa").splitlines()[0])
    spoa: SPOA scheme of Zafeiriou et al. 2005, Sec. 3.
    """
    cls = scheme_class(name)
    lines = [f"{name}: {cls.summary()}"]
    if cls.SURVIVES:
        lines.append(f"  survives: {cls.SURVIVES}")
    if cls.COSTS:
        lines.append(f"  costs: {cls.COSTS}")
    if cls.WEAK_SCORE is not None:
        lines.append(f"  refuses: a mark that its embedding finds below z = {cls.WEAK_SCORE:g} against the "
                     f"reference keys ({cls.WEAK_REASON}); embed --allow-weak writes it anyway")
    lines += ["", "parameters (--param NAME=VALUE on the command line, NAME: VALUE in a config, "
              "NAME=VALUE in Python):", table(cls.parameter_specs().values())]
    lines += cls.parameter_notes()
    return "\n".join(lines)


@dataclass
class EmbedReport:
    """What an embedding did.  ``details`` holds scheme-specific facts.

    ``snr_db`` is eq 30 (the signal measured from the origin, as the paper writes it: it grows
    with the mesh's distance from the origin), ``centred_snr_db`` the same about the vertex mean;
    ``rms_displacement`` and ``max_displacement`` are fractions of the bounding-box diagonal."""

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
    #: the z-score that detection with the same key and settings reached on the marked mesh
    #: (:meth:`Scheme.verify`; NaN when the embedding was not verified)
    score: float = math.nan
    #: the threshold the verification compared ``score`` with (default p_fa)
    threshold: float = math.nan
    #: whether :meth:`Scheme.verify` found the mark
    verified: bool = False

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


def _requiring_mesh(method: Callable, what: str) -> Callable:
    import functools

    from ..mesh import require_mesh

    if getattr(method, "_requires_mesh", False):
        return method

    @functools.wraps(method)
    def checked(self, mesh, *args, **kwargs):
        return method(self, require_mesh(mesh, what), *args, **kwargs)

    checked._requires_mesh = True  # type: ignore[attr-defined]
    return checked


class Scheme(ABC):
    """Base class of watermarking schemes.

    Subclasses implement :meth:`embed`, :meth:`prepare` and :meth:`ratios` and set
    ``higher_is_marked`` (POA's ``D_w`` rises with the watermark, SPOA's falls).
    """

    name: str = "base"
    higher_is_marked: bool = True

    #: the scheme's parameters: name, kind, default, unit, valid values and meaning of each.  The
    #: constructor checks what it is given against it (:meth:`check_params`), ``meshmark schemes
    #: NAME`` lists it.  A plugin may leave it empty: its constructor's signature is read instead.
    PARAMETERS: ClassVar[tuple[Param, ...]] = ()
    #: one line each for ``meshmark schemes``: the attacks the mark survives, what it costs
    SURVIVES: ClassVar[str] = ""
    COSTS: ClassVar[str] = ""
    #: how to make the mark stronger, quoted when an embedding is not found by its own detection
    STRONGER: ClassVar[str] = ""
    #: the z-score below which :meth:`verify` refuses a mark that is found as weak (None: any mark
    #: that is found is kept), with the reason it gives
    WEAK_SCORE: ClassVar[float | None] = None
    WEAK_REASON: ClassVar[str] = ""

    #: a scheme's parameters as given (validated) in its constructor
    _params: dict

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Every scheme's own :meth:`embed` and :meth:`prepare` first check that they were given a
        :class:`~meshmark.mesh.Mesh` (a plugin's too)."""
        super().__init_subclass__(**kwargs)
        for method in ("embed", "prepare"):
            if method in cls.__dict__:
                setattr(cls, method, _requiring_mesh(cls.__dict__[method], f"{cls.__name__}.{method}"))

    @classmethod
    def summary(cls) -> str:
        """The first paragraph of the class docstring, on one line."""
        doc = (inspect.getdoc(cls) or "").split("\n\n")[0]
        return " ".join(doc.split()) or "(no description)"

    @classmethod
    def parameter_specs(cls) -> dict[str, Param]:
        """Name -> :class:`~meshmark.params.Param` of every parameter (from :attr:`PARAMETERS`, or
        for a plugin without one, from its constructor's signature)."""
        if cls.PARAMETERS:
            return {p.name: p for p in cls.PARAMETERS}
        specs = {}
        for p in inspect.signature(cls.__init__).parameters.values():
            if p.name == "self" or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                continue
            default = None if p.default is p.empty else p.default
            specs[p.name] = Param(p.name, "any", default, "(see the scheme's documentation)")
        return specs

    @classmethod
    def check_params(cls, given: dict[str, Any]) -> dict[str, Any]:
        """``given`` checked against :meth:`parameter_specs`, with the defaults filled in (a
        parameter whose default depends on others is left out unless given)."""
        signature = inspect.signature(cls.__init__).parameters.values()
        if not cls.PARAMETERS and any(p.kind is p.VAR_KEYWORD for p in signature):
            return dict(given)  # a plugin that takes any keyword: its constructor checks
        return resolve(cls.parameter_specs(), given, cls.name, f"meshmark schemes {cls.name}")

    @classmethod
    def parameter_notes(cls) -> list[str]:
        """Further lines for ``meshmark schemes NAME`` (e.g. the operators' own parameters)."""
        return []

    def param_error(self, message: str) -> ConfigError:
        """A one-line error about this scheme's parameters, pointing to ``meshmark schemes NAME``."""
        return ConfigError(f"{self.name}: {message}; see meshmark schemes {self.name}")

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

    #: detection-only parameters that follow another (``{"thresholds": "statistic"}``): a key's
    #: recorded value is not carried to a detection that gives the other one a new value
    DETECTION_FOLLOWS: dict[str, str] = {}

    @property
    def unread_params(self) -> dict[str, str]:
        """Parameters that this setting accepts but does not read, each with why (``b`` where the
        statistic reads ``thresholds``): given with a key, one is an error rather than a silent
        no-op.  None by default."""
        return {}

    @property
    def preparation(self) -> tuple:
        """How :meth:`prepare` reads a mesh beyond the embedding's parameters: settings that embed
        alike and have equal preparations may share one prepared mesh.  Empty by default."""
        return ()

    @abstractmethod
    def embed(self, mesh: Mesh, key: KeyLike) -> tuple[Mesh, EmbedReport]:
        """Return the watermarked mesh (same faces, count and order) and a report."""

    @abstractmethod
    def prepare(self, mesh: Mesh) -> Any:
        """Per-mesh detection state, reusable for any number of keys."""

    @abstractmethod
    def ratios_by_orientation(self, prepared: Any, keys: Sequence[KeyLike]) -> np.ndarray:
        """The paper's ratio ``D_w`` for each key and orientation, shape (len(keys), 2).

        Column 0 reads the principal axis as +z, column 1 as −z.  NaN where a key
        finds nothing to score.
        """

    def info(self, prepared: Any) -> dict:
        """Scheme-specific facts about a prepared mesh (for reports)."""
        return {}

    def bit_error_rates(self, prepared: Any, keys: Sequence[KeyLike]) -> np.ndarray | None:
        """Each key's bit error rate on a prepared mesh, for schemes whose watermark is a
        string of bits (``cho-1``, ``cho-2``); None (the default) for zero-bit schemes."""
        return None

    # ---- derived, shared by all schemes -------------------------------------------------
    def _orient(self, ratio: np.ndarray) -> np.ndarray:
        return ratio if self.higher_is_marked else -ratio

    def best_orientation(self, prepared: Any, keys: Sequence[KeyLike]) -> tuple[np.ndarray, np.ndarray]:
        """(ratio, orientation index) per key: the more watermark-like of the two axis signs."""
        both = self.ratios_by_orientation(prepared, keys)
        oriented = np.where(np.isnan(both), -np.inf, self._orient(both))
        best = np.argmax(oriented, axis=1)
        return both[np.arange(both.shape[0]), best], best

    def ratios(self, prepared: Any, keys: Sequence[KeyLike]) -> np.ndarray:
        """The paper's ``D_w`` per key, at the more watermark-like axis sign."""
        return self.best_orientation(prepared, keys)[0]

    def scores(self, prepared: Any, keys: Sequence[KeyLike]) -> np.ndarray:
        """Raw scores oriented so that larger = more watermark-like."""
        return self._orient(self.ratios(prepared, keys))

    def verify(
        self,
        marked: Mesh,
        key: KeyLike,
        report: EmbedReport,
        *,
        n_reference: int = DEFAULT_N_REFERENCE,
        p_fa: float = DEFAULT_P_FA,
        allow_weak: bool = False,
    ) -> DetectionResult:
        """Detect ``key`` in ``marked`` (an embedding's result) with this scheme's settings.

        Fills ``report.score``, ``report.threshold`` and ``report.verified``; raises
        :class:`~meshmark.errors.EmbedVerificationError` (one line: why, and what to change) if
        the mark is not found, or, for a scheme with a :attr:`WEAK_SCORE` and unless
        ``allow_weak``, if it is found with a z-score below it.

        Examples
        --------
        >>> from meshmark import data
        >>> spoa = get_scheme("spoa", b=100)
        >>> marked, report = spoa.embed(data.load("bunny-small"), "alice-0123456789")
        >>> spoa.verify(marked, "alice-0123456789", report)
        Traceback (most recent call last):
        ...
        meshmark.errors.EmbedVerificationError: nothing was embedded: b = 100 leaves no vertex in the \
tails (d_r beyond b·σ), so there is nothing to move; use a smaller b (default 0.6); see meshmark schemes spoa
        """
        try:
            result = self.detect(marked, key, n_reference=n_reference, p_fa=p_fa)
        except ConfigError as exc:
            raise EmbedVerificationError(f"the mark cannot be read back: {exc}", report) from None
        report.score, report.threshold, report.verified = result.score, result.threshold, result.detected
        weak = self.WEAK_SCORE is not None and not allow_weak and not result.score >= self.WEAK_SCORE
        if result.detected and weak:
            report.verified = False
            raise EmbedVerificationError(
                f"the mark is weak on this mesh: z = {result.score:.1f} against {result.n_reference} "
                f"reference keys, below the {self.WEAK_SCORE:g} that {self.name} asks of a mark it writes "
                f"({self.WEAK_REASON}); try another key, or: {self.STRONGER}; --allow-weak "
                f"(allow_weak=True) writes it anyway; see meshmark schemes {self.name}", report, result)
        if result.detected:
            return result
        if report.moved_vertices == 0:
            why = self.nothing_embedded_reason(report)
            raise EmbedVerificationError(f"nothing was embedded: {why}; see meshmark schemes {self.name}",
                                         report, result)
        stronger = f"; {self.STRONGER}" if self.STRONGER else ""
        raise EmbedVerificationError(
            f"the mark is not found in the marked mesh with the same key and settings "
            f"(z = {result.score:.2f} ≤ {result.threshold:.2f} at p_fa {p_fa:g}): it is too weak for this "
            f"mesh{stronger}, or use a denser mesh; see meshmark schemes {self.name}", report, result)

    def nothing_embedded_reason(self, report: EmbedReport) -> str:
        """Why an embedding moved no vertex (for :meth:`verify`'s message)."""
        return "no vertex moved"

    def detect(
        self,
        mesh: Mesh | Any,
        key: KeyLike,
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
        keys: Sequence[KeyLike],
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
        check_detection_args(p_fa, n_reference)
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
        mean, std = float(null.mean()), float(null.std(ddof=1))
        threshold = -normal_quantile(p_fa)  # Φ⁻¹(1 − p_fa), exact where 1 − p_fa rounds to 1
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
                    p_value=normal_sf(z),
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
