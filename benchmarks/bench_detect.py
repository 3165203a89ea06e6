"""`make bench` (detection): calibrated detection against the least work any SPOA detection does.

The bare kernel is plain numpy doing what no SPOA detection can skip: the frame (vertex mean and
covariance, eq 1), spherical coordinates (eq 2), the ring-1 mean (eq 11), the θ-sort and, for one
key and one axis sign, the per-interval one-sided deviations and tail shares (eq 17-18, 26-27).
``meshmark.detect`` does all that for both axis signs, for the claimed key and 256 reference keys,
and turns the result into a z-score.  Both are timed on a 48k-vertex and a 537k-vertex mesh (the
shipped Bunny Loop-subdivided and decimated, built here), the same process, medians of several
runs; then ``meshmark detect`` and ``meshmark info`` as commands, a new process each, and ``meshmark
detect`` with a plain key on the unmarked mesh, where every searched scheme reads it.

Run: ``python benchmarks/bench_detect.py [--repeat N] [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import meshmark
from meshmark.mesh import Mesh
from meshmark.search import SEARCHED_SCHEMES

#: the targets: calibrated detection at most this many times the bare kernel; the commands'
#: wall times in seconds, interpreter start included
DETECT_TARGET = 2.0
CLI_TARGETS = {"detect": 0.8, "info": 1.0}


def bench_mesh(n_vertices: int) -> Mesh:
    """The shipped Bunny Loop-subdivided until it has ``n_vertices`` or more, then decimated to
    about ``n_vertices`` (fast-simplification), so that both meshes are scans of one shape."""
    import fast_simplification
    import pymeshlab

    bunny = meshmark.data.load("bunny")
    V, F = bunny.vertices, bunny.faces
    while V.shape[0] < n_vertices:
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(V, F))
        ms.meshing_surface_subdivision_loop(iterations=1, threshold=pymeshlab.PercentageValue(0))
        V, F = ms.current_mesh().vertex_matrix().copy(), ms.current_mesh().face_matrix().copy()
    if V.shape[0] > 1.02 * n_vertices:
        V, F = fast_simplification.simplify(V, F.astype(np.int32), target_count=2 * n_vertices)
    return Mesh(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), f"bunny {V.shape[0]} v")


def bare_kernel(V: np.ndarray, F: np.ndarray, starts: np.ndarray, w: np.ndarray, t: float, b: float) -> float:
    """One key's ``D_w`` at one axis sign, in as little numpy as it takes."""
    n = V.shape[0]
    X = V - V.mean(axis=0)  # eq 1
    _, vectors = np.linalg.eigh(X.T @ X)
    r = np.sqrt(np.einsum("ij,ij->i", X, X))
    theta = np.arccos(np.clip(X @ vectors[:, -1] / r, -1.0, 1.0))  # eq 2
    edges = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    code = np.sort(edges[:, 0] * n + edges[:, 1])
    code = code[np.concatenate(([True], code[1:] != code[:-1]))]  # each edge once
    i, j = code // n, code % n
    degree = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    H = (np.bincount(i, r[j], n) + np.bincount(j, r[i], n)) / degree  # eq 11
    order = np.argsort(theta)
    theta, d = theta[order], (r - H)[order]  # eq 16
    lo, hi = np.searchsorted(theta, starts), np.searchsorted(theta, starts + t)
    neg, pos = d < 0, d > 0
    sums = [np.concatenate(([0.0], np.cumsum(x))) for x in (neg, np.where(neg, d * d, 0), pos,
                                                          np.where(pos, d * d, 0))]
    n_neg, ss_neg, n_pos, ss_pos = (s[hi] - s[lo] for s in sums)
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma_l, sigma_r = np.sqrt(ss_neg / (n_neg - 1)), np.sqrt(ss_pos / (n_pos - 1))  # eq 17-18
    ratios = []
    for k in range(starts.size):
        if hi[k] - lo[k] < 8:
            continue
        segment = d[lo[k]:hi[k]]
        tail = segment > b * sigma_l[k] if w[k] > 0 else segment < -b * sigma_r[k]  # eq 26
        ratios.append(tail.mean())
    return float(np.mean(ratios))  # eq 27


