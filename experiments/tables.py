"""EER tables from a tidy trial table: one row per mesh × scheme setting × attack × level.

For each row and each wrong-key kind (``wrong-marked``: other keys' watermarked meshes,
``wrong-original``: the unmarked mesh) and each score (``ratio``: the paper's ``D_w``,
oriented; ``z``: the calibrated z-score), the table gives

* ``eer_emp_*``: the empirical EER (interpolated on the empirical ROC; it resolves only
  about 1/n, and is exactly 0 for separated samples),
* ``eer_emp_*_lo`` / ``_hi``: its exact (Clopper–Pearson) 95 % interval,
* ``eer_gauss_*``: the Gaussian-fit EER of eq 33 (corrected orientation),

never one in the other's column.  ``pfr`` is the share of correct keys not detected at the run's
``p_fa`` (column ``detected`` of the trials: ``z > Φ⁻¹(1 − p_fa)``, missed keys included), with its
exact interval ``pfr_lo`` / ``pfr_hi``; ``pfa_emp_*`` the share of wrong keys detected there.
``ber_mean_c`` / ``_wm`` / ``_wo``: the mean bit error rate of
the correct and wrong keys, for schemes whose watermark is a string of bits (NaN otherwise).
SNR is eq 30 as written (``snr_db``) and, clearly
labelled, twice that (``snr_db_x2_paper_scale``: the paper's figures look like
20·log10 of the energy ratio; see the README).

Example
-------
>>> import pandas as pd
>>> format_eer(0.0, 1000), format_eer(0.0123, 1000), format_gauss(3.2e-9)
('0 (n=1000)', '0.0123', '3.2e-09')
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np
import pandas as pd

from meshmark import roc

from .paper import paper_values

WRONG_KINDS = {"wrong-marked": "wm", "wrong-original": "wo"}
SCORES = {"ratio": "raw_score", "z": "zscore"}
GROUP = ["mesh", "scheme", "setting", "attack", "level"]
ORDER = ["mesh_index", "setting_index", "attack_index", "level_index"]


def _finite(values: pd.Series) -> np.ndarray:
    x = values.to_numpy(dtype=np.float64)
    return x[np.isfinite(x)]


def _eer_columns(h1: np.ndarray, h0: np.ndarray, prefix: str, missed: int = 0) -> dict[str, Any]:
    """EER columns of one comparison; ``missed`` correct keys that could not be scored count as
    rejected at every threshold (in the empirical statistics as a score below every other)."""
    out = {
        f"eer_emp_{prefix}": math.nan,
        f"eer_emp_{prefix}_lo": math.nan,
        f"eer_emp_{prefix}_hi": math.nan,
        f"eer_gauss_{prefix}": math.nan,
        f"auc_{prefix}": math.nan,
    }
    if h1.size < 2 or h0.size < 2:
        return out
    full = h1
    if missed:
        below = min(float(h1.min()), float(h0.min())) - 1.0
        full = np.concatenate((h1, np.full(missed, below)))
    out[f"eer_emp_{prefix}"] = roc.empirical_eer(full, h0)
    out[f"eer_emp_{prefix}_lo"], out[f"eer_emp_{prefix}_hi"] = roc.eer_confidence_interval(full, h0)
    out[f"eer_gauss_{prefix}"] = roc.gaussian_eer(h1, h0, missed=missed)
    out[f"auc_{prefix}"] = roc.auc(full, h0)
    return out


def _decision_columns(group: pd.DataFrame, by_kind: dict, empty: pd.DataFrame) -> dict[str, Any]:
    """P_fr at the run's p_fa (with its exact interval) and the wrong keys' empirical P_fa there;
    NaN for trials written before the harness recorded its decisions."""
    out: dict[str, Any] = {"p_fa": math.nan, "pfr": math.nan, "pfr_lo": math.nan, "pfr_hi": math.nan,
                           **{f"pfa_emp_{short}": math.nan for short in WRONG_KINDS.values()}}
    if "detected" not in group or "p_fa" not in group:
        return out
    out["p_fa"] = float(group["p_fa"].iloc[0])
    if "zscore" in group and not np.isfinite(group["zscore"].to_numpy(dtype=float)).any():
        return out  # no z-scores (detector: {n_reference: 0}): nothing was decided
    decided = by_kind.get("correct", empty)["detected"].to_numpy(dtype=bool)
    if decided.size:
        misses = int((~decided).sum())  # a key that could not be scored is not detected
        out["pfr"] = misses / decided.size
        out["pfr_lo"], out["pfr_hi"] = roc.clopper_pearson(misses, decided.size)
    for kind, short in WRONG_KINDS.items():
        wrong = by_kind.get(kind, empty)["detected"].to_numpy(dtype=bool)
        if wrong.size:
            out[f"pfa_emp_{short}"] = float(wrong.mean())
    return out


def _mean(values: pd.Series) -> float:
    x = _finite(values)
    return float(x.mean()) if x.size else math.nan


def _std(values: pd.Series) -> float:
    x = _finite(values)
    return float(x.std(ddof=1)) if x.size > 1 else math.nan


def summarise(trials: pd.DataFrame, paper: str | None = None) -> pd.DataFrame:
    """The EER table of a trial table (see the module docstring for the columns).

    Parameters
    ----------
    trials : DataFrame
        The tidy trial table written by the runner (``trials.parquet``).
    paper : {"table1", "table2"}, optional
        Add the paper's EER and SNR beside each matching row.
    """
    rows = []
    for _, group in trials.groupby(ORDER, sort=True):
        first = group.iloc[0]
        by_kind = {kind: part for kind, part in group.groupby("key_kind")}
        empty = group.iloc[0:0]
        correct = by_kind.get("correct", empty)
        row: dict[str, Any] = {name: first[name] for name in GROUP}
        row["scheme_params"] = first["scheme_params"]
        row["level_value"] = first["level_value"]
        scored = np.isfinite(correct["raw_score"].to_numpy(dtype=np.float64))
        row["n_correct"] = int(scored.sum())
        # a correct key that could not be scored is a miss, in every EER
        row["n_missed"] = int((~scored).sum())
        for kind, short in WRONG_KINDS.items():
            row[f"n_{short}"] = int(np.isfinite(by_kind.get(kind, empty)["raw_score"]).sum())
        for kind, short in WRONG_KINDS.items():
            wrong = by_kind.get(kind, empty)
            for score, column in SCORES.items():
                row.update(_eer_columns(_finite(correct[column]), _finite(wrong[column]), f"{score}_{short}",
                                        missed=row["n_missed"]))
        for kind, short in (("correct", "c"), *WRONG_KINDS.items()):
            part = by_kind.get(kind, empty)
            row[f"ratio_mean_{short}"] = _mean(part["ratio"])
            row[f"ratio_std_{short}"] = _std(part["ratio"])
            # schemes that carry bits (cho-*): the mean bit error rate; NaN for zero-bit schemes
            row[f"ber_mean_{short}"] = _mean(part["bit_error_rate"]) if "bit_error_rate" in part else math.nan
        row.update(_decision_columns(group, by_kind, empty))
        row["snr_db"] = _mean(correct["snr_db"])  # eq 30 as written
        row["snr_db_x2_paper_scale"] = 2.0 * row["snr_db"]
        row["centred_snr_db"] = _mean(correct["centred_snr_db"])
        row["rms_displacement"] = _mean(correct["embed_rms"]) if "embed_rms" in correct else math.nan
        # the share of correct keys whose embedding reached its target before its pass limit
        converged = correct["embed_converged"] if "embed_converged" in correct else None
        row["embed_converged_share"] = (float(converged.astype(bool).mean())
                                        if converged is not None and len(converged) else math.nan)
        row["vertices_mean"] = _mean(correct["n_vertices"])
        row["vertices_original_mean"] = _mean(by_kind.get("wrong-original", empty)["n_vertices"])
        row["reached_mean"] = _mean(correct["reached"])
        row["axis_drift_deg_mean"] = _mean(correct["axis_drift_deg"])
        row["detect_errors"] = int((group["detect_error"].astype(str) != "").sum())
        if paper:
            params = json.loads(first["scheme_params"])
            level = first["level_value"] if np.isfinite(first["level_value"]) else first["level"]
            values = paper_values(paper, attack=first["attack"], level=level, scheme_params=params)
            values = values or {"paper_eer": math.nan, "paper_snr_db": math.nan, "paper_row": ""}
            row.update(values)
        rows.append(row)
    return pd.DataFrame(rows)


# ---- formatting --------------------------------------------------------------------------------
def format_eer(value: float, n: int) -> str:
    """An empirical EER: ``0 (n=…)`` when it is zero (it resolves only about 1/n)."""
    if value is None or not np.isfinite(value):
        return "—"
    if value == 0:
        return f"0 (n={n})"
    return f"{value:.3g}"


def format_gauss(value: float) -> str:
    """A Gaussian-fit EER (values below double precision shown as a bound)."""
    if value is None or not np.isfinite(value):
        return "—"
    if value == 0:
        return "<1e-300"
    return f"{value:.2g}" if value < 0.01 else f"{value:.3f}"


def format_rate(value: float) -> str:
    """A rate such as P_fr: exactly 0 and 1 as such, else three significant digits.

    Examples
    --------
    >>> format_rate(0.0), format_rate(0.123456), format_rate(float("nan"))
    ('0', '0.123', '—')
    """
    if value is None or not np.isfinite(value):
        return "—"
    return f"{value:g}" if value in (0.0, 1.0) else f"{value:.3g}"


def _p_fa_text(table: pd.DataFrame) -> str:
    values = _finite(table["p_fa"]) if "p_fa" in table else np.zeros(0)
    return f"{values[0]:g}" if values.size else "—"


def _ci(lo: float, hi: float) -> str:
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "—"
    return f"[{lo:.2g}, {hi:.2g}]"


def _num(value: float, digits: int = 1) -> str:
    return "—" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _mesh_size(rows: pd.DataFrame) -> str:
    """A mesh heading's vertex count: the unattacked original's where a row has it (level 0 or
    no attack), else the first row's attacked original, said as such."""
    unattacked = rows["attack"].eq("none")
    if "level_value" in rows:
        unattacked |= pd.to_numeric(rows["level_value"], errors="coerce").eq(0.0)
    first = rows[unattacked].iloc[0] if unattacked.any() else rows.iloc[0]
    vertices = f"{_num(first['vertices_original_mean'], 0)} vertices"
    return vertices if unattacked.any() else f"{vertices} after {first['attack']} {first['level']}"


