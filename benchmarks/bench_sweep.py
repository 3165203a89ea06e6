"""`make bench-sweep`: a key sweep against the decimator's own time, in one run.

The decimations of a sweep's protocol are a floor that no sweep can go below.  This script
times fast-simplification alone for those decimations (the same meshes, levels, number of
decimations and worker processes: one call per decimation, on the mesh the protocol
decimates), then runs the sweep itself into a temporary directory, and prints both times and
their ratio.

Run: ``python benchmarks/bench_sweep.py [--config configs/table2.yaml] [--keys N] [--workers W]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _decimate(job: tuple[str, float, int]) -> float:
    """One worker's share: ``count`` fast-simplification calls on a mesh at one level."""
    import fast_simplification

    import meshmark

    path, level, count = job
    mesh = meshmark.load(path)
    faces = mesh.faces.astype(np.int32)
    target = int(round((1.0 - level) * mesh.n_vertices * mesh.n_faces / mesh.n_vertices))
    started = time.perf_counter()
    for _ in range(count):
        fast_simplification.simplify(mesh.vertices, faces, target_count=target, agg=7.0)
    return time.perf_counter() - started


def decimator_floor(resolved, workers: int) -> tuple[float, int]:
    """Wall time of fast-simplification alone for the protocol's decimations, and their number."""
    keys = resolved.config.keys
    jobs = []
    for path in resolved.mesh_paths:
        for attack in resolved.attacks:
            if attack.name != "simplify":
                continue
            for level in attack.levels:
                if float(level) == 0:
                    continue
                # each correct key's marked mesh, and the original once (a deterministic attack)
                count = keys.correct * len(resolved.schemes) + len(resolved.schemes)
                share, extra = divmod(count, workers)
                jobs += [(path, float(level), share + (w < extra)) for w in range(workers)]
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(_decimate, jobs))
    total = sum(job[2] for job in jobs)
    return time.perf_counter() - started, total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--config", default="configs/table2.yaml")
    parser.add_argument("--keys", type=int, default=None, help="override both key counts")
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    from experiments.config import resolve_config
    from experiments.runner import run

    resolved = resolve_config(args.config, keys=args.keys)
    workers = args.workers or resolved.config.executor.workers
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    floor, count = decimator_floor(resolved, workers)
    print(f"decimator alone: {count} fast-simplification calls on {workers} workers, {floor:.1f} s wall")
    with tempfile.TemporaryDirectory() as out:
        summary = run(args.config, keys=args.keys, workers=workers, out_dir=out, progress=False,
                      verbose=False)
    timing = summary["timing"]
    print(f"sweep ({resolved.config.name}, {summary['n_rows']} trials): compute "
          f"{timing['compute_wall']:.1f} s, with tables and figures {timing['wall']:.1f} s wall; "
          f"worker-seconds: embed {timing['embed']:.0f}, attack {timing['attack']:.0f}, "
          f"detect {timing['detect']:.0f}, other {timing['other']:.0f}")
    print(f"ratio to the decimator alone: compute {timing['compute_wall'] / floor:.2f}x, "
          f"whole run {timing['wall'] / floor:.2f}x")


if __name__ == "__main__":
    main()
