"""How far each canonical frame moves under an attack (the frame's part in decimation).

SPOA reads θ from the principal axis, so an attack that turns the axis by more than a
fraction of the interval length ``t`` moves vertices into other intervals.  This measures,
per mesh, attack level and frame kind (``vertex``: the paper's eq 1; ``area``, ``volume``:
surface and solid moments), the angle between the original's and the attacked mesh's
principal axes and the shift of the centre relative to the original's bounding-box
diagonal.  ``meshmark drift`` prints it; ``make drift`` runs it on the shipped meshes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from meshmark.errors import ConfigError, MeshmarkError
from meshmark.frame import FRAME_KINDS, axis_angle_deg, canonical_frame
from meshmark.mesh import Mesh
from meshmark.metrics import bbox_diagonal

#: decimation levels of the issue's measurement (share of vertices removed)
DEFAULT_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


def frame_drift(
    mesh: Mesh,
    levels: Sequence[float] = DEFAULT_LEVELS,
    kinds: Sequence[str] = FRAME_KINDS,
    attack: str = "simplify",
    seed: int = 0,
    label: str | None = None,
) -> pd.DataFrame:
    """Axis angle and centre shift of each frame kind between ``mesh`` and ``mesh`` attacked.

    Parameters
    ----------
    mesh : Mesh
    levels : attack levels (for ``simplify``: the share of vertices removed)
    kinds : frame kinds, from ``meshmark.frame.FRAME_KINDS``
    attack, seed : a registered attack and its seed
    label : the ``mesh`` column (default: the mesh's name)

    Returns
    -------
    DataFrame with one row per level and kind: ``mesh``, ``level``, ``vertices`` (after the
    attack), ``kind``, ``axis_drift_deg``, ``centre_shift`` (relative to the original's
    bounding-box diagonal) and ``note`` (why a value is NaN: e.g. the volume frame of a
    mesh that the attack left open).

    Examples
    --------
    >>> from meshmark import data
    >>> table = frame_drift(data.load("bunny-small"), levels=[0.5], kinds=["vertex", "area"])
    >>> table[["level", "kind"]].values.tolist()
    [[0.5, 'vertex'], [0.5, 'area']]
    """
    import attacks

    unknown = [k for k in kinds if k not in FRAME_KINDS]
    if unknown or not kinds:
        raise ConfigError(f"frame kinds must be some of {', '.join(FRAME_KINDS)}, got {list(kinds)!r}")
    diagonal = bbox_diagonal(mesh)
    originals = {kind: _frame_or_reason(mesh, kind) for kind in kinds}
    rows = []
    for level in levels:
        attacked, _ = attacks.apply_attack(mesh, attack, float(level), seed=seed)
        for kind in kinds:
            axis, shift = math.nan, math.nan
            before, note = originals[kind]
            if before is not None:
                after, note = _frame_or_reason(attacked, kind)
                if after is not None:
                    axis = axis_angle_deg(before, after)
                    shift = float(np.linalg.norm(after.centre - before.centre) / diagonal)
            rows.append({
                "mesh": label or mesh.name, "level": float(level), "vertices": attacked.n_vertices,
                "kind": kind, "axis_drift_deg": axis, "centre_shift": shift, "note": note,
            })
    return pd.DataFrame(rows)


def _frame_or_reason(mesh: Mesh, kind: str):
    """``(frame, "")``, or ``(None, why)`` where this kind of frame cannot be built (an open mesh)."""
    try:
        return canonical_frame(mesh.vertices, mesh.faces, kind=kind, name=mesh.name), ""
    except MeshmarkError as exc:
        return None, str(exc).split(": ", 1)[-1]


def drift_markdown(table: pd.DataFrame) -> str:
    """One row per mesh and level, one column per frame kind: ``axis° (centre shift ‰)``."""
    kinds = list(dict.fromkeys(table["kind"]))
    lines = ["| mesh | level | vertices | " + " | ".join(kinds) + " |",
             "|---" * (3 + len(kinds)) + "|"]
    for (mesh, level), group in table.groupby(["mesh", "level"], sort=False):
        cells = []
        by_kind = group.set_index("kind")
        for kind in kinds:
            row = by_kind.loc[kind]
            if math.isnan(row["axis_drift_deg"]):
                cells.append("n/a")
            else:
                cells.append(f"{row['axis_drift_deg']:.3f}° ({1e3 * row['centre_shift']:.2f}‰)")
        vertices = int(group["vertices"].iloc[0])
        lines.append(f"| {mesh} | {level:.0%} | {vertices} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