def to_markdown(table: pd.DataFrame, *, title: str = "", paper: str | None = None) -> str:
    """Markdown of the EER table: one section per mesh, in it one table per wrong-key kind."""
    from .paper import PAPER_TABLES

    lines = [f"# {title}" if title else "# EER table", ""]
    lines.append(
        "Empirical EER: on the empirical ROC (resolves ~1/n; `0 (n=N)` = the samples are "
        "separated). Gaussian EER: eq 33 fit, Φ(−(μ1−μ0)/(σ0+σ1)). CI: exact 95 % "
        "(Clopper–Pearson) of the empirical EER. P_fr: the share of correct keys not detected by "
        "z > Φ⁻¹(1 − p_fa) (keys that could not be scored count as missed), with its exact 95 % CI; "
        "P_fa emp: the share of wrong keys detected there. SNR: eq 30 as written; `×2` is twice "
        "eq 30, the scale the paper's figures appear to use."
    )
    if ratio_name(table) == "score":
        lines += ["", SCORE_NOTE]
    if paper:
        lines += ["", f"Paper: {PAPER_TABLES.get(paper, paper)} (another mesh; wrong-key kind not stated)."]
    settings_vary = table["setting"].nunique() > 1 if len(table) else False
    with_bits = "ber_mean_c" in table and bool(np.isfinite(table["ber_mean_c"]).any())
    meshes = list(dict.fromkeys(table["mesh"])) if len(table) else []
    for mesh in meshes:
        rows = table[table["mesh"] == mesh]
        lines += ["", f"## {mesh} ({_mesh_size(rows)})"]
        for kind, short in WRONG_KINDS.items():
            lines += _kind_table(rows, kind, short, settings_vary, with_bits, paper)
    return "\n".join(lines) + "\n"


