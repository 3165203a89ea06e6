"""Tables and figures ready for a paper: table.tex, intervals in their own columns, the trials'
decision at the configured p_fa and P_fr there; PDFs with TrueType fonts, 300 dpi PNGs, one panel
per figure, bounds drawn as bounds; the command line's --version, config-schema, plot --format."""

from __future__ import annotations

import json
import math
import re
import struct
import zlib

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy.special import ndtri

from experiments import plots
from experiments.cli import main
from experiments.runner import run
from experiments.tables import summarise, to_latex, to_markdown


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A small real run: SPOA on the small Bunny, 4 + 4 keys, no attack and 30 % decimation."""
    folder = tmp_path_factory.mktemp("run")
    config = {"name": "reports", "meshes": ["bunny-small"], "scheme": {"name": "spoa"},
              "keys": {"correct": 4, "wrong": 4, "seed": 2},
              "attacks": [{"name": "none"}, {"name": "simplify", "levels": [0.3]}],
              "executor": {"kind": "serial"}, "detector": {"n_reference": 16, "p_fa": 1e-3}}
    path = folder / "reports.yaml"
    path.write_text(yaml.safe_dump(config))
    out = folder / "out"
    summary = run(path, out_dir=out, progress=False, verbose=False, figures=True)
    return out, summary


def test_trials_carry_the_decision_at_the_configured_p_fa(finished_run):
    out, _ = finished_run
    trials = pd.read_parquet(out / "trials.parquet")
    assert trials["detected"].dtype == bool and (trials["p_fa"] == 1e-3).all()
    expected = np.nan_to_num(trials["zscore"].to_numpy(), nan=-np.inf) > ndtri(1 - 1e-3)
    assert np.array_equal(trials["detected"].to_numpy(), expected)  # the rule of meshmark.detect
    plain = trials[(trials["attack"] == "none") & (trials["key_kind"] == "correct")]
    assert plain["detected"].all()


def test_tables_give_p_fr_at_that_p_fa_and_intervals_in_their_own_columns(finished_run):
    out, summary = finished_run
    table = pd.read_csv(out / "table.csv")
    trials = pd.read_parquet(out / "trials.parquet")
    for _, row in table.iterrows():
        correct = trials[(trials["attack"] == row["attack"]) & (trials["key_kind"] == "correct")]
        assert row["pfr"] == pytest.approx(1 - correct["detected"].mean())
        assert 0 <= row["pfr_lo"] <= row["pfr"] <= row["pfr_hi"] <= 1
        assert row["p_fa"] == 1e-3
        for short in ("wm", "wo"):
            assert row[f"eer_emp_ratio_{short}_lo"] <= row[f"eer_emp_ratio_{short}_hi"]
    markdown = (out / "table.md").read_text()
    assert "## bunny-small" in markdown and "| P_fr at p_fa=0.001 | 95% CI | P_fa emp |" in markdown
    assert "| EER emp (D_w) | 95% CI |" in markdown and "0 (n=4) [" not in markdown  # not in one cell
    tex = (out / "table.tex").read_text()
    assert summary["files"]["table_tex"] == str(out / "table.tex")
    for command in (r"\begin{tabular}", r"\toprule", r"\midrule", r"\bottomrule"):
        assert tex.count(command) == 2, command  # booktabs: a table per wrong-key kind
    assert r"$P_{fr}$ at $p_{fa}=0.001$" in tex and r"bunny-small (3485 vertices)" in tex
    rows = [line for line in tex.splitlines() if line.startswith(("none", "simplify"))]
    assert len(rows) == 4 and all(line.count("&") == 8 and line.endswith(r"\\") for line in rows)


def test_latex_escapes_text_and_writes_numbers_as_maths():
    nan = math.nan
    row = {"mesh": "my_scan #2", "setting": "spoa", "attack": "noise", "level": "50%", "n_correct": 3,
           "n_missed": 1, "n_wm": 4, "n_wo": 4, "vertices_original_mean": 10.0, "snr_db": 60.0,
           "p_fa": 1e-6, "pfr": 0.25, "pfr_lo": 0.006, "pfr_hi": 0.81}
    for short in ("wm", "wo"):
        row.update({f"eer_emp_ratio_{short}": 0.125, f"eer_emp_ratio_{short}_lo": 0.01,
                    f"eer_emp_ratio_{short}_hi": 0.5, f"eer_gauss_ratio_{short}": 0.0,
                    f"eer_gauss_z_{short}": nan})
    tex = to_latex(pd.DataFrame([row]))
    assert r"my\_scan \#2" in tex and r"50\%" in tex and r"$<10^{-300}$" in tex and "& -- &" in tex


def test_old_trials_without_decisions_still_summarise():
    trials = pd.DataFrame({
        "mesh": "m", "mesh_index": 0, "scheme": "s", "setting": "s", "setting_index": 0, "attack": "none",
        "attack_index": 0, "level": "0", "level_index": 0, "level_value": 0.0, "scheme_params": "{}",
        "key_kind": ["correct"] * 3 + ["wrong-original"] * 3, "raw_score": [5.0, 6, 7, 0, 1, 2],
        "zscore": [5.0, 6, 7, 0, 1, 2], "ratio": [5.0, 6, 7, 0, 1, 2], "snr_db": 60.0,
        "centred_snr_db": 50.0, "n_vertices": 10, "reached": 0.0, "axis_drift_deg": 0.0, "detect_error": "",
    })
    table = summarise(trials)
    assert math.isnan(table.loc[0, "pfr"]) and table.loc[0, "eer_emp_ratio_wo"] == 0


def test_the_table_says_how_many_embeddings_converged():
    trials = pd.DataFrame({
        "mesh": "m", "mesh_index": 0, "scheme": "s", "setting": "s", "setting_index": 0, "attack": "none",
        "attack_index": 0, "level": "0", "level_index": 0, "level_value": 0.0, "scheme_params": "{}",
        "key_kind": ["correct"] * 4 + ["wrong-original"] * 4, "raw_score": [5.0, 6, 7, 8, 0, 1, 2, 3],
        "zscore": [5.0, 6, 7, 8, 0, 1, 2, 3], "ratio": [5.0, 6, 7, 8, 0, 1, 2, 3], "snr_db": 60.0,
        "centred_snr_db": 50.0, "n_vertices": 10, "reached": 0.0, "axis_drift_deg": 0.0, "detect_error": "",
        "embed_converged": [True, False, True, True] + [False] * 4,
    })
    assert summarise(trials).loc[0, "embed_converged_share"] == 0.75


def _png_dpi(path) -> float:
    content = path.read_bytes()
    at = content.index(b"pHYs")
    per_metre = struct.unpack(">I", content[at + 4:at + 8])[0]
    return per_metre * 0.0254


def _pdf_fonts(path) -> set[bytes]:
    """The font subtypes a PDF declares, its compressed object streams included."""
    content = path.read_bytes()
    texts = [content]
    for stream in re.findall(rb"stream\r?\n(.*?)endstream", content, flags=re.S):
        try:
            texts.append(zlib.decompress(stream))
        except zlib.error:
            pass
    subtype = rb"/Subtype\s*/(Type3|TrueType|Type0|CIDFontType2|Type1|CIDFontType0)"
    return {match for text in texts for match in re.findall(subtype, text)}


def test_figures_embed_truetype_fonts_and_png_at_300_dpi(finished_run):
    out, summary = finished_run
    figures = [p for p in (out / "figures").iterdir()]
    names = {p.name for p in figures}
    for score in ("ratio", "z"):  # one panel per figure: D_w and z-score in separate files
        assert f"roc-bunny-small-simplify-wrong-original-{score}.pdf" in names
    assert "hist-bunny-small-none.pdf" in names and "hist-bunny-small-none.png" in names
    assert "roc-bunny-small-none-wrong-marked.pdf" not in names  # the composite is an option
    pdfs = [p for p in figures if p.suffix == ".pdf"]
    for pdf in pdfs:
        fonts = _pdf_fonts(pdf)
        assert b"Type3" not in fonts and b"CIDFontType2" in fonts, (pdf.name, fonts)  # Type 42: TrueType
    assert all(_png_dpi(p) == pytest.approx(300, abs=0.5) for p in figures if p.suffix == ".png")


def test_plot_redraws_in_the_formats_asked_with_the_composites(finished_run, capsys):
    out, _ = finished_run
    assert main(["plot", str(out), "--format", "svg", "--composite"]) == 0
    written = capsys.readouterr().out.split()
    assert any(w.endswith("roc-bunny-small-none-wrong-marked.svg") for w in written)
    assert all(not w.endswith((".pdf", ".png")) for w in written if w.startswith("/"))
    assert main(["plot", str(out), "--format", "pdf,tiff"]) == 2
    err = capsys.readouterr().err
    assert "choose among pdf, png, svg" in err and err.count("\n") == 1


def test_a_fully_separated_level_is_marked_on_the_roc():
    plt = plots._pyplot()
    rng = np.random.default_rng(0)
    rows = [{"key_kind": kind, "raw_score": value, "setting": "s", "attack": "a", "level": "0"}
            for kind, values in (("correct", rng.normal(10, 1, 30)),
                                 ("wrong-original", rng.normal(0, 1, 40)))
            for value in values]
    with plots._style():
        fig, ax = plt.subplots()
        plots._roc_panel(ax, [pd.DataFrame(rows)], "wrong-original", "raw_score", "t", ["a 0"])
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("(separated)" in t for t in texts) and any("separated: $P_{fa} < 1/n_0$" in t for t in texts)
    bound = [line for line in ax.get_lines()
             if line.get_marker() == "o" and line.get_markerfacecolor() == "none"]
    assert bound and np.allclose(bound[0].get_xydata(), [[1 / 40, 1 / 30]])
    plt.close(fig)


def _roc_trials(settings: list[str], levels: list[str], gap: float) -> pd.DataFrame:
    rng = np.random.default_rng(3)
    rows = [{"mesh": "foot", "attack": "similarity", "setting": setting, "setting_index": i, "level": level,
             "level_index": j, "key_kind": kind, "raw_score": value, "zscore": np.nan}
            for i, setting in enumerate(settings) for j, level in enumerate(levels)
            for kind, values in (("correct", rng.normal(gap + i, 1, 100)),
                                 ("wrong-original", rng.normal(0, 1, 100)))
            for value in values]
    return pd.DataFrame(rows)


def test_a_crowded_roc_puts_its_legend_below_the_panel_and_keeps_the_panel(tmp_path, monkeypatch):
    import warnings

    # eight separated curves with long labels, as `make compare`'s similarity panels have them
    crowded = _roc_trials(["spoa", "spoa-robust", "cho-1 alpha=0.05", "cho-2 alpha=0.3"], ["0.5", "2.0"],
                          gap=20)
    plain = _roc_trials(["spoa"], ["0.1", "0.2", "0.3"], gap=2)
    assert plots._legend_below(["cho-2 alpha=0.3, similarity 0.5"] * 8)[0]
    assert not plots._legend_below(["simplify 0.1"] * 6)[0]  # Table 2's figures keep it inside
    below, (_, height) = plots._legend_below(["x"] * 20)
    assert below and height > plots.PANEL_SIZE[1] + 20 * plots.LEGEND_ENTRY_INCHES

    def draw(trials):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # matplotlib's "axes sizes collapsed to zero" among them
            with plots._style():
                return plots.draw_roc(trials, tmp_path, ("png", "pdf"), False, False)  # PNG, then PDF

    assert len(draw(crowded)) == 2 and len(draw(plain)) == 2
    monkeypatch.setattr(plots, "LEGEND_INSIDE_CURVES", 100)  # the crowded legend kept inside
    monkeypatch.setattr(plots, "LEGEND_INSIDE_CHARS", 1000)
    with pytest.raises(UserWarning, match="collapsed"):
        draw(crowded)


def test_eer_values_below_the_floor_are_drawn_as_bounds():
    plt = plots._pyplot()
    table = pd.DataFrame({"mesh": "m", "setting": ["a", "b"] * 2, "attack": "x",
                          "level": ["0.1"] * 2 + ["0.3"] * 2, "eer_gauss_ratio_wo": [1e-30, 1e-3, 1e-5, 0.2],
                          "eer_gauss_ratio_wm": [0.1, 0.2, 0.3, 0.4], "snr_db": 60.0, "centred_snr_db": 50.0,
                          "rms_displacement": 1e-4, "scheme": "spoa", "scheme_params": '{"b": 0.6}'})
    fig = plots.eer_by_level_figure(table)
    (ax,) = [a for a in fig.axes if a.get_visible()]
    floored = [line for line in ax.get_lines() if line.get_marker() == "v"]
    assert len(floored) == 1 and floored[0].get_ydata()[0] == plots.FLOOR
    assert floored[0].get_markerfacecolor() == "none"
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("drawn at the floor, a bound" in t for t in texts)
    assert ax.get_ylabel() == "Gaussian EER ($D_w$)"
    plt.close(fig)
    # a setting that does not read the paper's ratio: the axis says so
    robust = ["spoa-robust", '{"statistic": "tail-contrast"}']
    table.loc[table["setting"] == "b", ["scheme", "scheme_params"]] = robust
    fig = plots.eer_by_level_figure(table)
    (ax,) = [a for a in fig.axes if a.get_visible()]
    assert ax.get_ylabel() == "Gaussian EER (score)"
    plt.close(fig)


def test_version_and_config_schema(capsys):
    with pytest.raises(SystemExit) as exit_code:
        main(["--version"])
    assert exit_code.value.code == 0 and capsys.readouterr().out.strip() == "meshmark 0.1.0"
    assert main(["config-schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["title"] == "meshmark experiment config" and "meshes" in schema["required"]
    detector = schema["$defs"]["DetectorSpec"]["properties"]
    assert detector["p_fa"]["default"] == 1e-6 and detector["n_reference"]["default"] == 64


def test_tables_and_figures_name_the_score_where_it_is_not_the_papers_ratio(finished_run):
    from experiments.tables import SCORE_NOTE, compare_markdown, to_latex, to_markdown

    out, _ = finished_run
    table = pd.read_csv(out / "table.csv")
    assert "EER emp (D_w)" in to_markdown(table) and SCORE_NOTE not in to_markdown(table)
    table["scheme"], table["scheme_params"] = "spoa-robust", '{"statistic": "tail-contrast"}'
    markdown = to_markdown(table)
    assert "| EER emp (score) | 95% CI | EER Gauss (score) |" in markdown and SCORE_NOTE in markdown
    assert "D_w" not in markdown.split(SCORE_NOTE)[1]
    assert r"EER$_\mathrm{emp}$ (score)" in to_latex(table) and "of `score`" in compare_markdown(table)


def _simplify_trials(levels: list[float], vertices: list[int]) -> pd.DataFrame:
    parts = []
    for index, (level, n) in enumerate(zip(levels, vertices, strict=True)):
        parts.append(pd.DataFrame({
            "mesh": "m", "mesh_index": 0, "scheme": "s", "setting": "s", "setting_index": 0,
            "attack": "simplify", "attack_index": 0, "level": f"{level:g}", "level_index": index,
            "level_value": level, "scheme_params": "{}",
            "key_kind": ["correct"] * 3 + ["wrong-original"] * 3, "raw_score": [5.0, 6, 7, 0, 1, 2],
            "zscore": [5.0, 6, 7, 0, 1, 2], "ratio": [5.0, 6, 7, 0, 1, 2], "snr_db": 60.0,
            "centred_snr_db": 50.0, "n_vertices": n, "reached": level, "axis_drift_deg": 0.0,
            "detect_error": "",
        }))
    return pd.concat(parts, ignore_index=True)


def test_mesh_heading_gives_the_original_size_or_says_which_copy_it_counts():
    with_original = summarise(_simplify_trials([0.0, 0.5], [10, 5]))
    assert "## m (10 vertices)" in to_markdown(with_original)
    # no unattacked level: the count is the decimated copy's, and the heading says so
    decimated_only = summarise(_simplify_trials([0.3, 0.5], [7, 5]))
    assert "## m (7 vertices after simplify 0.3)" in to_markdown(decimated_only)
    assert r"m (7 vertices after simplify 0.3)" in to_latex(decimated_only)
