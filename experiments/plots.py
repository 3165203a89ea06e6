"""Figures of a run, ready for a paper: ROC curves drawn like the paper's Fig. 8/10, score
histograms and the EER against the attack level.

Every figure is written as PDF (TrueType, "Type 42", fonts: no Type 3 font, which IEEE and most
publishers refuse) and PNG at 300 dpi by default, or in the formats asked for (``pdf``, ``png``,
``svg``), with constrained layout and maths labels ($P_{fa}$, $P_{fr}$, $D_w$).

ROC figures plot ``P_fr`` against ``P_fa`` on log axes, one curve per attack level (or per scheme
setting, as in Fig. 8a): the empirical ROC solid, the Gaussian fit (eq 33, corrected) dashed in
the same colour.  One figure per mesh × attack × wrong-key kind × score: the paper's ratio ``D_w``
(``…-ratio``) and the calibrated z-score (``…-z``) in separate files; ``composite=True`` also
draws both side by side (``roc-<mesh>-<attack>-<kind>``).  Empirical points with ``P_fa = 0`` or
``P_fr = 0`` cannot be drawn on log axes: a level whose samples are fully separated (no empirical
error at all) is drawn as an open marker at ``(1/n0, 1/n1)`` with an arrow towards the origin,
the bound its sample sizes allow, and the legend says so.

Example: after ``make smoke``, ``redraw("results/smoke")`` draws the figures of that run again and
returns their paths (``results/smoke/figures/roc-bunny-small-simplify-wrong-original-ratio.pdf``,
...).
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from meshmark import roc
from meshmark.errors import ConfigError

from .tables import WRONG_KINDS, format_eer, format_gauss, ratio_name

FLOOR = 1e-12  # lower limit of the log axes
FORMATS = ("pdf", "png")  # written by default
KNOWN_FORMATS = ("pdf", "png", "svg")
PNG_DPI = 300
PANEL_SIZE = (3.5, 3.0)  # inches: one IEEE column
#: a one-panel ROC keeps its legend inside up to this many curves with labels this long; beyond,
#: the legend goes below the panel in a figure sized to it (inches per entry and per character
#: at the legend's 7 pt, and the characters the EERs add to a label)
LEGEND_INSIDE_CURVES, LEGEND_INSIDE_CHARS = 6, 20
LEGEND_ENTRY_INCHES, LEGEND_CHAR_INCHES, LEGEND_EER_CHARS = 0.14, 0.052, 34
LEGEND_STYLE = {"title": "EER empirical / Gaussian", "title_fontsize": 7, "frameon": True}
SCORES = {"ratio": ("raw_score", "$D_w$ (oriented)"), "z": ("zscore", "calibrated $z$-score")}
STYLE = {
    "pdf.fonttype": 42,  # TrueType in PDF and PS: Type 3 fonts are refused by IEEE
    "ps.fonttype": 42,
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "figure.constrained_layout.use": True,
    "savefig.dpi": PNG_DPI,
}


def parse_formats(text: str | Sequence[str]) -> tuple[str, ...]:
    """File formats from ``"pdf,png"`` (or a sequence), each one of :data:`KNOWN_FORMATS`.

    Examples
    --------
    >>> parse_formats("pdf, svg")
    ('pdf', 'svg')
    """
    items = text.split(",") if isinstance(text, str) else list(text)
    formats = tuple(dict.fromkeys(item.strip().lower().lstrip(".") for item in items if item.strip()))
    unknown = [f for f in formats if f not in KNOWN_FORMATS]
    if unknown or not formats:
        raise ConfigError(f"figure formats {text!r}: choose among {', '.join(KNOWN_FORMATS)} (e.g. pdf,png)")
    return formats


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_") or "x"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


@contextlib.contextmanager
def _style() -> Iterator[None]:
    import matplotlib

    with matplotlib.rc_context(STYLE):
        yield


def _styled(function: Callable) -> Callable:
    """Draw and save in :data:`STYLE` (the PDF font type is read when the file is written)."""
    @functools.wraps(function)
    def styled(*args: Any, **kwargs: Any) -> Any:
        with _style():
            return function(*args, **kwargs)

    return styled


def _curve_label(part: pd.DataFrame, settings_vary: bool, levels_vary: bool) -> str:
    first = part.iloc[0]
    bits = []
    if settings_vary:
        bits.append(str(first["setting"]))
    if levels_vary or not settings_vary:
        bits.append(f"{first['attack']} {first['level']}")
    return ", ".join(bits)


def _save(fig, stem: Path, formats: Sequence[str]) -> list[str]:
    paths = []
    for fmt in formats:
        path = stem.with_name(f"{stem.name}.{fmt}")
        fig.savefig(path, dpi=PNG_DPI if fmt == "png" else None)
        paths.append(str(path))
    return paths


def _power_of_ten(value: float, _position: int) -> str:
    return "$1$" if value >= 1 else f"$10^{{{round(np.log10(value)):d}}}$"


def _roc_panel(ax, groups, kind: str, column: str, title: str, labels: list[str],
               legend: bool = True) -> list:
    """One ROC panel; returns its legend's handles (none if no curve was drawn), which it puts in
    the panel unless ``legend`` is False."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    drawn = separated_any = False
    p_fa_grid = np.logspace(np.log10(FLOOR), 0, 400)[:-1]
    colours = _colours(len(groups))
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
        text = f"{label}: {format_eer(eer, min(h1.size, h0.size))} / {format_gauss(gauss)}"
        shown = (p_fa > 0) & (p_fr > 0)
        separated = bool(h1.min() > h0.max())
        if separated:  # no empirical error: the bound the sample sizes allow, pointing to the origin
            x, y = 1.0 / h0.size, 1.0 / h1.size
            ax.plot([x], [y], "o", mfc="none", mec=colour, ms=5, label=text + " (separated)")
            ax.annotate("", xy=(x / 300, y / 300), xytext=(x, y),
                        arrowprops={"arrowstyle": "->", "color": colour, "lw": 0.8})
            separated_any = True
        else:
            ax.step(p_fa[shown], p_fr[shown], where="post", color=colour, lw=1.2, label=text)
            if eer > 0:
                ax.plot([eer], [eer], "o", color=colour, ms=3)
        ax.plot(p_fa_grid, np.clip(roc.gaussian_roc(h1, h0, p_fa_grid), FLOOR / 10, 1), "--",
                color=colour, lw=0.9)
        drawn = True
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(LogLocator(base=100.0, numticks=8))  # a label every 2 decades
        axis.set_minor_locator(NullLocator())
        axis.set_major_formatter(FuncFormatter(_power_of_ten))
    ax.set_xlim(FLOOR, 1)
    ax.set_ylim(FLOOR, 1)
    ax.plot([FLOOR, 1], [FLOOR, 1], ":", color="0.6", lw=0.8)
    ax.set_xlabel("$P_{fa}$ (false alarm)")
    ax.set_ylabel("$P_{fr}$ (false rejection)")
    ax.set_title(title)
    ax.grid(True, which="major", alpha=0.3)
    if not drawn:
        return []
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="0.3", lw=0.9, ls="--", label="Gaussian fit (eq 33)"))
    if separated_any:
        handles.append(Line2D([], [], color="0.3", marker="o", mfc="none", ls="",
                              label="separated: $P_{fa} < 1/n_0$, $P_{fr} < 1/n_1$"))
    if legend:
        ax.legend(handles=handles, **LEGEND_STYLE, loc="lower left", framealpha=0.85)
    return handles