#: what a table or figure calls ``score`` where not every setting reads the paper's ``D_w``
SCORE_NOTE = ("score: each setting's own detection statistic (the paper's D_w for poa and spoa, "
              "spoa-robust's `statistic`, the key correlation of cho-1 and cho-2).")


def ratio_name(frame: pd.DataFrame, tex: bool = False) -> str:
    """What the ``ratio`` column of trials or a table is, for a label: ``D_w`` where every setting
    reads the paper's ratio (``poa``, ``spoa`` and ``spoa-robust`` with ``statistic: tail``), else
    ``score`` (``tail-contrast``, Cho's correlation, a plugin's own statistic); ``tex``: ``$D_w$``.

    >>> import pandas as pd
    >>> ratio_name(pd.DataFrame({"scheme": ["spoa"], "scheme_params": ['{"b": 0.6}']}), tex=True)
    '$D_w$'
    >>> robust = {"scheme": ["spoa-robust"], "scheme_params": ['{"statistic": "tail-contrast"}']}
    >>> ratio_name(pd.DataFrame(robust))
    'score'
    """
    paper = "scheme" in frame and "scheme_params" in frame
    if paper:
        for scheme, params in frame[["scheme", "scheme_params"]].drop_duplicates().itertuples(index=False):
            statistic = json.loads(params).get("statistic", "tail") if isinstance(params, str) else "tail"
            paper = paper and scheme in ("poa", "spoa", "spoa-robust") and statistic == "tail"
    if not paper:
        return "score"
    return "$D_w$" if tex else "D_w"


