"""`make bench`: median embed and detect times of POA and SPOA, and peak memory.

Meshes: the shipped Bunny (34,834 v) and the Bunny Loop-subdivided twice (~557k v),
built here so that the benchmark needs nothing outside the package.  SPOA's embedding is
timed with its cut passes in numpy and compiled (numba; the same watermark bit for bit),
and once in a new process as one CLI call makes it (``MESHMARK_COMPILED=auto``: numba
and the cached kernel are loaded only for large meshes).  SPOA with the Bezier operator (eq 14)
is timed beside the ring-1 mean (eq 11), and ``spoa-robust`` beside ``spoa``; the ratios are
printed.
Run: ``python benchmarks/bench_schemes.py [--repeat N] [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import meshmark
from meshmark import compiled
from meshmark.mesh import Mesh
from meshmark.schemes import get_scheme


def subdivided(mesh: Mesh, iterations: int) -> Mesh:
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(mesh.vertices, mesh.faces))
    ms.meshing_surface_subdivision_loop(iterations=iterations, threshold=pymeshlab.PercentageValue(0))
    m = ms.current_mesh()
    return Mesh(m.vertex_matrix().copy(), m.face_matrix().copy(), f"{mesh.name} loop x{iterations}")


def median_time(fn, repeat: int) -> float:
    """Median wall time of ``fn(i)`` for i = 0..repeat-1 (a different key each time)."""
    times = []
    for i in range(repeat):
        t0 = time.perf_counter()
        fn(i)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def machine_reference(repeat: int = 7) -> float:
    """Median time of a fixed numpy workload (elementwise passes, gathers and sorts over arrays of
    a Bunny embed's size): this VM's speed drifts by tens of percent between sessions, so a run's
    times are best compared with another's through this number."""
    rng = np.random.default_rng(0)
    values = rng.random(3 * 34_834)
    index = rng.integers(0, values.size, 34_834)

    def work(_):
        for _ in range(40):
            shifted = values * 1.0001 + 0.5
            np.sort(shifted[index])

    return median_time(work, repeat)


FRESH = """
import sys, time, numpy as np
from meshmark.mesh import Mesh
from meshmark.schemes import get_scheme, spoa
z = np.load(sys.argv[1])
mesh = Mesh(z["V"], z["F"], "bench")
t0 = time.perf_counter()
get_scheme("spoa").embed(mesh, sys.argv[2])
print(time.perf_counter() - t0)
"""


def fresh_process_embed(mesh: Mesh, repeat: int) -> float:
    """Median time of one SPOA embed in a new process (numba's import and kernel load included)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mesh.npz"
        np.savez(path, V=mesh.vertices, F=mesh.faces)
        env = {k: v for k, v in os.environ.items() if k != "MESHMARK_COMPILED"}
        times = [
            float(subprocess.run([sys.executable, "-c", FRESH, str(path), f"bench-key-{i:04d}"], env=env,
                                 check=True, capture_output=True, text=True).stdout)
            for i in range(repeat)
        ]
    return statistics.median(times)


def command_line_times(mesh_path: Path, repeat: int) -> tuple[float, float]:
    """Median wall times of ``meshmark embed`` and ``meshmark detect`` on the shipped Bunny, as an
    asset owner runs them: a new process each, interpreter start and imports included."""
    cli = Path(sys.executable).with_name("meshmark")
    command = [str(cli)] if cli.exists() else [sys.executable, "-m", "experiments.cli"]
    env = {k: v for k, v in os.environ.items() if k != "MESHMARK_COMPILED"}
    embeds, detects = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            marked = Path(tmp) / f"marked-{i}.ply"
            calls = ((embeds, ["embed", str(mesh_path), str(marked)]), (detects, ["detect", str(marked)]))
            for out, args in calls:
                t0 = time.perf_counter()
                subprocess.run([*command, *args, "--key", f"bench-cli-{i}"], env=env, check=True,
                               capture_output=True)
                out.append(time.perf_counter() - t0)
    return statistics.median(embeds), statistics.median(detects)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="skip the large mesh")
    args = parser.parse_args()
    reference = machine_reference()
    print(f"machine reference: {reference * 1e3:.1f} ms (a fixed numpy workload; compare runs by it)")
    loaded = meshmark.data.load("bunny")
    bunny = Mesh(loaded.vertices, loaded.faces, "bunny")
    meshes = [bunny] if args.quick else [bunny, subdivided(bunny, 2)]
    rows = []
    for mesh in meshes:
        repeat = args.repeat if mesh.n_vertices < 100_000 else max(3, args.repeat // 2)
        for label, name, params, mode in (
            ("spoa numpy", "spoa", {}, "never"),
            ("spoa numba", "spoa", {}, "always"),
            ("spoa eq14", "spoa", {"operator": "bezier"}, "always"),
            ("poa", "poa", {"n_marks": 300}, "never"),
            ("spoa-robust", "spoa-robust", {}, "auto"),
            ("robust whiten", "spoa-robust", {"whiten": 1.0}, "auto"),
        ):
            os.environ["MESHMARK_COMPILED"] = mode

            # a fresh scheme per call: nothing cached (operators, key intervals), as in one CLI call
            def fresh(name=name, params=params):
                return get_scheme(name, **params)

            # embedding passes depend on the key: time a different key each repetition
            reports = []
            fresh().embed(mesh, "bench-warm-up")  # numba's import and kernel load: see the new-process column
            embed = median_time(
                lambda i, m=mesh, out=reports: out.append(fresh().embed(m, f"bench-key-{i:04d}")[1]), repeat
            )
            sweep = fresh()  # one scheme for many embeds, as in a sweep: operator and intervals cached
            for i in range(repeat):
                sweep.embed(mesh, f"bench-key-{i:04d}")
            warm = median_time(lambda i, m=mesh, s=sweep: s.embed(m, f"bench-key-{i:04d}"), repeat)
            marked, _ = fresh().embed(mesh, "bench-key-0000")
            # a copy per call, made before the clock starts: a suspect mesh is new each time, and
            # nothing cached by its arrays (the cotangent edge pattern) may carry over
            suspects = [Mesh(marked.vertices.copy(), marked.faces.copy(), marked.name) for _ in range(repeat)]
            raw = median_time(
                lambda i, m=suspects: (s := fresh()).ratios(s.prepare(m[i]), ["bench-key-0000"]), repeat
            )
            suspects = [Mesh(marked.vertices.copy(), marked.faces.copy(), marked.name) for _ in range(repeat)]
            n_ref = 64 if name == "poa" else 256
            calibrated = median_time(
                lambda i, m=suspects, n=n_ref: fresh().detect(m[i], "bench-key-0000", n_reference=n), repeat
            )
            auto = "always" if mesh.n_vertices >= compiled.MIN_VERTICES else "never"  # what auto picks
            timed_fresh = name == "spoa" and mode == auto
            new_process = fresh_process_embed(mesh, min(repeat, 3)) if timed_fresh else float("nan")
            passes = statistics.median(r.iterations for r in reports)
            snr = statistics.median(r.snr_db for r in reports)
            rows.append((mesh.name, mesh.n_vertices, label, embed, warm, new_process, raw, calibrated, n_ref,
                         passes, snr))
        os.environ.pop("MESHMARK_COMPILED")
    print(f"{'mesh':<28}{'vertices':>9} {'scheme':<14}{'embed s':>9}{'warm s':>8}{'new process s':>15}"
          f"{'detect s':>10}{'calibrated s':>14}{'refs':>6}{'passes':>7}{'SNR dB':>8}")
    for mesh_name, n, label, embed, warm, new_process, raw, calibrated, n_ref, passes, snr in rows:
        shown = "" if new_process != new_process else f"{new_process:.3f}"
        print(f"{mesh_name[-28:]:<28}{n:>9} {label:<14}{embed:>9.3f}{warm:>8.3f}{shown:>15}{raw:>10.3f}"
              f"{calibrated:>14.3f}{n_ref:>6}{passes:>7.0f}{snr:>8.2f}")
    by = {(row[0], row[2]): row for row in rows}
    for mesh in meshes:
        eq11, eq14 = by.get((mesh.name, "spoa numba")), by.get((mesh.name, "spoa eq14"))
        if eq11 and eq14:  # columns: 3 embed, 4 warm, 6 detect
            print(f"eq 14 against eq 11 on {mesh.name} (same run, compiled passes both): embed "
                  f"{eq14[3] / eq11[3]:.1f}x cold, {eq14[4] / eq11[4]:.1f}x warm; "
                  f"detect {eq14[6] / eq11[6]:.1f}x")
    for mesh in meshes:
        spoa, robust = by.get((mesh.name, "spoa numpy")), by.get((mesh.name, "spoa-robust"))
        whitened = by.get((mesh.name, "robust whiten"))
        if spoa and robust:
            print(f"spoa-robust against spoa on {mesh.name} (same run): embed {robust[3] / spoa[3]:.1f}x "
                  f"cold, "
                  f"{robust[4] / spoa[4]:.1f}x warm; detect {robust[6] / spoa[6]:.1f}x, calibrated "
                  f"{robust[7] / spoa[7]:.1f}x (target 2x)")
        if spoa and whitened:
            print(f"spoa-robust read with whiten=1 against spoa on {mesh.name}: detect "
                  f"{whitened[6] / spoa[6]:.1f}x, calibrated {whitened[7] / spoa[7]:.1f}x")
    embed_cli, detect_cli = command_line_times(meshmark.data.path("bunny"), min(args.repeat, 5))
    print(f"command line on the Bunny (a new process each, imports included): meshmark embed "
          f"{embed_cli:.2f} s (its own verification, a detection, included), meshmark detect "
          f"{detect_cli:.2f} s")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory: {peak:.0f} MiB (medians of {args.repeat} runs; "
          "'detect' = prepare + one key's D_w, 'calibrated' = z-score against reference keys, each on "
          "a new copy of the marked mesh; "
          "embed: a different key per run, passes = their median; warm = the same embeds by one scheme "
          "object, operator and key intervals cached, as in a sweep; new process = one SPOA embed in a "
          "new process with the default MESHMARK_COMPILED=auto, numba loaded only for large meshes; "
          "numpy / numba: SPOA's cut passes, the same watermark)")


if __name__ == "__main__":
    main()
