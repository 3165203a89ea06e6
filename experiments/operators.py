"""How the neighbourhood operators read a mesh: ``meshmark operators`` (``make operators``).

For each mesh and operator: the share of vertices with ``d_r > 0`` and ``mean(d_r)/rms(d_r)``
(SPOA's eq 19 assumes ``d_r`` symmetric about 0), ``rms(d_r)`` relative to the ring-1 mean's
(eq 11), the excess kurtosis, the share of vertices that fall back to eq 11, and the SNR (eq 30)
of ``spoa`` (t = 1.4°, b = 0.6) embedded with that operator, mean over a few keys, with the time
per embed.  ``d_r`` is read in the paper's frame (vertex mean and principal axis, Sec. 2.1).

Example
-------
>>> table = operator_table(["bunny-small"], ["mean"], keys=1)
>>> float(table.loc[0, "rms_vs_eq11"])
1.0
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import pandas as pd

#: the readings compared by default: eq 11, eq 14 (default and literal), eq 15
DEFAULT_OPERATORS = ("mean", "bezier", "bezier:control-points", "quadric")
LABELS = {"mean": "eq 11 (ring-1 mean)", "bezier": "eq 14 (least squares)",
          "bezier:control-points": "eq 14 (control points)", "quadric": "eq 15 (quadric)"}


def _operator(spec: str) -> tuple[str, dict]:
    name, _, fit = spec.partition(":")
    return name, ({"fit": fit} if fit else {})


def operator_table(meshes: Sequence[str], operators: Sequence[str] = DEFAULT_OPERATORS, *,
                   keys: int = 4) -> pd.DataFrame:
    """One row per mesh × operator (see the module notes); ``keys=0`` skips the embeddings."""
    from scipy.stats import kurtosis

    from meshmark import load
    from meshmark.data import SHIPPED
    from meshmark.data import load as load_shipped
    from meshmark.frame import canonical_frame
    from meshmark.operators import build_operator
    from meshmark.schemes import get_scheme

    rows = []
    for name in meshes:
        mesh = load_shipped(name) if name in SHIPPED else load(name)
        frame = canonical_frame(mesh.vertices, mesh.faces, min_eigengap=0.0)
        points = mesh.vertices - frame.centre
        r = np.linalg.norm(points, axis=1)
        reference = None
        for spec in operators:
            op_name, params = _operator(spec)
            op = build_operator(op_name, mesh.vertices, mesh.faces, **params)
            d = r - op(points)
            d = d[np.isfinite(d)]
            rms = float(np.sqrt(np.mean(d * d)))
            reference = rms if op_name == "mean" and reference is None else reference
            fitted = getattr(op, "last_fallbacks", None)
            snrs, seconds = [], []
            for i in range(keys):
                scheme = get_scheme("spoa", operator=op_name, operator_params=params)
                started = time.perf_counter()
                _, report = scheme.embed(mesh, f"operator-report-key-{i:02d}")
                seconds.append(time.perf_counter() - started)
                snrs.append(report.snr_db)
            rows.append({
                "mesh": name, "vertices": mesh.n_vertices, "operator": LABELS.get(spec, spec),
                "share_positive": float(np.mean(d > 0)), "mean_over_rms": float(d.mean() / rms),
                "rms_vs_eq11": rms / reference if reference else np.nan,
                "excess_kurtosis": float(kurtosis(d)),
                "fallback_share": (fitted / int(op.valid.sum())) if fitted is not None else 0.0,
                "snr_db": float(np.mean(snrs)) if snrs else np.nan,
                "embed_s": float(np.median(seconds)) if seconds else np.nan,
            })
    return pd.DataFrame(rows)


def to_markdown(table: pd.DataFrame) -> str:
    """The table as markdown, one line per mesh × operator."""
    head = ("| mesh | vertices | operator | d_r > 0 | mean/rms | rms vs eq 11 | excess kurtosis | "
            "falls back to eq 11 | SNR eq 30 (dB) | embed (s) |\n|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for row in table.itertuples():
        lines.append(f"| {row.mesh} | {row.vertices} | {row.operator} | {row.share_positive:.3f} | "
                     f"{row.mean_over_rms:+.3f} | {row.rms_vs_eq11:.2f} | {row.excess_kurtosis:.1f} | "
                     f"{row.fallback_share:.3f} | {row.snr_db:.2f} | {row.embed_s:.2f} |")
    return head + "\n".join(lines) + "\n"