def paired_times(first, second, repeat: int) -> tuple[float, float, float]:
    """Medians of ``first()`` and ``second()`` timed in turn, and the median of their per-turn
    ratios: run back to back, both see the machine at the same speed (it drifts by tens of
    percent within minutes)."""
    a, b = [], []
    for _ in range(repeat):
        for fn, times in ((first, a), (second, b)):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
    ratios = [y / x for x, y in zip(a, b, strict=True)]
    return statistics.median(a), statistics.median(b), statistics.median(ratios)


def command_times(path: Path, unmarked: Path, key: str, repeat: int) -> dict[str, float]:
    """Median wall time of ``meshmark detect`` and ``meshmark info`` on ``path``, a new process each,
    and of ``meshmark detect`` on ``unmarked``, where a plain key has every searched scheme read."""
    cli = Path(sys.executable).with_name("meshmark")
    command = [str(cli)] if cli.exists() else [sys.executable, "-m", "experiments.cli"]
    env = {k: v for k, v in os.environ.items() if k != "MESHMARK_COMPILED"}
    out = {}
    for name, args in (("detect", ["detect", str(path), "--key", key]), ("info", ["info", str(path)]),
                       ("search", ["detect", str(unmarked), "--key", key])):
        times = []
        for _ in range(repeat):
            start = time.perf_counter()
            subprocess.run([*command, *args], env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - start)
        out[name] = statistics.median(times)
    start_times = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], env=env, check=True)
        start_times.append(time.perf_counter() - start)
    out["python"] = statistics.median(start_times)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--quick", action="store_true", help="skip the 537k-vertex mesh")
    args = parser.parse_args()
    sizes = [48_000] if args.quick else [48_000, 537_000]
    key = "bench-detect-key-2026"
    print(f"{'mesh':<16}{'vertices':>9}{'bare kernel s':>15}{'detect s':>10}{'ratio':>7}{'target':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        small_path = None
        for size in sizes:
            mesh = bench_mesh(size)
            scheme = meshmark.get_scheme("spoa")
            marked, _ = scheme.embed(mesh, key)
            starts, w = scheme.intervals(key)
            p = scheme.params
            repeat = args.repeat if size < 100_000 else max(3, args.repeat // 2)
            meshmark.detect(marked, key, "spoa")  # the reference keys' intervals, drawn once per process
            kernel_args = (marked.vertices, marked.faces, starts, w, scheme.t, p["b"])
            bare, full, ratio = paired_times(lambda a=kernel_args: bare_kernel(*a),
                                             lambda m=marked: meshmark.detect(m, key, "spoa"), repeat)
            print(f"{'bunny':<16}{marked.n_vertices:>9}{bare:>15.3f}{full:>10.3f}{ratio:>7.2f}"
                  f"{DETECT_TARGET:>8.1f}")
            if small_path is None:
                small_path, unmarked_path = Path(tmp) / "marked-48k.ply", Path(tmp) / "unmarked-48k.ply"
                meshmark.save(marked, small_path)
                meshmark.save(mesh, unmarked_path)
        times = command_times(small_path, unmarked_path, key, min(args.repeat, 5))
    for name in ("detect", "info"):
        print(f"meshmark {name} on the 48k-vertex mesh: {times[name]:.2f} s wall, interpreter start included "
              f"(python -c pass: {times['python']:.2f} s); {times[name] / CLI_TARGETS[name]:.2f} of the "
              f"{CLI_TARGETS[name]:.1f} s target")
    print(f"meshmark detect on the unmarked 48k-vertex mesh, a plain key (every searched scheme read: "
          f"{', '.join(SEARCHED_SCHEMES)}): {times['search']:.2f} s wall")
    print(f"(medians of {args.repeat} runs; detect = meshmark.detect with its 256 reference keys, both axis "
          "signs; bare kernel = frame, spherical coordinates, ring-1 mean, θ-sort, one key's tail shares)")


if __name__ == "__main__":
    main()