def _colours(n: int) -> list:
    """``n`` colours that tell ``n`` curves apart: the style's cycle while it suffices, else
    ``tab20``, else evenly spaced ones of ``turbo``."""
    plt = _pyplot()
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    if n <= len(cycle):
        return cycle
    if n <= 20:
        return [plt.get_cmap("tab20")(i) for i in range(20)]
    return [plt.get_cmap("turbo")(x) for x in np.linspace(0.05, 0.95, n)]


def _legend_below(labels: list[str]) -> tuple[bool, tuple[float, float]]:
    """Whether a one-panel ROC's legend goes below the panel, and the figure's size: below when
    its curves are many or their labels long, where inside it would cover the panel or push
    the panel out of the figure."""
    size = (PANEL_SIZE[0], PANEL_SIZE[1] + 0.4)
    longest = max((len(label) for label in labels), default=0)
    if len(labels) <= LEGEND_INSIDE_CURVES and longest <= LEGEND_INSIDE_CHARS:
        return False, size
    entries = len(labels) + 3  # the curves, the fit, the separated bound and the title
    width = max(size[0], LEGEND_CHAR_INCHES * (longest + LEGEND_EER_CHARS) + 0.6)
    return True, (width, size[1] + LEGEND_ENTRY_INCHES * entries)


