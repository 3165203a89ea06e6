"""Run a key-sweep experiment: plan tasks, run them anywhere, resume, summarise.

A run is split into tasks:

* a *correct* task: one mesh × scheme setting × block of correct keys, over every
  attack and level (each key is embedded once; the wrong-marked keys paired with these
  keys are scored on the same attacked meshes);
* an *original* task: one mesh × scheme setting × attack level × block of wrong keys on
  the attacked original (all wrong keys in one task for a deterministic attack).

A setting's ``readings`` (detection-only parameters, see :mod:`experiments.config`) are not
tasks of their own: the tasks of the setting they read score every attacked mesh with each
of them too, so a reading's rows are those of a run that listed it as its own setting,
without embedding or attacking again (``embed_ratio``, the embed report's own reading, is
the embedding setting's).

Each finished task's rows are written to their own shard file under
``results/<name>/shards/`` (temp file + ``os.replace``, so a shard is either complete or
absent).  Shard names carry a hash of everything that determines their rows, so a
restarted run skips exactly the finished tasks of the *same* experiment and the final
trial table is identical to that of an uninterrupted run.  Every trial is computed from
its own seeds, so the rows do not depend on the executor or the number of workers.

Outputs in ``results/<name>/``: ``trials.parquet`` and ``trials.csv`` (one row per
trial), ``table.csv``, ``table.md`` and ``table.tex`` (EER and P_fr per mesh × setting × attack ×
level), ``figures/`` (ROC curves and histograms, PDF and PNG) and ``run.json`` (config,
versions, seeds, timings, machine).

Example
-------
>>> import tempfile
>>> summary = run("configs/smoke.yaml", executor="serial", out_dir=tempfile.mkdtemp(), progress=False,
...               verbose=False, figures=False)
>>> summary["n_rows"], summary["rows_by_kind"]["correct"]
(120, 40)
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import numbers
import os
import platform
import socket
import sys
import threading
import time
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

from meshmark.errors import ConfigError

from .config import ResolvedConfig, import_plugins, level_text, load_config, resolve_config, setting_label
from .executors import EXECUTOR_KINDS, local_pool, run_tasks, stop_workers
from .store import (
    RunLock,
    _now,
    compare_trials,
    import_shard_writer,
    read_shard,
    shard_path,
    sorted_trials,
    write_atomic,
    write_text_atomic,
)
from .trials import run_task, warm_up

if TYPE_CHECKING:
    import pandas as pd

#: bump when a change in this harness changes the rows of a task (invalidates old shards)
HARNESS_VERSION = 3  # 2: rows carry ``bit_error_rate``; 3: ``detected`` and ``p_fa``
#: correct-key tasks per worker when ``keys.per_task`` is not given: a SIGKILL loses the tasks in
#: flight, about one per worker, so the loss stays near 1/TASKS_PER_WORKER of the run, and the
#: first shard lands about as early
TASKS_PER_WORKER = 24
#: at most this many attacked meshes per task: a large run gets more tasks, not longer ones
WORK_PER_TASK = 120
PLAN_NAME = "plan.json"


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a run: ``saved`` of ``total`` tasks are in ``shards`` (each finished task's
    shard is written as soon as it finishes), and running the same config again resumes."""

    def __init__(self, saved: int, total: int, shards: Path) -> None:
        super().__init__(f"{saved} of {total} tasks are saved in {shards}")
        self.saved, self.total, self.shards = saved, total, shards


# ---- planning --------------------------------------------------------------------------------
def _blocks(n: int, size: int) -> list[list[int]]:
    return [list(range(start, min(start + size, n))) for start in range(0, n, size)]


