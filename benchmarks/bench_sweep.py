"""`make bench-sweep`: a key sweep against the decimator's own time, and a sweep killed half-way.

The decimations of a sweep's protocol are a floor.  This script times fast-simplification alone
for those decimations (the same meshes, levels, number of decimations and worker processes: one
call per decimation, on the mesh the protocol decimates), and again as the sweep runs them (one
call per marked mesh, to its deepest level, the shallower ones read off its collapses), then runs
the sweep itself into a temporary directory, times the decimations one call each again, and prints
the times and their ratios (against the mean of the two timings that bracket the sweep).

``--kill-at F`` measures resumption instead: a run (by default the Bunny, 100 + 100 keys,
0/10/20 % decimation, 2 workers) is timed uninterrupted, then started again in a new process and
killed with SIGKILL after ``F`` of that time (and again, once ``F`` of its tasks have written their
shards), and resumed; ``--repeats`` rounds (3) of the three, each resumed run set against its own
round's uninterrupted run.  The script prints the medians and every round's ratio, and whether the
resumed runs' rows equal the uninterrupted run's, row for row.

Run: ``python benchmarks/bench_sweep.py [--config configs/table2.yaml] [--keys N] [--workers W]``
or ``python benchmarks/bench_sweep.py --kill-at 0.5``.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

#: the targets: a whole run at most this many times the decimator's own time (eq 11 / eq 14), and
#: a run resumed after a SIGKILL half-way at most this share of an uninterrupted run
SWEEP_TARGETS = {"mean": 1.3, "bezier": 1.5}
RESUME_TARGET = 0.6
KILL_CONFIG = """\
name: bench-kill
meshes: [bunny]
scheme: {name: spoa, t_deg: 1.4, b: 0.6, operator: mean}
keys: {correct: 100, wrong: 100, seed: 0}
attacks:
  - {name: simplify, levels: [0.0, 0.1, 0.2]}
executor: {kind: local, workers: 2}
detector: {n_reference: 64}
"""


def _decimate(job: tuple[str, float, int, bool]) -> float:
    """One worker's share: ``count`` fast-simplification calls on a mesh at one level (returning
    the collapses if ``collapses``, as the sweep's one decimation of a marked mesh does)."""
    import fast_simplification

    import meshmark

    path, level, count, collapses = job
    mesh = meshmark.load(path)
    faces = mesh.faces.astype(np.int32)
    target = int(round((1.0 - level) * mesh.n_vertices * mesh.n_faces / mesh.n_vertices))
    started = time.perf_counter()
    for _ in range(count):
        fast_simplification.simplify(mesh.vertices, faces, target_count=target, agg=7.0,
                                     return_collapses=collapses)
    return time.perf_counter() - started


def _shares(path: str, level: float, count: int, workers: int, collapses: bool) -> list[tuple]:
    share, extra = divmod(count, workers)
    return [(path, level, share + (w < extra), collapses) for w in range(workers)]


def decimator_floor(resolved, workers: int, shared: bool = False) -> tuple[float, int]:
    """Wall time of fast-simplification alone for the protocol's decimations, and their number:
    one call per decimation, or with ``shared`` one call per marked mesh, to its deepest level
    (what ``attacks.simplify_levels`` runs; the original is still decimated once per level)."""
    keys = resolved.config.keys
    jobs = []
    for path in resolved.mesh_paths:
        for attack in resolved.attacks:
            levels = [float(level) for level in attack.levels if float(level) != 0]
            if attack.name != "simplify" or not levels:
                continue
            marked = keys.correct * len(resolved.schemes)  # each correct key's marked mesh
            per_level = len(resolved.schemes) + (0 if shared else marked)
            for level in levels:  # and the original once a level (a deterministic attack)
                jobs += _shares(path, level, per_level, workers, False)
            if shared:
                jobs += _shares(path, max(levels), marked, workers, True)
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(_decimate, jobs))
    total = sum(job[2] for job in jobs)
    return time.perf_counter() - started, total


