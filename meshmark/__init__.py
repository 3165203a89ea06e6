"""meshmark: blind robust watermarking of 3D triangle meshes.

Implements POA and SPOA of Zafeiriou, Tefas and Pitas, "Blind Robust Watermarking
Schemes for Copyright Protection of 3D Mesh Objects", IEEE TVCG 11(5), 2005.

>>> import meshmark
>>> mesh = meshmark.data.load("bunny-small")
>>> marked, report = meshmark.embed(mesh, key="alice-2026-Qx7-demo", scheme="spoa")
>>> result = meshmark.detect(marked, key="alice-2026-Qx7-demo", scheme="spoa")
>>> result.detected, result.score > result.threshold
(True, True)
"""

from __future__ import annotations

import warnings
from typing import Any

from . import data
from .errors import (
    ConfigError,
    DegenerateFrameError,
    InsufficientVerticesError,
    InvalidMeshError,
    MeshFormatError,
    MeshmarkError,
)
from .frame import Frame, canonical_frame
from .keys import Key, weak_key_warning
from .limits import LimitExceededError, Limits, time_limit
from .mesh import Mesh
from .schemes import DetectionResult, EmbedReport, Scheme, get_scheme, scheme_names

__version__ = "0.1.0"


def embed(mesh: Mesh, key: Key, scheme: str | Scheme = "spoa", **params: Any) -> tuple[Mesh, EmbedReport]:
    """Watermark ``mesh`` with ``key``.

    Parameters
    ----------
    mesh : Mesh
    key : int or str
    scheme : str or Scheme
        A registered name (``"spoa"``, ``"poa"``) or a scheme instance.
    **params : scheme parameters (e.g. ``t_deg=1.4, b=0.6`` for SPOA).

    Returns
    -------
    marked : Mesh
        Same faces, vertex count and order; float64 positions.
    report : EmbedReport
    """
    from .keys import weak_key_warning

    weak = weak_key_warning(key)
    if weak:
        warnings.warn(weak, UserWarning, stacklevel=2)
    return _scheme(scheme, params).embed(mesh, key)


def detect(
    mesh: Mesh,
    key: Key,
    scheme: str | Scheme = "spoa",
    *,
    n_reference: int | None = None,
    p_fa: float | None = None,
    **params: Any,
) -> DetectionResult:
    """Blind detection of ``key`` in ``mesh`` with a calibrated decision.

    ``result.score`` is the key's z-score against ``n_reference`` reference keys scored
    on the same mesh; ``result.detected`` is ``score > Φ⁻¹(1 − p_fa)``
    (default ``p_fa = 1e-6``); ``result.ratio`` is the paper's ``D_w``.
    """
    from .schemes.base import DEFAULT_N_REFERENCE, DEFAULT_P_FA

    return _scheme(scheme, params).detect(
        mesh,
        key,
        n_reference=DEFAULT_N_REFERENCE if n_reference is None else n_reference,
        p_fa=DEFAULT_P_FA if p_fa is None else p_fa,
    )


def load(path, **kwargs: Any) -> Mesh:
    """Load a mesh file (OFF, OBJ, PLY, STL, npz, glTF, GLB); see :func:`meshmark.io.load`."""
    from .io import load as _load

    return _load(path, **kwargs)


def save(mesh: Mesh, path, **kwargs: Any) -> list[str]:
    """Save a mesh losslessly (float64), as the file it was read from if in its format; see
    :func:`meshmark.io.save`."""
    from .io import save as _save

    return _save(mesh, path, **kwargs)


def _scheme(scheme: str | Scheme, params: dict) -> Scheme:
    if isinstance(scheme, Scheme):
        if params:
            raise ConfigError("pass parameters either to the scheme instance or here, not both")
        return scheme
    return get_scheme(scheme, **params)


__all__ = [
    "ConfigError",
    "DegenerateFrameError",
    "DetectionResult",
    "EmbedReport",
    "Frame",
    "InsufficientVerticesError",
    "InvalidMeshError",
    "Key",
    "LimitExceededError",
    "Limits",
    "Mesh",
    "MeshFormatError",
    "MeshmarkError",
    "Scheme",
    "canonical_frame",
    "data",
    "detect",
    "embed",
    "get_scheme",
    "load",
    "save",
    "scheme_names",
    "time_limit",
    "weak_key_warning",
]