def _file_digest(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()[:16]


def granularity(resolved: ResolvedConfig, workers: int = 1) -> dict[str, int]:
    """Keys per task: ``correct`` for the correct-key tasks, ``stochastic`` for the tasks of wrong
    keys under a randomised attack (each key attacks its own copy of the original).

    ``keys.per_task`` fixes both.  Otherwise the run is cut into about ``TASKS_PER_WORKER`` correct
    tasks per worker (and as many per randomised attack level), with at most ``WORK_PER_TASK``
    attacked meshes per task: results land early and progressively, and a SIGKILL loses little.

    Examples
    --------
    >>> from experiments.config import resolve_config
    >>> granularity(resolve_config("configs/table2.yaml"), workers=2)
    {'correct': 20, 'stochastic': 41}
    """
    config = resolved.config
    keys = config.keys
    if keys.per_task:
        return {"correct": keys.per_task, "stochastic": keys.per_task}
    n_levels = sum(len(a.levels) for a in resolved.attacks)
    n_random_levels = sum(len(a.levels) for a in resolved.attacks if not a.deterministic)
    groups = len(resolved.mesh_labels) * len(set(resolved.embedded_by))
    target = TASKS_PER_WORKER * max(1, int(workers))
    per_group = max(1, math.ceil(target / groups))
    correct = min(keys.correct // per_group, WORK_PER_TASK // max(1, n_levels))  # at least per_group tasks
    per_level = max(1, math.ceil(target / (groups * max(1, n_random_levels))))
    stochastic = min(keys.wrong // per_level, WORK_PER_TASK)
    return {"correct": max(1, correct), "stochastic": max(1, stochastic)}


def plan_tasks(resolved: ResolvedConfig, sizes: dict[str, int] | None = None) -> list[dict]:
    """All tasks of a run, heavy (correct-key) tasks first.  Each has a unique ``id``.

    ``sizes``: keys per task, as :func:`granularity` gives them (default: for one worker).
    """
    import meshmark

    config = resolved.config
    keys = config.keys
    sizes = sizes or granularity(resolved)
    attacks = [
        {
            "name": a.name,
            "index": index,
            "levels": a.levels,
            "level_labels": [level_text(level) for level in a.levels],
            "params": a.params,
            "deterministic": a.deterministic,
        }
        for index, a in enumerate(resolved.attacks)
    ]
    common = {
        "seed": keys.seed,
        "n_correct": keys.correct,
        "n_wrong": keys.wrong,
        "n_reference": config.detector.n_reference,
        "p_fa": config.detector.p_fa,
        "plugins": list(config.plugins),
    }
    correct_block, stochastic_block = sizes["correct"], sizes["stochastic"]
    correct_tasks, original_tasks = [], []
    meshes = zip(resolved.mesh_labels, resolved.mesh_paths, resolved.mesh_shipped, strict=True)
    for m, (label, path, shipped) in enumerate(meshes):
        # a shipped mesh is found by name on the worker (a remote worker has its own install)
        mesh = {"mesh_label": label, "mesh_path": path, "mesh_index": m, "mesh_shipped": shipped}
        fingerprint = {"mesh_sha256": _file_digest(path), "meshmark": meshmark.__version__,
                       "harness": HARNESS_VERSION}
        embedded_by = resolved.embedded_by
        for s, scheme in enumerate(resolved.schemes):
            if embedded_by[s] != s:  # a reading: scored inside the tasks of the setting it reads
                continue
            setting = {"scheme": scheme, "setting": resolved.labels[s], "setting_index": s}
            readings = [
                {"scheme": other, "setting": resolved.labels[r], "setting_index": r,
                 "scheme_params": resolved.scheme_params[r]}
                for r, other in enumerate(resolved.schemes) if r != s and embedded_by[r] == s
            ]
            if readings:  # only then: the tasks (and ids) of a config without readings are unchanged
                setting["readings"] = readings
            # the parameters as built, defaults included: a changed default is a new experiment
            built = {**fingerprint, "scheme_params": _as_built(resolved.scheme_params[s])}
            for block in _blocks(keys.correct, correct_block):
                correct_tasks.append({"kind": "correct", **mesh, **setting, **common,
                                      "attacks": attacks, "keys": block, "_fp": built})
            for attack in attacks:
                size = keys.wrong if attack["deterministic"] else stochastic_block
                for level_index, level in enumerate(attack["levels"]):
                    for block in _blocks(keys.wrong, size):
                        original_tasks.append({
                            "kind": "original", **mesh, **setting, **common,
                            "attack": attack, "level": level,
                            "level_label": attack["level_labels"][level_index],
                            "level_index": level_index, "keys": block, "_fp": built,
                        })
    tasks = correct_tasks + original_tasks
    for task in tasks:
        digest = hashlib.sha256(json.dumps(task, sort_keys=True, default=str).encode()).hexdigest()
        keys_text = f"k{task['keys'][0]}-{task['keys'][-1]}"
        if task["kind"] == "correct":
            where = f"correct-m{task['mesh_index']}-s{task['setting_index']}-{keys_text}"
        else:
            where = (f"original-m{task['mesh_index']}-s{task['setting_index']}"
                     f"-a{task['attack']['index']}-l{task['level_index']}-{keys_text}")
        task["id"] = f"{where}-{digest[:12]}"
    return tasks


def _as_built(params: dict[str, Any]) -> dict[str, Any]:
    """A setting's scheme parameters (their defaults included) with its operator's defaults filled
    into ``operator_params``: a changed default of either is a new experiment."""
    operator = params.get("operator")
    if not isinstance(operator, str):
        return params
    from meshmark.operators import operator_parameters

    defaults = {name: spec.default for name, spec in operator_parameters(operator).items()}
    return {**params, "operator_params": {**defaults, **(params.get("operator_params") or {})}}


def _resumable_plan(resolved: ResolvedConfig, shards_dir: Path, workers: int) -> list[dict]:
    """The run's tasks, cut for ``workers``, unless the shards already there were cut otherwise
    (a resumed run with another worker count): then as they were, so that no finished task is
    run again.  The sizes are kept in ``shards/plan.json``."""
    sizes = granularity(resolved, workers)
    tasks = plan_tasks(resolved, sizes)
    plan_file = shards_dir / PLAN_NAME
    try:
        saved = json.loads(plan_file.read_text())["sizes"]
        saved = {"correct": int(saved["correct"]), "stochastic": int(saved["stochastic"])}
    except (OSError, ValueError, KeyError, TypeError):
        saved = None
    if saved and saved != sizes and not resolved.config.keys.per_task:
        before = plan_tasks(resolved, saved)
        done = sum(shard_path(shards_dir, t["id"]).is_file() for t in before)
        if done > sum(shard_path(shards_dir, t["id"]).is_file() for t in tasks):
            sizes, tasks = saved, before
    write_text_atomic(json.dumps({"sizes": sizes}), plan_file)
    return tasks


# ---- shards ----------------------------------------------------------------------------------
def _default_out_dir(name: str) -> Path:
    """``results/<name>``, refused if a symlink (or anything) would take it outside ``results/``.

    The config's name is already restricted to ``[A-Za-z0-9][A-Za-z0-9._-]*``; an explicit
    ``out_dir`` is the user's own choice and is not confined.
    """
    root = Path("results")
    out = root / name
    if out.is_symlink() or (root.exists() and not out.resolve().is_relative_to(root.resolve())):
        raise ConfigError(
            f"{out}: a symlink or path leading outside results/ was refused; remove it or pass "
            "an explicit output directory (--out)"
        )
    return out


# ---- run metadata ----------------------------------------------------------------------------
def _versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for package in ("meshmark", "numpy", "scipy", "pandas", "pyarrow", "fast-simplification",
                    "pymeshlab", "trimesh", "pygltflib", "matplotlib", "pydantic", "dask", "distributed"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


def _machine() -> dict[str, Any]:
    return {
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def _timing_line(timing: dict[str, float], workers: int, kind: str) -> str:
    return (
        f"time: embed {timing['embed']:.1f} s, attack {timing['attack']:.1f} s, "
        f"detect {timing['detect']:.1f} s, other {timing['other']:.1f} s "
        f"(worker-seconds summed over this run's trials; other = compute wall × workers − "
        f"measured); compute wall {timing['compute_wall']:.1f} s on {workers} {kind} worker(s), "
        f"reports {timing['report_wall']:.1f} s, total wall {timing['wall']:.1f} s"
    )


# ---- the run ---------------------------------------------------------------------------------
def run(
    config_path: str | Path,
    *,
    keys: int | None = None,
    workers: int | None = None,
    executor: str | None = None,
    address: str | None = None,
    out_dir: str | Path | None = None,
    progress: bool = True,
    verbose: bool = True,
    figures: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the experiment described by a YAML config.

    Parameters
    ----------
    config_path : str or Path
        The YAML config (see :mod:`experiments.config`).
    keys : int, optional
        Override both key counts (correct and wrong).
    workers : int, optional
        Override ``executor.workers``.
    executor : {"serial", "local", "dask"}, optional
        Override ``executor.kind`` (``address`` alone implies ``dask``).
    address : str, optional
        Scheduler address of a running dask cluster.
    out_dir : str or Path, optional
        Results directory (default ``results/<name>/``).
    progress : bool
        Show a tqdm progress bar over tasks.
    verbose : bool
        Print the EER table and the time breakdown at the end.
    figures : bool
        Draw the figures (``experiments.plots.redraw`` can draw them later).

    Returns
    -------
    dict
        ``name``, ``out_dir``, task counts (``n_tasks``, ``n_tasks_run``,
        ``n_tasks_skipped``), ``n_rows``, ``timing`` (embed/attack/detect/other, wall),
        ``files`` and ``table`` (the EER table as a list of records).

    Raises
    ------
    ConfigError
        The config is invalid (checked before any work), or another live run holds the
        results directory.
    """
    for name, value in (("config_path", config_path), ("out_dir", out_dir)):
        if value is not None and not isinstance(value, (str, os.PathLike)):
            raise ConfigError(f"run: {name} must be a path (str or Path), got {type(value).__name__}")
    if config_path is None:
        raise ConfigError("run: give the config file (e.g. configs/smoke.yaml)")
    started = time.perf_counter()
    started_at = _now()
    with contextlib.ExitStack() as workers_stack:
        # the local workers start first: their start overlaps the checks of the config and meshes
        pool = _early_pool(workers_stack, config_path, keys, executor, address, workers)
        resolved = resolve_config(config_path, keys=keys)
        config = resolved.config
        kind, n_workers = _executor(config, executor, address, workers)
        if kind not in EXECUTOR_KINDS:
            raise ConfigError(f"unknown executor {kind!r}; choose one of {', '.join(EXECUTOR_KINDS)}")
        if isinstance(n_workers, bool) or not isinstance(n_workers, numbers.Integral) or n_workers < 1:
            raise ConfigError(f"workers must be an integer of at least 1, got {n_workers!r}")
        n_workers = int(n_workers)
        if address and kind != "dask":
            raise ConfigError(f"--address applies to the dask executor, not {kind}; leave out one of them")
        if kind == "serial" and workers is not None and workers != 1:
            raise ConfigError(f"--workers {workers} with the serial executor, which runs in this process; "
                              "use --executor local for worker processes")
        address = address or config.executor.address
        out = Path(out_dir) if out_dir is not None else _default_out_dir(config.name)
        _check_results_directory(out)
        with RunLock(out):
            return _run_locked(config_path, resolved, kind, n_workers, address, out, pool, workers_stack,
                               started=started, started_at=started_at, keys=keys, workers=workers,
                               executor=executor, out_dir=out_dir, progress=progress, verbose=verbose,
                               figures=figures)


def _check_results_directory(out: Path) -> None:
    """Refuse an existing directory that holds files but no run's: its table.md, run.json and the
    like would be overwritten."""
    if out.is_dir() and any(out.iterdir()) and not any((out / name).exists() for name in
                                                       ("shards", "run.json", "trials.parquet")):
        raise ConfigError(f"{out}: holds files and is not a meshmark results directory; give a new or "
                          "empty directory as --out")


def _executor(config, executor: str | None, address: str | None, workers: int | None) -> tuple[str, Any]:
    """The executor kind and number of workers of a run: the overrides, else the config's."""
    kind = executor or ("dask" if address else config.executor.kind)
    return kind, workers if workers is not None else config.executor.workers


def _early_pool(stack: contextlib.ExitStack, config_path: str | Path, keys: int | None, executor: str | None,
                address: str | None, workers: int | None):
    """Start the local worker pool of the config's executor now, or return None (another executor,
    or a config that fails even its fields: :func:`resolve_config` then says why)."""
    try:
        config = load_config(config_path)
    except ConfigError:
        return None
    kind, n_workers = _executor(config, executor, address, workers)
    if kind != "local" or not isinstance(n_workers, int) or n_workers < 1:
        return None
    # the keys override as resolve_config will take it (a bad one is its to refuse)
    correct = keys if isinstance(keys, int) and not isinstance(keys, bool) else config.keys.correct
    return stack.enter_context(local_pool(n_workers, functools.partial(
        warm_up, compiled=_preload_kernels(correct, n_workers))))


#: a worker loads numba as it starts when it has at least this many correct keys to run: measured
#: on the Bunny (eq 11), the kernels save ~7 ms an embedding and ~4 ms a detection, and the load
#: costs ~0.6 s, so that a worker's 25 keys at three attack levels or more repay it
PRELOAD_KEYS_PER_WORKER = 25


def _preload_kernels(correct_keys: int, n_workers: int) -> bool:
    """Whether the workers load numba at their start (the sweep is long enough to repay it)."""
    from meshmark import compiled

    try:
        wanted = compiled.mode() != "never"
    except ConfigError:
        return False  # the first task reports the bad setting
    return wanted and correct_keys >= PRELOAD_KEYS_PER_WORKER * n_workers and compiled.installed()


def _run_locked(config_path, resolved: ResolvedConfig, kind: str, n_workers: int, address, out: Path,
                pool, workers_stack: contextlib.ExitStack, *, started: float, started_at: str,
                keys, workers, executor, out_dir, progress: bool, verbose: bool,
                figures: bool) -> dict[str, Any]:
    """:func:`run`'s work once the config is resolved and the results directory locked."""
    config = resolved.config
    shards_dir = out / "shards"
    shards_dir.mkdir(parents=True, exist_ok=True)
    for stale in shards_dir.glob(".*.tmp"):  # half-written shards of a killed run
        stale.unlink(missing_ok=True)
    tasks = _resumable_plan(resolved, shards_dir, n_workers if kind != "serial" else 1)
    planned = {task["id"] for task in tasks}
    pending = [task for task in tasks if not shard_path(shards_dir, task["id"]).is_file()]
    ignored = [p for p in shards_dir.glob("*.parquet") if p.stem not in planned]
    if not pending and pool is not None:
        stop_workers(pool)  # every task is done already: the workers need not finish their start
    timing = {"embed": 0.0, "attack": 0.0, "detect": 0.0}
    written: dict[str, pd.DataFrame] = {}
    import_plugins(config.plugins, config_path)

    compute_start = time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), initial=len(tasks) - len(pending), desc=config.name,
                   unit="task", dynamic_ncols=True)
    results = None
    # the shards' writer is imported while the first tasks run, not once they are done
    threading.Thread(target=import_shard_writer, name="import-pandas", daemon=True).start()
    try:
        files = None
        if kind == "dask":  # file meshes go by content: workers need not share the disk
            files = {path: Path(path).read_bytes() for path in
                     dict.fromkeys(t["mesh_path"] for t in pending if not t["mesh_shipped"])}
        results = run_tasks(run_task, pending, kind=kind, workers=n_workers, address=address,
                            files=files, log=print if verbose else None, pool=pool)
        for task, result in results:
            import pandas as pd  # not before the tasks are sent: the workers start meanwhile

            frame = pd.DataFrame(result["columns"])
            write_atomic(frame, shard_path(shards_dir, task["id"]))
            written[task["id"]] = frame  # the report reads it from here, not back from its file
            for part in ("embed", "attack", "detect"):
                if f"t_{part}" in frame:
                    timing[part] += float(frame[f"t_{part}"].sum())
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt:
        _close(results)  # stops the workers now
        saved = sum(shard_path(shards_dir, task["id"]).is_file() for task in tasks)
        raise RunInterrupted(saved, len(tasks), shards_dir) from None
    finally:
        _close(results)
        workers_stack.close()  # the workers stop before the report, not after it
        if bar is not None:
            bar.close()
    compute_wall = time.perf_counter() - compute_start
    parallel = 1 if kind == "serial" else n_workers
    timing["other"] = max(0.0, compute_wall * parallel - sum(timing.values())) if pending else 0.0
    timing["compute_wall"] = compute_wall

    import pandas as pd

    from . import tables

    # run.json is written last: a report cut short leaves none, rather than an earlier run's
    (out / "run.json").unlink(missing_ok=True)
    try:
        report_start = time.perf_counter()
        trials = sorted_trials(written.get(t["id"]) if t["id"] in written
                                else read_shard(shard_path(shards_dir, t["id"])) for t in tasks)
        write_atomic(trials, out / "trials.parquet")
        write_atomic(trials, out / "trials.csv", csv=True)
        table = tables.summarise(trials, paper=config.paper)
        write_atomic(table, out / "table.csv", csv=True)
        markdown = tables.to_markdown(table, title=f"{config.name}: EER per attack level",
                                      paper=config.paper)
        write_text_atomic(markdown, out / "table.md")
        write_text_atomic(tables.to_latex(table, title=f"{config.name}: EER per attack level"),
                           out / "table.tex")
        if table["setting"].nunique() > 1:
            write_text_atomic(tables.compare_markdown(table, title=f"{config.name}: schemes compared"),
                               out / "compare.md")
        from .plots import draw_all

        drawn = draw_all(trials, out / "figures", table,
                         workers=min(parallel, os.cpu_count() or 1)) if figures else []
        timing["report_wall"] = time.perf_counter() - report_start
        timing["wall"] = time.perf_counter() - started

        counts = trials.groupby("key_kind").size().to_dict()
        summary = {
            "name": config.name,
            "config_path": str(config_path),
            "out_dir": str(out),
            "executor": {"kind": kind, "workers": n_workers, "address": address},
            "n_tasks": len(tasks),
            "n_tasks_run": len(pending),
            "n_tasks_skipped": len(tasks) - len(pending),
            "n_shards_ignored": len(ignored),
            "n_rows": int(len(trials)),
            "rows_by_kind": {k: int(v) for k, v in counts.items()},
            "timing": timing,
            "files": {
                "trials": str(out / "trials.parquet"),
                "trials_csv": str(out / "trials.csv"),
                "table": str(out / "table.csv"),
                "table_md": str(out / "table.md"),
                "table_tex": str(out / "table.tex"),
                "figures": drawn,
                "run": str(out / "run.json"),
            },
        }
        run_info = {
            **{k: v for k, v in summary.items() if k != "files"},
            "started": started_at,
            "finished": _now(),
            "config": config.model_dump(mode="json"),
            "overrides": {"keys": keys, "workers": workers, "executor": executor,
                          "address": address, "out_dir": None if out_dir is None else str(out_dir)},
            "meshes": dict(zip(resolved.mesh_labels, resolved.mesh_paths, strict=True)),
            "attacks": [a.model_dump() for a in resolved.attacks],
            "seeds": {
                "config_seed": config.keys.seed,
                "correct_keys": f"correct-{config.keys.seed}-<i>, i < {config.keys.correct}",
                "wrong_keys": f"wrong-{config.keys.seed}-<j>, j < {config.keys.wrong}",
                "attack_seed": "sha256(seed, 'marked'|'original', key id, attack, level)[:4]",
                "reference_keys": "meshmark.keys.reference_keys(n_reference)",
            },
            "harness_version": HARNESS_VERSION,
            "versions": _versions(),
            "machine": _machine(),
            "files": {k: v for k, v in summary["files"].items() if k != "figures"},
        }
        write_text_atomic(json.dumps(run_info, indent=2, default=str, allow_nan=True), out / "run.json")
    except KeyboardInterrupt:  # every task is saved: the same command writes the report again
        raise RunInterrupted(len(tasks), len(tasks), shards_dir) from None
    summary["table"] = table.to_dict(orient="records")

    if verbose:
        print(markdown)
        print(_timing_line(timing, parallel, kind))
        figure_dir = out / "figures"
        drawn_text = (f"{figure_dir} ({len(summary['files']['figures'])} files)" if figures
                      else f"not drawn (meshmark plot {out} draws them)")
        print(f"results: {out} (table.md, trials.parquet, run.json); figures: {drawn_text}")
        if summary["n_tasks_skipped"]:
            print(f"resumed: {summary['n_tasks_skipped']} of {len(tasks)} tasks were already done")
        if ignored:
            print(f"note: {len(ignored)} shard(s) in {shards_dir} were written with other settings (a mesh, "
                  "scheme parameter, attack or level, key count or task size differs from this config's), "
                  "so they were not reused; give another --out to keep such runs apart")
    return summary


def _close(results: Any) -> None:
    """Close the executor's generator (its workers stop at once), if it is one."""
    close = getattr(results, "close", None)
    if close is not None:
        close()


__all__ = ["RunInterrupted", "RunLock", "compare_trials", "granularity", "plan_tasks", "run", "setting_label"]
