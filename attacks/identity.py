"""``none``: the identity attack, so that "no attack" is a level like any other in a sweep."""

from __future__ import annotations

from meshmark.mesh import Mesh

from .base import RawResult, register_attack


@register_attack("none", levels=[0], level_range=(0, 0), level_unit="nothing", randomised=False)
def none(mesh: Mesh, level: float = 0, *, seed: int = 0) -> RawResult:
    """The mesh unchanged (a copy): the row of a sweep that no attack touched.

    Parameters
    ----------
    mesh : Mesh
    level : 0
        The only level.
    seed : int
        Unused; recorded in the facts.

    Returns
    -------
    (Mesh, dict)
        The copy, and facts with ``reached`` = 0.

    Examples
    --------
    >>> import numpy as np
    >>> out, facts = none(Mesh(np.eye(3), [[0, 1, 2]]), 0)
    >>> bool(np.array_equal(out.vertices, np.eye(3))), facts["reached"], facts["snr_db"]
    (True, 0.0, inf)
    """
    return mesh.vertices.copy(), mesh.faces.copy(), {"reached": 0.0, "reached_unit": "nothing"}