def _score_what(name: str, block: pd.DataFrame) -> tuple[str, str]:
    column, what = SCORES[name]
    if name != "ratio":
        return column, what
    return column, what.replace("$D_w$", ratio_name(block, tex=True))


@_styled
def draw_roc(trials: pd.DataFrame, out_dir: Path, formats: Sequence[str] = FORMATS,
             composite: bool = False, has_z: bool | None = None) -> list[str]:
    """ROC figures, one per mesh × attack × wrong-key kind × score (and the composites if asked).

    ``has_z``: whether z-score panels are drawn (default: where the trials hold z-scores)."""
    plt = _pyplot()
    paths: list[str] = []
    if has_z is None:
        has_z = bool(np.isfinite(trials["zscore"].to_numpy(dtype=float)).any())
    scores = [name for name in SCORES if name == "ratio" or has_z]
    for (mesh, attack), block in trials.groupby(["mesh", "attack"], sort=False):
        settings_vary = block["setting"].nunique() > 1
        levels_vary = block["level"].nunique() > 1
        grouped = [part for _, part in block.groupby(["setting_index", "level_index"], sort=True)]
        labels = [_curve_label(part, settings_vary, levels_vary) for part in grouped]
        for kind in WRONG_KINDS:
            if not (block["key_kind"] == kind).any():
                continue
            stem = f"roc-{_slug(mesh)}-{_slug(attack)}-{kind}"
            title = f"{mesh}, {attack}: {{}}\n$H_0$ = {kind}"
            below, size = _legend_below(labels)
            for name in scores:
                column, what = _score_what(name, block)
                fig, ax = plt.subplots(figsize=size)
                handles = _roc_panel(ax, grouped, kind, column, title.format(what), labels, legend=not below)
                if below and handles:
                    fig.legend(handles=handles, **LEGEND_STYLE, loc="outside lower center")
                paths += _save(fig, out_dir / f"{stem}-{name}", formats)
                plt.close(fig)
            if composite and len(scores) > 1:  # the legend below both panels where one's goes below
                width = max(2 * PANEL_SIZE[0], size[0]) if below else 2 * PANEL_SIZE[0]
                height = size[1] if below else PANEL_SIZE[1] + 0.4
                fig, axes = plt.subplots(1, len(scores), figsize=(width, height))
                for index, (ax, name) in enumerate(zip(axes, scores, strict=True)):
                    column, what = _score_what(name, block)
                    handles = _roc_panel(ax, grouped, kind, column, title.format(what), labels,
                                         legend=not below)
                    if below and handles and index == 0:  # its EERs are the left panel's
                        style = {**LEGEND_STYLE, "title": f"{LEGEND_STYLE['title']} (left panel)"}
                        fig.legend(handles=handles, **style, loc="outside lower center")
                paths += _save(fig, out_dir / stem, formats)
                plt.close(fig)
    return paths


