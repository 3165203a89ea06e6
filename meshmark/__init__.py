"""meshmark: blind robust watermarking of 3D triangle meshes.

Implements POA and SPOA of Zafeiriou, Tefas and Pitas, "Blind Robust Watermarking
Schemes for Copyright Protection of 3D Mesh Objects", IEEE TVCG 11(5), 2005.

>>> import meshmark
>>> mesh = meshmark.data.load("bunny-small")
>>> key = meshmark.Key.generate(scheme="spoa")       # a random secret and the scheme's settings
>>> marked, report = meshmark.embed(mesh, key)       # checks that the mark is then found
>>> result = meshmark.detect(marked, key)
>>> result.detected, result.score > result.threshold
(True, True)
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from . import data
from .errors import (
    ConfigError,
    DegenerateFrameError,
    EmbedVerificationError,
    InsufficientVerticesError,
    InvalidMeshError,
    KeyFileError,
    MeshFormatError,
    MeshmarkError,
)
from .frame import Frame, canonical_frame
from .keys import Key, KeyLike, canonical_key, resolve_scheme, weak_key_warning
from .limits import LimitExceededError, Limits, time_limit
from .mesh import Mesh, require_mesh
from .schemes import DetectionResult, EmbedReport, Scheme, describe_scheme, get_scheme, scheme_names
from .search import plain_key_note

__version__ = "0.1.0"


def embed(
    mesh: Mesh,
    key: KeyLike,
    scheme: str | Scheme | None = None,
    *,
    verify: bool = True,
    allow_weak: bool = False,
    **params: Any,
) -> tuple[Mesh, EmbedReport]:
    """Watermark ``mesh`` with ``key``, and check that the mark is then found.

    Parameters
    ----------
    mesh : Mesh
    key : int, str or Key
        A :class:`Key` from :meth:`Key.generate` or :meth:`Key.load` gives the scheme and every
        parameter; a scheme or parameter given here that disagrees with it is an error.
    scheme : str or Scheme, optional
        A registered name (``"spoa"``, ``"spoa-robust"``, ...) or a scheme instance; by default the
        key's scheme, else ``"spoa"``.
    verify : bool
        Detect the mark in the marked mesh with the same key and settings at the default p_fa
        (1e-6) and raise :class:`~meshmark.errors.EmbedVerificationError` if it is not found
        (``report.score`` is the z-score reached).  False skips the check.
    allow_weak : bool
        Keep a mark that is found but weaker than its scheme asks (``spoa-robust``: z below 15,
        see ``meshmark schemes spoa-robust``); by default the check refuses it.
    **params : scheme parameters (e.g. ``t_deg=1.4, b=0.6`` for SPOA; ``meshmark schemes NAME``).

    Returns
    -------
    marked : Mesh
        Same faces, vertex count and order; float64 positions.
    report : EmbedReport

    Warns
    -----
    UserWarning
        For a plain key (not a :class:`Key` that records settings) with settings that
        :func:`detect` given the key alone would not read (a scheme other than the searched ones,
        or parameters other than its defaults): it names what :func:`detect` needs
        (:func:`meshmark.search.plain_key_note`); and for a short key.

    Examples
    --------
    >>> import meshmark
    >>> key = meshmark.Key.generate(scheme="spoa")
    >>> marked, report = meshmark.embed(meshmark.data.load("bunny-small"), key)
    >>> report.verified, report.score > report.threshold
    (True, True)
    """
    require_mesh(mesh, "meshmark.embed")
    for flag, value in (("verify", verify), ("allow_weak", allow_weak)):
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"meshmark.embed: {flag} must be True or False, got {value!r}")
    weak = weak_key_warning(key)
    if weak:
        warnings.warn(weak, UserWarning, stacklevel=2)
    chosen = resolve_scheme(key, scheme, params)
    secret = canonical_key(key)
    marked, report = chosen.embed(mesh, secret)
    if verify:
        chosen.verify(marked, secret, report, allow_weak=allow_weak)
    note = plain_key_note(key, chosen)
    if note:  # detect(marked, key) alone would read this mark as not marked
        warnings.warn(note, UserWarning, stacklevel=2)
    return marked, report


def detect(
    mesh: Mesh,
    key: KeyLike,
    scheme: str | Scheme | None = None,
    *,
    n_reference: int | None = None,
    p_fa: float | None = None,
    **params: Any,
) -> DetectionResult:
    """Blind detection of ``key`` in ``mesh`` with a calibrated decision.

    ``result.score`` is the key's z-score against ``n_reference`` reference keys scored
    on the same mesh; ``result.detected`` is ``score > Φ⁻¹(1 − p_fa)``
    (default ``p_fa = 1e-6``); ``result.ratio`` is the paper's ``D_w``.  A :class:`Key` that
    records settings gives the scheme and parameters, as for :func:`embed` (parameters that only
    detection reads may differ from the key's).

    A plain key (a string or an integer) with no ``scheme`` and no parameters is read by each
    built-in scheme (:data:`meshmark.search.SEARCHED_SCHEMES`: ``spoa``, ``spoa-robust``, ``poa``,
    ``cho-1``, ``cho-2``) with its defaults until one finds the mark, each at ``p_fa / 5``
    (:func:`meshmark.search.detect_any`):
    a mark embedded with any of them at its defaults is found without naming it, and ``p_fa``
    bounds the whole search.  ``result.scheme`` names the scheme that decided.
    """
    from .schemes.base import DEFAULT_N_REFERENCE, DEFAULT_P_FA

    require_mesh(mesh, "meshmark.detect")
    n_reference = DEFAULT_N_REFERENCE if n_reference is None else n_reference
    p_fa = DEFAULT_P_FA if p_fa is None else p_fa
    from .search import detect_any, reads_every_scheme

    if reads_every_scheme(key, scheme, params):
        return detect_any(mesh, canonical_key(key), n_reference=n_reference, p_fa=p_fa)
    return resolve_scheme(key, scheme, params, detecting=True).detect(
        mesh, canonical_key(key), n_reference=n_reference, p_fa=p_fa)


def load(path, **kwargs: Any) -> Mesh:
    """Load a mesh file (OFF, OBJ, PLY, STL, npz, glTF, GLB); see :func:`meshmark.io.load`."""
    from .io import load as _load

    return _load(path, **kwargs)


def save(mesh: Mesh, path, **kwargs: Any) -> list[str]:
    """Save a mesh losslessly (float64), as the file it was read from if in its format; see
    :func:`meshmark.io.save`."""
    from .io import save as _save

    return _save(mesh, path, **kwargs)


__all__ = [
    "ConfigError",
    "DegenerateFrameError",
    "DetectionResult",
    "EmbedReport",
    "EmbedVerificationError",
    "Frame",
    "InsufficientVerticesError",
    "InvalidMeshError",
    "Key",
    "KeyFileError",
    "KeyLike",
    "LimitExceededError",
    "Limits",
    "Mesh",
    "MeshFormatError",
    "MeshmarkError",
    "Scheme",
    "canonical_frame",
    "data",
    "describe_scheme",
    "detect",
    "embed",
    "get_scheme",
    "load",
    "save",
    "scheme_names",
    "time_limit",
    "weak_key_warning",
]
