"""The paper's published numbers (Zafeiriou, Tefas, Pitas 2005, Sec. 4), for comparison.

Table 1: POA on the paper's Dino (5,497 v, 10,778 f), embedding power 0.001,
1,000 correct and 1,000 wrong keys, no attack.  Table 2: SPOA on the paper's Foot
(25,845 v), ``t = 1.4°``, ``b = 0.6``, operator eq 14, after quadric decimation; SNR
126.8 dB.  The paper does not say which wrong-key kind its EERs are against, nor how
they were computed; values of 1e-9 can only come from a Gaussian fit (eq 33).

Neither mesh is public, so our tables set these beside runs on other meshes.

Example
-------
>>> paper_values("table2", attack="simplify", level=0.2, scheme_params={})["paper_eer"]
1.21e-05
"""

from __future__ import annotations

import math
from typing import Any

#: Table 1: watermarked vertices -> (EER, SNR dB)
TABLE1_DINO = {300: (5.1e-6, 116.4), 400: (4.2e-7, 113.28), 500: (3.1e-8, 110.6), 600: (2e-9, 109.2)}
#: Table 2: simplification factor (share of vertices removed) -> EER
TABLE2_FOOT_EER = {0.0: 1e-9, 0.2: 1.21e-5, 0.3: 4e-4, 0.4: 7.2e-4, 0.5: 1.3e-2}
TABLE2_FOOT_SNR_DB = 126.8

PAPER_TABLES = {
    "table1": "Table 1: POA, Dino 5,497 v, power 0.001, no attack",
    "table2": "Table 2: SPOA, Foot 25,845 v, t=1.4°, b=0.6, operator eq 14, decimation",
}


def paper_values(
    table: str, *, attack: str, level: Any, scheme_params: dict[str, Any]
) -> dict[str, Any] | None:
    """The paper's EER and SNR for one row of our table, or None if the paper has no such row.

    Parameters
    ----------
    table : {"table1", "table2"}
    attack : str
        Our attack name (``none`` or ``similarity``-like attacks match Table 1 and the
        0 % row of Table 2; ``simplify`` matches Table 2).
    level : number or str
        Our attack level.
    scheme_params : dict
        Our scheme parameters (Table 1 rows are matched on ``n_marks``).
    """
    if table == "table1":
        if attack not in ("none", "similarity", "reorder"):
            return None
        n_marks = scheme_params.get("n_marks")
        if n_marks not in TABLE1_DINO:
            return None
        eer, snr = TABLE1_DINO[n_marks]
        return {"paper_eer": eer, "paper_snr_db": snr, "paper_row": f"Dino, {n_marks} marks"}
    if table == "table2":
        if attack == "simplify" and isinstance(level, (int, float)):
            match = [f for f in TABLE2_FOOT_EER if math.isclose(f, float(level), abs_tol=1e-9)]
        elif attack in ("none", "similarity", "reorder"):
            match = [0.0]
        else:
            return None
        if not match:
            return None
        f = match[0]
        return {
            "paper_eer": TABLE2_FOOT_EER[f],
            "paper_snr_db": TABLE2_FOOT_SNR_DB,
            "paper_row": f"Foot, simplification {f:g}",
        }
    raise ValueError(f"unknown paper table {table!r}; choose table1 or table2")


#: the paper's Dino: 5,497 vertices (Table 1); the shipped Dino decimated to that count
PAPER_DINO_VERTICES = 5497
#: the face target of fast-simplification that gives 5,497 vertices (found by a scan of targets)
PAPER_DINO_FACE_TARGET = 10994
#: the fast-simplification release that made the shipped ``dino-5497`` (``meshmark/data``)
PAPER_DINO_BUILT_WITH = "0.2.0"


def build_paper_dino():
    """The shipped Dino (23,980 v) decimated by the project's own decimator (quadric edge collapse,
    fast-simplification, aggressiveness 7, unreferenced vertices dropped) to the paper's 5,497
    vertices: the face target :data:`PAPER_DINO_FACE_TARGET` reaches that count exactly (10,994
    faces; the paper's Dino has 10,778).  Deterministic; the result is shipped as ``dino-5497``.

    Examples
    --------
    >>> mesh = build_paper_dino()
    >>> mesh.n_vertices, mesh.n_faces
    (5497, 10994)
    """
    from attacks.decimation import _decimate
    from meshmark import data
    from meshmark.mesh import Mesh

    dino = data.load("dino")
    V, F = _decimate(dino.vertices, dino.faces, PAPER_DINO_FACE_TARGET, "fast-simplification",
                     {"aggressiveness": 7.0, "preserve_boundary": False})
    if V.shape[0] != PAPER_DINO_VERTICES:
        raise RuntimeError(f"the decimated Dino has {V.shape[0]} vertices, not {PAPER_DINO_VERTICES}")
    return Mesh(V, F, "dino-5497")