@_styled
def draw_histograms(trials: pd.DataFrame, out_dir: Path, formats: Sequence[str] = FORMATS) -> list[str]:
    """Histograms of the paper's ratio per key kind, one panel per setting × level."""
    from matplotlib.ticker import MaxNLocator

    plt = _pyplot()
    paths: list[str] = []
    colours = {"correct": "tab:green", "wrong-marked": "tab:orange", "wrong-original": "tab:blue"}
    for (mesh, attack), block in trials.groupby(["mesh", "attack"], sort=False):
        settings_vary = block["setting"].nunique() > 1
        parts = [part for _, part in block.groupby(["setting_index", "level_index"], sort=True)]
        n = len(parts)
        cols = min(n, 3)
        rows = int(np.ceil(n / cols))
        fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols + 0.4, 2.3 * rows + 0.4), squeeze=False)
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
            ax.set_title(f"{first['setting']}\n{attack} {first['level']}" if settings_vary
                         else f"{attack} {first['level']}")
            ax.set_xlabel(ratio_name(part, tex=True))
            ax.set_ylabel("trials")
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
            ax.legend()
        # constrained layout keeps the title above the panels' own titles
        setting = "" if settings_vary else f", {block['setting'].iloc[0]}"
        fig.suptitle(f"{mesh}{setting}: detection ratio per key kind")
        paths += _save(fig, out_dir / f"hist-{_slug(mesh)}-{_slug(attack)}", formats)
        plt.close(fig)
    return paths


@_styled
def draw_eer_by_level(table: pd.DataFrame, out_dir: Path, formats: Sequence[str] = FORMATS) -> list[str]:
    """EER against attack level, one curve per scheme setting, one panel per attack.

    ``table`` is :func:`experiments.tables.summarise`'s output.  The curve is the median over
    meshes of the Gaussian EER of ``D_w`` against wrong keys on the attacked original (solid) and
    on the mesh marked with another key (dashed).  A value below the axis floor (``1e-12``) is
    not drawn as if measured there: it is an open downward triangle on the floor, a bound, and
    the legend says so.  Written only when the run has more than one setting.
    """
    if table["setting"].nunique() < 2:
        return []
    fig = eer_by_level_figure(table)
    paths = _save(fig, out_dir / "eer-by-level", formats)
    _pyplot().close(fig)
    return paths