def sweep_against_floor(config: str, keys: int | None, workers: int | None) -> None:
    from experiments.config import resolve_config
    from experiments.runner import run

    resolved = resolve_config(config, keys=keys)
    workers = workers or resolved.config.executor.workers
    before, count = decimator_floor(resolved, workers)
    print(f"decimator alone: {count} fast-simplification calls on {workers} workers, {before:.1f} s wall")
    shared, shared_count = decimator_floor(resolved, workers, shared=True)
    print(f"decimator alone, one call per marked mesh to its deepest level (as the sweep decimates): "
          f"{shared_count} calls, {shared:.1f} s wall")
    with tempfile.TemporaryDirectory() as out:
        summary = run(config, keys=keys, workers=workers, out_dir=out, progress=False, verbose=False)
    timing = summary["timing"]
    # timed again after the sweep: the machine's speed drifts by tens of percent within minutes, so
    # the ratios are taken against the mean of the two timings that bracket the sweep
    after, _ = decimator_floor(resolved, workers)
    floor = (before + after) / 2
    print(f"decimator alone again, after the sweep: {after:.1f} s wall (the ratios below use the mean of "
          f"the two, {floor:.1f} s)")
    operators = {scheme.get("operator", "mean") for scheme in resolved.schemes}
    target = max(SWEEP_TARGETS.get(op, SWEEP_TARGETS["bezier"]) for op in operators)
    print(f"sweep ({resolved.config.name}, {summary['n_rows']} trials, {summary['n_tasks']} tasks): compute "
          f"{timing['compute_wall']:.1f} s, with tables and figures {timing['wall']:.1f} s wall; "
          f"worker-seconds: embed {timing['embed']:.0f}, attack {timing['attack']:.0f}, "
          f"detect {timing['detect']:.0f}, other {timing['other']:.0f}")
    compute = timing["compute_wall"]
    print(f"ratio to the decimator alone: compute {compute / floor:.2f}x, whole run "
          f"{timing['wall'] / floor:.2f}x (target {target:.1f}x; against the timing before / after "
          f"alone: compute {compute / before:.2f}x / {compute / after:.2f}x)")
    print(f"ratio to its one call per marked mesh: compute {compute / shared:.2f}x, "
          f"whole run {timing['wall'] / shared:.2f}x")
    # the machine's speed drifts between the timings above; within the sweep, its own attacks
    # stand for the decimator (the calls, and since one call serves all of a mesh's levels, the
    # states read off it and the facts of every level)
    spent = sum(timing[part] for part in ("embed", "attack", "detect", "other"))
    print(f"within the sweep, all its worker-seconds over its attacks' (the decimator's calls and the "
          f"levels read off them): {spent / timing['attack']:.2f}x")


def _run_command(config: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "experiments.console", "run", str(config), "--out", str(out),
            "--no-figures"]


def killed_and_resumed(kill_at: float, keys: int | None = None, repeats: int = 3) -> None:
    """``repeats`` rounds, each an uninterrupted run and, right after it, the run killed at
    ``kill_at`` of that run's time and of its tasks and resumed: each resumed run is set against the
    uninterrupted run of its own round (the machine's speed drifts between rounds), and the
    medians over rounds are printed with their ranges."""
    import pandas as pd

    from experiments.runner import compare_trials

    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "bench-kill.yaml"
        n = keys or 100
        config.write_text(KILL_CONFIG.replace("correct: 100, wrong: 100", f"correct: {n}, wrong: {n}"))
        first_clean = Path(tmp) / "clean-0"  # the rows every resumed run is compared with
        wholes: list[float] = []
        ratios: dict[str, list[float]] = {"time": [], "tasks": []}
        kept: dict[str, list[int]] = {"time": [], "tasks": []}
        all_same = True
        for round_index in range(repeats):
            clean = Path(tmp) / f"clean-{round_index}"
            started = time.perf_counter()
            subprocess.run(_run_command(config, clean), env=env, check=True, capture_output=True)
            whole = time.perf_counter() - started
            wholes.append(whole)
            n_tasks = len(list((clean / "shards").glob("*.parquet")))
            for when in ("time", "tasks"):  # killed at that share of the run's time, or of its tasks done
                out = Path(tmp) / f"killed-{when}-{round_index}"
                child = subprocess.Popen(_run_command(config, out), env=env, stdout=subprocess.DEVNULL,
                                         stderr=subprocess.DEVNULL, start_new_session=True)
                if when == "time":
                    time.sleep(kill_at * whole)
                else:
                    while len(list((out / "shards").glob("*.parquet"))) < kill_at * n_tasks:
                        time.sleep(0.02)
                os.killpg(child.pid, signal.SIGKILL)  # the run and its workers, no cleanup at all
                child.wait()
                kept[when].append(len(list((out / "shards").glob("*.parquet"))))
                started = time.perf_counter()
                subprocess.run(_run_command(config, out), env=env, check=True, capture_output=True)
                ratios[when].append((time.perf_counter() - started) / whole)
                all_same &= compare_trials(pd.read_parquet(first_clean / "trials.parquet"),
                                           pd.read_parquet(out / "trials.parquet"))
        print(f"uninterrupted run (Bunny, {n} + {n} keys, 0/10/20 %, 2 workers, {n_tasks} tasks): "
              f"{np.median(wholes):.1f} s wall, median of {repeats} ({min(wholes):.1f}-{max(wholes):.1f})")
        for when in ("time", "tasks"):
            values = ratios[when]
            print(f"killed at {kill_at:.0%} of its {when} ({min(kept[when])}-{max(kept[when])} shards kept), "
                  f"resumed: {np.median(values):.2f} of its round's uninterrupted run, median of {repeats} "
                  f"({', '.join(f'{v:.2f}' for v in values)}; target {RESUME_TARGET:.2f})")
        print(f"rows of every resumed run equal to the uninterrupted run's, row for row: {all_same}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--config", default="configs/table2.yaml")
    parser.add_argument("--keys", type=int, default=None, help="override both key counts")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--kill-at", type=float, default=None,
                        help="measure resumption: kill a run after this share of its time")
    parser.add_argument("--repeats", type=int, default=3, help="rounds of the killed-run measurement")
    args = parser.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if args.kill_at is not None:
        killed_and_resumed(args.kill_at, args.keys, args.repeats)
    else:
        sweep_against_floor(args.config, args.keys, args.workers)


if __name__ == "__main__":
    main()
