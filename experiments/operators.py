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


def linearisation_table(meshes: Sequence[str], *, keys: int = 4, operator: str = "bezier") -> pd.DataFrame:
    """How well the fixed patch weights of an embedding stand for the exact operator, per mesh.

    ``error_small`` / ``error_large``: for random radial moves of a relative 1e-6 / 1e-4, the 99th
    percentile of ``|W r − H(r)|`` as a share of the 99th percentile of what the moves do to ``H``.
    ``detected_minus_reported`` (mean over ``keys`` keys): the ``D_w`` that detection reads on the
    marked mesh less the one the embedding reported, with the weights found again every round (the
    default) and with the weights of the original kept throughout (``frozen``), with the SNR and the
    embedding time of each.
    """
    from meshmark import load
    from meshmark.data import SHIPPED
    from meshmark.data import load as load_shipped
    from meshmark.frame import canonical_frame
    from meshmark.operators import build_operator
    from meshmark.schemes import get_scheme

    rows = []
    for name in meshes:
        mesh = load_shipped(name) if name in SHIPPED else load(name)
        frame = canonical_frame(mesh.vertices, mesh.faces)
        points = mesh.vertices - frame.centre
        r = np.linalg.norm(points, axis=1)
        op = build_operator(operator, mesh.vertices, mesh.faces)
        h = op(points)
        fixed = op.linearised(points)
        row = {"mesh": name, "vertices": mesh.n_vertices, "operator": operator}
        rng = np.random.default_rng(0)
        for label, size in (("small", 1e-6), ("large", 1e-4)):
            moved = r * (1 + size * rng.normal(size=r.size))
            exact = op(points * (moved / r)[:, None])
            error = np.abs(fixed.with_radii(None, moved) - exact)
            response = np.nanpercentile(np.abs(exact - h), 99)
            row[f"error_{label}"] = float(np.nanpercentile(error, 99) / response)
        for mode in ("relinearised", "frozen"):
            gaps, snrs, seconds = [], [], []
            for i in range(keys):
                key = f"linearisation-key-{i:02d}"
                scheme = get_scheme("spoa", operator=operator)
                scheme.relinearise = mode == "relinearised"
                started = time.perf_counter()
                marked, report = scheme.embed(mesh, key)
                seconds.append(time.perf_counter() - started)
                reader = get_scheme("spoa", operator=operator)
                gaps.append(float(reader.ratios(reader.prepare(marked), [key])[0]) - report.ratio)
                snrs.append(report.snr_db)
            row[f"{mode}_detected_minus_reported"] = float(np.mean(gaps))
            row[f"{mode}_snr_db"] = float(np.mean(snrs))
            row[f"{mode}_embed_s"] = float(np.median(seconds))
        rows.append(row)
    return pd.DataFrame(rows)


def linearisation_markdown(table: pd.DataFrame) -> str:
    """:func:`linearisation_table` as markdown."""
    head = ("| mesh | error, moves of 1e-6 | error, moves of 1e-4 | D_w detected − reported, relinearised | "
            "SNR dB | embed s | D_w detected − reported, frozen | SNR dB | embed s |\n"
            "|---|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {row.mesh} | {row.error_small:.3f} | {row.error_large:.3f} | "
             f"{row.relinearised_detected_minus_reported:+.4f} | {row.relinearised_snr_db:.2f} | "
             f"{row.relinearised_embed_s:.2f} | {row.frozen_detected_minus_reported:+.4f} | "
             f"{row.frozen_snr_db:.2f} | {row.frozen_embed_s:.2f} |" for row in table.itertuples()]
    return head + "\n".join(lines) + "\n"


def survivor_table(meshes: Sequence[str], operators: Sequence[str] = ("mean", "bezier"), *,
                   levels: Sequence[float] = (0.1, 0.3, 0.5),
                   key: str = "survivor-report-key") -> pd.DataFrame:
    """How each operator's ``d_r`` of the vertices that survive a decimation changes with it.

    Per mesh, operator and level: ``correlation``, the correlation of a surviving vertex's ``d_r``
    (eq 16) before and after, on the unmarked mesh (survivors: vertices the decimation left in
    place); ``moved_p90``, on the mesh marked with ``spoa`` and ``key``, the 90th percentile of
    ``|Δd_r| / σ`` over the surviving vertices that the embedding moved (``σ``: the RMS ``d_r``).
    """
    from scipy.spatial import cKDTree

    import attacks
    from meshmark import load
    from meshmark.data import SHIPPED
    from meshmark.data import load as load_shipped
    from meshmark.frame import canonical_frame
    from meshmark.operators import build_operator
    from meshmark.schemes import get_scheme

    def reading(mesh, spec):
        name, params = _operator(spec)
        frame = canonical_frame(mesh.vertices, mesh.faces)
        points = mesh.vertices - frame.centre
        op = build_operator(name, mesh.vertices, mesh.faces, **params)
        return np.linalg.norm(points, axis=1) - op(points)

    rows = []
    for mesh_name in meshes:
        mesh = load_shipped(mesh_name) if mesh_name in SHIPPED else load(mesh_name)
        for spec in operators:
            name, params = _operator(spec)
            marked, _ = get_scheme("spoa", operator=name, operator_params=params).embed(mesh, key)
            moved = np.linalg.norm(marked.vertices - mesh.vertices, axis=1) > 0
            before, before_marked = reading(mesh, spec), reading(marked, spec)
            sigma = float(np.sqrt(np.nanmean(before_marked**2)))
            for level in levels:
                row = {"mesh": mesh_name, "operator": LABELS.get(spec, spec), "level": float(level)}
                for source, d0, what in ((mesh, before, "correlation"), (marked, before_marked, "moved_p90")):
                    decimated, _ = attacks.apply_attack(source, "simplify", level, seed=0)
                    distance, match = cKDTree(source.vertices).query(decimated.vertices)
                    same = distance < 1e-12  # a survivor the decimation left where it was
                    after = reading(decimated, spec)[same]
                    if what == "correlation":
                        row[what] = float(np.corrcoef(d0[match[same]], after)[0, 1])
                    else:
                        change = np.abs(after - d0[match[same]])[moved[match[same]]] / sigma
                        row[what] = float(np.nanpercentile(change, 90))
                rows.append(row)
    return pd.DataFrame(rows)


def survivor_markdown(table: pd.DataFrame) -> str:
    """:func:`survivor_table` as markdown."""
    head = ("| mesh | operator | vertices removed | correlation of survivors' d_r, unmarked | "
            "90th percentile of a moved survivor's |Δd_r| / σ, marked |\n|---|---|---|---|---|\n")
    lines = [f"| {row.mesh} | {row.operator} | {row.level:.0%} | {row.correlation:.3f} | "
             f"{row.moved_p90:.2f} |" for row in table.itertuples()]
    return head + "\n".join(lines) + "\n"