@_styled
def eer_by_level_figure(table: pd.DataFrame):
    """The figure of :func:`draw_eer_by_level` (a matplotlib Figure), not saved."""
    from matplotlib.lines import Line2D

    from .tables import compare_settings

    score = ratio_name(table, tex=True)
    plt = _pyplot()
    eer, _ = compare_settings(table)
    settings = list(dict.fromkeys(table["setting"]))
    attacks = list(dict.fromkeys(eer["attack"]))
    cols = min(len(attacks), 3)
    rows = int(np.ceil(len(attacks) / cols))
    # at least 5.5 inches wide: the legend and the title do not fit a single 3-inch panel
    fig, axes = plt.subplots(rows, cols, figsize=(max(2.9 * cols + 0.3, 5.5), 2.5 * rows + 0.9),
                             squeeze=False)
    for ax in axes.ravel()[len(attacks):]:
        ax.set_visible(False)
    colours = _colours(len(settings))
    floored_any = False
    for ax, attack in zip(axes.ravel(), attacks, strict=False):
        part = eer[eer["attack"] == attack]
        x = np.arange(len(part))
        for i, setting in enumerate(settings):
            colour = colours[i % len(colours)]
            for short, style in (("wo", "-"), ("wm", "--")):
                values = part[f"{setting} {short}"].to_numpy(dtype=float)
                below = np.isfinite(values) & (values < FLOOR)
                y = np.clip(values, FLOOR, 1.0)
                ax.plot(x, y, style, color=colour, lw=1.0)
                ax.plot(x[~below], y[~below], "o", ms=3, color=colour)
                if below.any():
                    ax.plot(x[below], y[below], "v", ms=5, mfc="none", mec=colour)
                    floored_any = True
        ax.set_yscale("log")
        ax.set_ylim(FLOOR / 5, 1.0)
        ax.set_xticks(x, [str(level) for level in part["level"]])
        ax.set_title(attack)
        ax.set_xlabel("attack level")
        ax.set_ylabel(f"Gaussian EER ({score})")
        ax.grid(True, which="major", alpha=0.3)
    handles = [Line2D([], [], color=colours[i % len(colours)], lw=1.0, label=setting)
               for i, setting in enumerate(settings)]
    handles += [Line2D([], [], color="0.3", lw=1.0, ls="-", label="$H_0$ wrong-original"),
                Line2D([], [], color="0.3", lw=1.0, ls="--", label="$H_0$ wrong-marked")]
    if floored_any:
        handles.append(Line2D([], [], color="0.3", marker="v", mfc="none", ls="",
                              label=f"below {FLOOR:.0e}: drawn at the floor, a bound"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(4 if cols > 1 else 2, len(handles)))
    fig.suptitle("EER against attack level (median over meshes)")
    return fig


def _draw_block(job: tuple) -> list[str]:
    """A worker's share of :func:`draw_all`: the ROC figures and histograms of one mesh × attack."""
    block, figures_dir, formats, composite, has_z = job
    with _style():
        return draw_roc(block, figures_dir, formats, composite, has_z) + draw_histograms(block, figures_dir,
                                                                                         formats)


def draw_all(trials: pd.DataFrame, figures_dir: str | Path, table: pd.DataFrame | None = None,
             *, formats: Sequence[str] = FORMATS, composite: bool = False, workers: int = 1) -> list[str]:
    """All figures of a trial table into ``figures_dir``; returns the written paths.

    ``table`` is the run's :func:`~experiments.tables.summarise` output, computed here if
    not given (only runs with several settings need it).  ``workers`` > 1 draws the meshes' and
    attacks' figures in that many processes (the same files; matplotlib draws one figure at a time).
    """
    from .tables import summarise

    formats = parse_formats(formats)
    figures_dir = Path(figures_dir)
    if figures_dir.exists() and not figures_dir.is_dir():
        raise ConfigError(f"{figures_dir}: is a file, where the figures' directory goes; move it away")
    figures_dir.mkdir(parents=True, exist_ok=True)
    has_z = bool(np.isfinite(trials["zscore"].to_numpy(dtype=float)).any())
    jobs = [(block, figures_dir, formats, composite, has_z)
            for _, block in trials.groupby(["mesh", "attack"], sort=False)]
    if workers > 1 and len(jobs) > 1:
        from .executors import run_tasks  # its workers: one thread each, Ctrl-C stops them cleanly

        by_index = {task[0]: paths for task, paths in
                    run_tasks(_draw_numbered, list(enumerate(jobs)), kind="local", workers=workers)}
        drawn = [by_index[i] for i in range(len(jobs))]
    else:
        drawn = [_draw_block(job) for job in jobs]
    paths = [path for block in drawn for path in block]
    if trials["setting"].nunique() > 1:
        with _style():
            paths += draw_eer_by_level(summarise(trials) if table is None else table, figures_dir, formats)
    return paths


def _draw_numbered(task: tuple[int, tuple]) -> list[str]:
    return _draw_block(task[1])


def redraw(results_dir: str | Path, *, formats: Sequence[str] = FORMATS,
           composite: bool = False) -> list[str]:
    """Redraw the figures of a finished run from its ``trials.parquet``.

    Raises
    ------
    ConfigError
        If ``results_dir`` holds no ``trials.parquet``, or a format is unknown.
    """
    formats = parse_formats(formats)
    results_dir = Path(results_dir)
    path = results_dir / "trials.parquet"
    if not path.is_file():
        raise ConfigError(f"{results_dir}: no trials.parquet here; run the experiment first")
    try:
        trials = pd.read_parquet(path)
    except Exception as exc:  # noqa: BLE001 - pyarrow's errors have no common base
        raise ConfigError(f"{path}: cannot read it ({type(exc).__name__}: {exc}); rerun the experiment "
                          "to write it again") from None
    missing = sorted({"mesh", "attack", "level", "key_kind", "ratio", "zscore"} - set(trials.columns))
    if missing:
        raise ConfigError(f"{path}: not a meshmark trials table (no column {', '.join(missing)}); rerun "
                          "the experiment to write it again")
    return draw_all(trials, results_dir / "figures", formats=formats, composite=composite,
                    workers=min(2, os.cpu_count() or 1))
