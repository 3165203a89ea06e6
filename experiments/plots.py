"""Figures of a run: ROC curves drawn like the paper's Fig. 8/10, and score histograms.

ROC figures plot ``P_fr`` against ``P_fa`` on log axes, one curve per attack level (or
per scheme setting, as in Fig. 8a): the empirical ROC solid, the Gaussian fit (eq 33,
corrected) dashed in the same colour.  One figure per mesh × attack × wrong-key kind,
with the paper's ratio ``D_w`` on the left and the calibrated z-score on the right.
Empirical points with ``P_fa = 0`` or ``P_fr = 0`` cannot be drawn on log axes; the
legend gives the empirical EER instead (``0 (n=…)`` for separated samples).

Example: after ``make smoke``, ``redraw("results/smoke")`` draws the figures of that run again
and returns their paths (``results/smoke/figures/roc-bunny-small-simplify-wrong-original.png``,
...).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from meshmark import roc

from .tables import WRONG_KINDS, format_eer, format_gauss

FLOOR = 1e-12  # lower limit of the log axes


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_") or "x"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _curve_label(part: pd.DataFrame, settings_vary: bool, levels_vary: bool) -> str:
    first = part.iloc[0]
    bits = []
    if settings_vary:
        bits.append(str(first["setting"]))
    if levels_vary or not settings_vary:
        bits.append(f"{first['attack']} {first['level']}")
    return ", ".join(bits)


def _save(fig, stem: Path, suffixes: tuple[str, ...] = (".png", ".pdf")) -> list[str]:
    paths = []
    for suffix in suffixes:
        path = stem.with_suffix(suffix)
        fig.savefig(path, dpi=110 if suffix == ".png" else None)
        paths.append(str(path))
    return paths


def _roc_panel(ax, groups, kind: str, column: str, title: str, labels: list[str]) -> bool:
    drawn = False
    p_fa_grid = np.logspace(np.log10(FLOOR), 0, 400)[:-1]
    colours = _pyplot().rcParams["axes.prop_cycle"].by_key()["color"]
    for index, (part, label) in enumerate(zip(groups, labels, strict=True)):
        h1 = part.loc[part["key_kind"] == "correct", column].to_numpy(dtype=float)
        h0 = part.loc[part["key_kind"] == kind, column].to_numpy(dtype=float)
        h1, h0 = h1[np.isfinite(h1)], h0[np.isfinite(h0)]
        if h1.size < 2 or h0.size < 2:
            continue
        colour = colours[index % len(colours)]
        _, p_fa, p_fr = roc.roc_curve(h1, h0)
        eer = roc.empirical_eer(h1, h0)
        gauss = roc.gaussian_eer(h1, h0)
        shown = (p_fa > 0) & (p_fr > 0)
        ax.step(p_fa[shown], p_fr[shown], where="post", color=colour, lw=1.4,
                label=f"{label}: EER emp {format_eer(eer, min(h1.size, h0.size))}, "
                f"Gauss {format_gauss(gauss)}")
        if eer > 0:
            ax.plot([eer], [eer], "o", color=colour, ms=4)
        ax.plot(p_fa_grid, np.clip(roc.gaussian_roc(h1, h0, p_fa_grid), FLOOR / 10, 1), "--",
                color=colour, lw=1.0)
        drawn = True
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    plain = FuncFormatter(lambda value, _: f"1e{round(np.log10(value)):d}" if value < 1 else "1")

    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        # one labelled tick every 2 decades: mathtext tick labels dominate drawing time
        axis.set_major_locator(LogLocator(base=100.0, numticks=8))
        axis.set_minor_locator(NullLocator())
        axis.set_major_formatter(plain)  # plain text: mathtext labels are slow to lay out
    ax.set_xlim(FLOOR, 1)
    ax.set_ylim(FLOOR, 1)
    ax.plot([FLOOR, 1], [FLOOR, 1], ":", color="0.6", lw=0.8)
    ax.set_xlabel("P_fa (false alarm)")
    ax.set_ylabel("P_fr (false rejection)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="major", alpha=0.3)
    if drawn:
        ax.legend(fontsize=6, loc="lower left")
    return drawn


def draw_roc(trials: pd.DataFrame, out_dir: Path) -> list[str]:
    """ROC figures (PNG and PDF), one per mesh × attack × wrong-key kind."""
    plt = _pyplot()
    paths: list[str] = []
    has_z = bool(np.isfinite(trials["zscore"].to_numpy(dtype=float)).any())
    for (mesh, attack), block in trials.groupby(["mesh", "attack"], sort=False):
        settings_vary = block["setting"].nunique() > 1
        levels_vary = block["level"].nunique() > 1
        grouped = [part for _, part in block.groupby(["setting_index", "level_index"], sort=True)]
        labels = [_curve_label(part, settings_vary, levels_vary) for part in grouped]
        for kind in WRONG_KINDS:
            if not (block["key_kind"] == kind).any():
                continue
            panels = [("raw_score", "paper ratio D_w (oriented)")]
            if has_z:
                panels.append(("zscore", "calibrated z-score"))
            fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.6), squeeze=False)
            for ax, (column, what) in zip(axes[0], panels, strict=True):
                _roc_panel(ax, grouped, kind, column, f"{mesh}, {attack}: {what}\nH0 = {kind}", labels)
            fig.suptitle("ROC: empirical (solid), Gaussian fit eq 33 (dashed)", fontsize=9)
            fig.subplots_adjust(left=0.08, right=0.98, bottom=0.11, top=0.84, wspace=0.25)
            paths += _save(fig, out_dir / f"roc-{_slug(mesh)}-{_slug(attack)}-{kind}")
            plt.close(fig)
    return paths


def draw_histograms(trials: pd.DataFrame, out_dir: Path) -> list[str]:
    """Histograms of the paper's ratio per key kind, one panel per setting × level."""
    plt = _pyplot()
    paths: list[str] = []
    colours = {"correct": "tab:green", "wrong-marked": "tab:orange", "wrong-original": "tab:blue"}
    for (mesh, attack), block in trials.groupby(["mesh", "attack"], sort=False):
        parts = [part for _, part in block.groupby(["setting_index", "level_index"], sort=True)]
        n = len(parts)
        cols = min(n, 3)
        rows = int(np.ceil(n / cols))
        fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.0 * rows), squeeze=False)
        for ax in axes.ravel()[n:]:
            ax.set_visible(False)
        for ax, part in zip(axes.ravel(), parts, strict=False):
            values = part["ratio"].to_numpy(dtype=float)
            values = values[np.isfinite(values)]
            if values.size == 0:
                continue
            bins = np.linspace(values.min(), values.max() + 1e-12, 41)
            for kind, colour in colours.items():
                x = part.loc[part["key_kind"] == kind, "ratio"].to_numpy(dtype=float)
                x = x[np.isfinite(x)]
                if x.size:
                    ax.hist(x, bins=bins, alpha=0.55, color=colour, histtype="stepfilled",
                            label=f"{kind} ({x.size})")
            first = part.iloc[0]
            ax.set_title(f"{first['setting']}\n{attack} {first['level']}", fontsize=8)
            ax.set_xlabel("D_w (paper ratio)", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.legend(fontsize=6)
        fig.suptitle(f"{mesh}: detection ratio per key kind", fontsize=9)
        fig.subplots_adjust(left=0.06, right=0.98, bottom=0.08, top=0.88, hspace=0.6, wspace=0.25)
        paths += _save(fig, out_dir / f"hist-{_slug(mesh)}-{_slug(attack)}", (".png",))
        plt.close(fig)
    return paths


def draw_eer_by_level(table: pd.DataFrame, out_dir: Path) -> list[str]:
    """EER against attack level, one curve per scheme setting, one panel per attack.

    ``table`` is :func:`experiments.tables.summarise`'s output.  The curve is the median
    over meshes of the Gaussian EER of ``D_w`` against wrong keys on the attacked original
    (solid) and on the mesh marked with another key (dashed); values below the axis floor
    are drawn on it.  Written only when the run has more than one setting.
    """
    from .tables import compare_settings

    if table["setting"].nunique() < 2:
        return []
    plt = _pyplot()
    eer, _ = compare_settings(table)
    settings = list(dict.fromkeys(table["setting"]))
    attacks = list(dict.fromkeys(eer["attack"]))
    cols = min(len(attacks), 3)
    rows = int(np.ceil(len(attacks) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.ravel()[len(attacks):]:
        ax.set_visible(False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, attack in zip(axes.ravel(), attacks, strict=False):
        part = eer[eer["attack"] == attack]
        x = np.arange(len(part))
        for i, setting in enumerate(settings):
            colour = colours[i % len(colours)]
            for short, style in (("wo", "-"), ("wm", "--")):
                y = np.clip(part[f"{setting} {short}"].to_numpy(dtype=float), FLOOR, 1.0)
                ax.plot(x, y, style, marker="o", markersize=3, color=colour,
                        label=setting if short == "wo" else None)
        ax.set_yscale("log")
        ax.set_ylim(FLOOR / 2, 1.0)
        ax.set_xticks(x, [str(level) for level in part["level"]], fontsize=7)
        ax.set_title(attack, fontsize=9)
        ax.set_ylabel("Gaussian EER (D_w)", fontsize=8)
        ax.grid(True, which="major", alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.suptitle("EER against attack level (median over meshes; solid: wrong-original, "
                 "dashed: wrong-marked)", fontsize=9)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.06, top=0.92, hspace=0.45, wspace=0.3)
    paths = _save(fig, out_dir / "eer-by-level")
    plt.close(fig)
    return paths


def draw_all(trials: pd.DataFrame, figures_dir: str | Path, table: pd.DataFrame | None = None) -> list[str]:
    """All figures of a trial table into ``figures_dir``; returns the written paths.

    ``table`` is the run's :func:`~experiments.tables.summarise` output, computed here if
    not given (only runs with several settings need it).
    """
    from .tables import summarise

    figures_dir = Path(figures_dir)
    figures_dir.mkdir(parents=True, exist_ok=True)
    paths = draw_roc(trials, figures_dir) + draw_histograms(trials, figures_dir)
    if trials["setting"].nunique() > 1:
        paths += draw_eer_by_level(summarise(trials) if table is None else table, figures_dir)
    return paths


def redraw(results_dir: str | Path) -> list[str]:
    """Redraw the figures of a finished run from its ``trials.parquet``.

    Raises
    ------
    ConfigError
        If ``results_dir`` holds no ``trials.parquet``.
    """
    from meshmark.errors import ConfigError

    results_dir = Path(results_dir)
    path = results_dir / "trials.parquet"
    if not path.is_file():
        raise ConfigError(f"{results_dir}: no trials.parquet here; run the experiment first")
    trials = pd.read_parquet(path)
    return draw_all(trials, results_dir / "figures")