def _kind_table(table: pd.DataFrame, kind: str, short: str, settings_vary: bool, with_bits: bool,
                paper: str | None) -> list[str]:
    """One mesh's rows against one wrong-key kind, as markdown lines."""
    what = (
        "wrong keys on the attacked mesh watermarked with another key"
        if kind == "wrong-marked"
        else "wrong keys on the attacked original (unmarked) mesh"
    )
    lines = ["", f"### H0 = {kind}: {what}", ""]
    with_decision = "pfr" in table and bool(np.isfinite(table["pfr"]).any())
    p_fa = _p_fa_text(table)
    name = ratio_name(table)
    header = [*(["setting"] if settings_vary else []), "attack", "level", "n H1/H0 (missed: not scored)",
              f"EER emp ({name})", "95% CI", f"EER Gauss ({name})", "EER emp (z)", "EER Gauss (z)",
              *([f"P_fr at p_fa={p_fa}", "95% CI", "P_fa emp"] if with_decision else []),
              f"{name} H1 / H0", *(["BER H1 / H0"] if with_bits else []), "SNR eq30 dB", "SNR ×2 dB",
              "vertices"]
    if paper:
        header += ["paper EER", "paper SNR dB"]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join("---" for _ in header) + "|")
    for _, row in table.iterrows():
        n1, n0 = int(row["n_correct"]), int(row[f"n_{short}"])
        missed = int(row.get("n_missed", 0) or 0)
        n = min(n1 + missed, n0)
        counts = f"{n1}+{missed} missed/{n0}" if missed else f"{n1}/{n0}"
        cells = [*([str(row["setting"])] if settings_vary else []),
                 str(row["attack"]), str(row["level"]), counts,
                 format_eer(row[f"eer_emp_ratio_{short}"], n),
                 _ci(row[f"eer_emp_ratio_{short}_lo"], row[f"eer_emp_ratio_{short}_hi"]),
                 format_gauss(row[f"eer_gauss_ratio_{short}"]),
                 format_eer(row[f"eer_emp_z_{short}"], n),
                 format_gauss(row[f"eer_gauss_z_{short}"]),
                 *([format_rate(row["pfr"]), _ci(row["pfr_lo"], row["pfr_hi"]),
                    format_rate(row[f"pfa_emp_{short}"])] if with_decision else []),
                 f"{_num(row['ratio_mean_c'], 3)} / {_num(row[f'ratio_mean_{short}'], 3)}",
                 *([f"{_num(row['ber_mean_c'], 3)} / {_num(row[f'ber_mean_{short}'], 3)}"]
                   if with_bits else []),
                 _num(row["snr_db"]), _num(row["snr_db_x2_paper_scale"]),
                 _num(row["vertices_mean"], 0)]
        if paper:
            cells += [format_gauss(row.get("paper_eer", math.nan)),
                      _num(row.get("paper_snr_db", math.nan), 2)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# ---- LaTeX ----------------------------------------------------------------------------------------
_TEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}
_SCIENTIFIC = re.compile(r"(\d+(?:\.\d+)?)e([+-]?)0*(\d+)")


