"""Attack suite: none, similarity, reorder, noise, simplify, smooth, quantize, subdivide, crop,
remesh and file round trips, all behind one interface.

Every attack is ``attack(mesh, level, *, seed=0, **params) -> (Mesh, facts)``; look one
up by name with :func:`get_attack` or run it with :func:`apply_attack`; run several with
:func:`apply_chain`, or one attack at several levels of one mesh with :func:`apply_attack_levels`
(the same results; ``simplify`` then decimates once for all its levels).  Bad names, levels or
parameters raise :class:`meshmark.errors.ConfigError` with a one-line message.

Examples
--------
>>> import attacks
>>> attacks.attack_names()[:4]
['crop', 'file', 'noise', 'none']
>>> attacks.parse_attack_spec("smooth:10")
('smooth', 10)
"""

from __future__ import annotations

from . import decimation, geometric, identity, signal_processing, surface  # noqa: F401  (registers the attacks)
from .base import (
    AttackFailedError,
    AttackInfo,
    apply_attack,
    apply_attack_levels,
    apply_chain,
    attack_info,
    attack_names,
    get_attack,
    parse_attack_spec,
    principal_axis_drift_deg,
    register_attack,
)
from .decimation import simplify
from .geometric import crop, reorder, similarity
from .identity import none
from .signal_processing import file, noise, quantize, smooth
from .surface import remesh, subdivide

__all__ = [
    "AttackFailedError",
    "AttackInfo",
    "apply_attack",
    "apply_attack_levels",
    "apply_chain",
    "attack_info",
    "attack_names",
    "crop",
    "file",
    "get_attack",
    "noise",
    "none",
    "parse_attack_spec",
    "principal_axis_drift_deg",
    "quantize",
    "register_attack",
    "remesh",
    "reorder",
    "similarity",
    "simplify",
    "smooth",
    "subdivide",
]
