"""Watermarking schemes, registered by name: ``poa`` (Sec. 2) and ``spoa`` (Sec. 3) of the
paper; beyond it, ``spoa-robust`` (area-weighted frame) and the field's baseline ``cho-1`` /
``cho-2`` (Cho, Prost, Jung 2007)."""

from . import cho, spoa_robust  # noqa: F401  (register cho-1, cho-2, spoa-robust)
from .base import (
    DEFAULT_N_REFERENCE,
    DEFAULT_P_FA,
    DetectionResult,
    EmbedReport,
    Scheme,
    describe_scheme,
    get_scheme,
    register_scheme,
    scheme_names,
)
from .poa import POA
from .spoa import SPOA

__all__ = [
    "DEFAULT_N_REFERENCE",
    "DEFAULT_P_FA",
    "DetectionResult",
    "EmbedReport",
    "POA",
    "SPOA",
    "Scheme",
    "describe_scheme",
    "get_scheme",
    "register_scheme",
    "scheme_names",
]