def tex_escape(text: object) -> str:
    r"""Text for a LaTeX table cell, its special characters escaped.

    Examples
    --------
    >>> print(tex_escape("spoa t_deg=1.4 & 50%"))
    spoa t\_deg=1.4 \& 50\%
    """
    return "".join(_TEX_SPECIAL.get(c, c) for c in str(text))


def tex_number(text: str) -> str:
    r"""A number as :func:`format_eer` / :func:`format_gauss` write it, in LaTeX maths.

    Examples
    --------
    >>> print(tex_number("3.2e-09"), tex_number("<1e-300"), tex_number("0 (n=6)"), tex_number("—"))
    $3.2\times10^{-9}$ $<10^{-300}$ 0 ($n=6$) --
    """
    if text == "—":
        return "--"
    match = re.fullmatch(r"0 \(n=(\d+)\)", text)
    if match:
        return f"0 ($n={match.group(1)}$)"

    def power(m: re.Match) -> str:
        mantissa, sign, exponent = m.group(1), "-" if m.group(2) == "-" else "", m.group(3)
        scale = f"10^{{{sign}{exponent}}}"
        return scale if mantissa == "1" else f"{mantissa}\\times{scale}"

    converted = _SCIENTIFIC.sub(power, text)
    if converted == text and not text.startswith("<"):
        return text
    return f"${converted}$"


def _tex_ci(lo: float, hi: float) -> str:
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "--"
    return f"[{tex_number(f'{lo:.2g}')}, {tex_number(f'{hi:.2g}')}]"


def to_latex(table: pd.DataFrame, *, title: str = "") -> str:
    r"""LaTeX (booktabs) of the EER table: per mesh, one ``table`` per wrong-key kind.

    Values and their intervals stand in separate columns; ``\usepackage{booktabs}`` is all the
    preamble needs.

    Examples
    --------
    >>> import pandas as pd
    >>> row = {"mesh": "bunny", "setting": "spoa", "attack": "simplify", "level": "0.1",
    ...        "vertices_original_mean": 3485.0, "n_correct": 20, "n_missed": 0, "n_wm": 20, "n_wo": 20,
    ...        "snr_db": 60.4, "p_fa": 1e-6, "pfr": 0.05, "pfr_lo": 0.001, "pfr_hi": 0.25}
    >>> for short in ("wm", "wo"):
    ...     row.update({f"eer_emp_ratio_{short}": 0.0, f"eer_emp_ratio_{short}_lo": 0.0,
    ...                 f"eer_emp_ratio_{short}_hi": 0.09, f"eer_gauss_ratio_{short}": 3.2e-9,
    ...                 f"eer_gauss_z_{short}": 1e-8})
    >>> tex = to_latex(pd.DataFrame([row]))
    >>> print(tex.splitlines()[11])
    simplify & 0.1 & 0 ($n=20$) & [0, 0.09] & $3.2\times10^{-9}$ & $10^{-8}$ & 0.05 & [0.001, 0.25] & 60.4 \\
    """
    lines = [f"% {tex_escape(title or 'EER table')}: written by meshmark; needs \\usepackage{{booktabs}}",
             "% EER emp: on the empirical ROC, 95 % CI exact (Clopper-Pearson); EER Gauss: eq 33 fit;",
             "% P_fr: correct keys not detected at the run's p_fa (z > Phi^-1(1 - p_fa)), 95 % CI exact."]
    settings_vary = table["setting"].nunique() > 1 if len(table) else False
    p_fa = _p_fa_text(table)
    p_fa_tex = tex_number(p_fa) if p_fa != "—" else "--"
    for mesh in dict.fromkeys(table["mesh"]) if len(table) else []:
        rows = table[table["mesh"] == mesh]
        vertices = tex_escape(_mesh_size(rows))
        for kind, short in WRONG_KINDS.items():
            what = ("wrong keys on the attacked mesh marked with another key" if kind == "wrong-marked"
                    else "wrong keys on the attacked original")
            name = ratio_name(rows, tex=True)
            head = [*(["setting"] if settings_vary else []), "attack", "level",
                    rf"EER$_\mathrm{{emp}}$ ({name})",
                    r"95\,\% CI", rf"EER$_\mathrm{{Gauss}}$ ({name})", r"EER$_\mathrm{Gauss}$ ($z$)",
                    f"$P_{{fr}}$ at $p_{{fa}}={p_fa_tex.strip('$')}$", r"95\,\% CI", "SNR (dB)"]
            lines += ["", r"\begin{table}[t]", r"\centering",
                      f"\\caption{{{tex_escape(mesh)} ({vertices}): $H_0$ = {what}}}",
                      r"\begin{tabular}{" + "l" * (3 if settings_vary else 2) + "r" * 7 + "}",
                      r"\toprule", " & ".join(head) + r" \\", r"\midrule"]
            for _, row in rows.iterrows():
                n = min(int(row["n_correct"]) + int(row.get("n_missed", 0) or 0), int(row[f"n_{short}"]))
                cells = [*([tex_escape(row["setting"])] if settings_vary else []),
                         tex_escape(row["attack"]), tex_escape(row["level"]),
                         tex_number(format_eer(row[f"eer_emp_ratio_{short}"], n)),
                         _tex_ci(row[f"eer_emp_ratio_{short}_lo"], row[f"eer_emp_ratio_{short}_hi"]),
                         tex_number(format_gauss(row[f"eer_gauss_ratio_{short}"])),
                         tex_number(format_gauss(row[f"eer_gauss_z_{short}"])),
                         tex_number(format_rate(row.get("pfr", math.nan))),
                         _tex_ci(row.get("pfr_lo", math.nan), row.get("pfr_hi", math.nan)),
                         _num(row["snr_db"])]
                lines.append(" & ".join(cells) + r" \\")
            lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


# ---- several scheme settings side by side -------------------------------------------------------
def _median_over_meshes(part: pd.DataFrame, setting: str, column: str) -> float:
    """Median of ``column`` over the finite rows of ``setting`` in one attack level's table rows."""
    values = _finite(part.loc[part["setting"] == setting, column])
    return float(np.median(values)) if values.size else math.nan


def compare_settings(table: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Scheme settings side by side: EER per attack level and distortion per setting.

    Parameters
    ----------
    table : DataFrame
        The output of :func:`summarise`.

    Returns
    -------
    (eer, distortion) : (DataFrame, DataFrame)
        ``eer``: one row per attack and level, columns ``<setting> wo`` / ``<setting> wm``
        holding the median over meshes of the Gaussian EER of ``D_w`` (eq 33) against
        wrong keys on the attacked original / marked mesh, and ``meshes`` (how many).
        ``distortion``: one row per setting and mesh with the mean SNR (eq 30), the centred
        SNR and the RMS vertex displacement relative to the bounding-box diagonal.

    Examples
    --------
    >>> import pandas as pd
    >>> t = pd.DataFrame({"mesh": ["a", "b"], "setting": ["s", "s"], "attack": ["x", "x"],
    ...                   "level": ["0.1", "0.1"],
    ...                   "eer_gauss_ratio_wo": [1e-3, 1e-5], "eer_gauss_ratio_wm": [0.1, 0.2],
    ...                   "snr_db": [60.0, 62.0], "centred_snr_db": [50.0, 52.0],
    ...                   "rms_displacement": [1e-4, 2e-4]})
    >>> eer, distortion = compare_settings(t)
    >>> float(eer.loc[0, "s wo"]), float(eer.loc[0, "s wm"])
    (0.000505, 0.15000000000000002)
    """
    settings = list(dict.fromkeys(table["setting"]))
    rows = []
    for (attack, level), part in table.groupby(["attack", "level"], sort=False):  # table order
        row: dict[str, Any] = {"attack": attack, "level": level, "meshes": int(part["mesh"].nunique())}
        for setting in settings:
            for short in ("wo", "wm"):
                row[f"{setting} {short}"] = _median_over_meshes(part, setting, f"eer_gauss_ratio_{short}")
        rows.append(row)
    eer = pd.DataFrame(rows)
    distortion = (
        table[table["attack"] == table["attack"].iloc[0]]  # every attack starts from the same embeds
        .groupby(["setting", "mesh"], sort=False)[["snr_db", "centred_snr_db", "rms_displacement"]]
        .mean()
        .reset_index()
    )
    return eer, distortion


def compare_bit_errors(table: pd.DataFrame) -> pd.DataFrame:
    """The mean bit error rate of the correct key per attack level, median over meshes, for the
    settings whose watermark is a string of bits: one row per attack and level, one column
    per such setting (none if no setting carries bits).

    Examples
    --------
    >>> import pandas as pd
    >>> t = pd.DataFrame({"mesh": ["a", "b", "a"], "setting": ["cho", "cho", "spoa"],
    ...                   "attack": ["x"] * 3, "level": ["0.1"] * 3,
    ...                   "ber_mean_c": [0.1, 0.3, float("nan")]})
    >>> compare_bit_errors(t).to_dict("records")
    [{'attack': 'x', 'level': '0.1', 'cho': 0.2}]
    """
    if "ber_mean_c" not in table:
        return pd.DataFrame(columns=["attack", "level"])
    carrying = [s for s in dict.fromkeys(table["setting"])
                if np.isfinite(table.loc[table["setting"] == s, "ber_mean_c"]).any()]
    rows = []
    for (attack, level), part in table.groupby(["attack", "level"], sort=False):
        row: dict[str, Any] = {"attack": attack, "level": level}
        for setting in carrying:
            row[setting] = _median_over_meshes(part, setting, "ber_mean_c")
        rows.append(row)
    return pd.DataFrame(rows, columns=["attack", "level", *carrying])


def compare_markdown(table: pd.DataFrame, title: str = "") -> str:
    """Markdown of :func:`compare_settings`: the EER grid, then the distortion of each setting."""
    eer, distortion = compare_settings(table)
    settings = list(dict.fromkeys(table["setting"]))
    name = ratio_name(table)
    lines = [f"# {title}" if title else "# Scheme comparison", ""]
    lines.append(
        f"Median over meshes of the Gaussian EER (eq 33) of `{name}`; `wo` = wrong keys on the "
        "attacked original, `wm` = wrong keys on the attacked mesh marked with another key. Lower is better."
    )
    if name == "score":
        lines += ["", SCORE_NOTE]
    lines += ["", "| attack | level | " + " | ".join(f"{s} wo / wm" for s in settings) + " |"]
    lines.append("|---|---|" + "---|" * len(settings))
    for _, row in eer.iterrows():
        cells = [f"{format_gauss(row[f'{s} wo'])} / {format_gauss(row[f'{s} wm'])}" for s in settings]
        lines.append(f"| {row['attack']} | {row['level']} | " + " | ".join(cells) + " |")
    lines += ["", "| setting | mesh | SNR eq 30 dB | centred SNR dB | RMS displacement / diagonal |",
              "|---|---|---|---|---|"]
    for _, row in distortion.iterrows():
        lines.append(f"| {row['setting']} | {row['mesh']} | {_num(row['snr_db'])} | "
                     f"{_num(row['centred_snr_db'])} | {row['rms_displacement']:.2e} |")
    bit_errors = compare_bit_errors(table)
    carrying = [c for c in bit_errors.columns if c not in ("attack", "level")]
    if carrying:
        lines += ["", "Bit error rate of the correct key (mean over keys, median over meshes), for the "
                  "schemes whose watermark is a string of bits:", "",
                  "| attack | level | " + " | ".join(carrying) + " |", "|---|---|" + "---|" * len(carrying)]
        for _, row in bit_errors.iterrows():
            lines.append(f"| {row['attack']} | {row['level']} | "
                         + " | ".join(_num(row[c], 3) for c in carrying) + " |")
    return "\n".join(lines) + "\n"
