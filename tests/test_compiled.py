"""SPOA's compiled cut passes (numba) against the numpy passes: the same watermark bit for bit."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from meshmark import compiled
from meshmark.errors import ConfigError
from meshmark.operators import MeanOperator, build_operator
from meshmark.schemes import get_scheme, spoa

pytest.importorskip("numba")


def _embed(mesh, key, mode, monkeypatch, **params):
    monkeypatch.setenv("MESHMARK_COMPILED", mode)
    return get_scheme("spoa", **params).embed(mesh, key)


@pytest.mark.parametrize(
    "params",
    [{}, {"t_deg": 2.0, "b": 0.4}, {"operator": "knn"}, {"operator": "bezier"}],
    ids=["defaults", "t2-b0.4", "knn", "bezier"],
)
def test_compiled_passes_give_the_numpy_watermark_bit_for_bit(small_bunny, params, monkeypatch):
    for key in ("alice-2026", 7):
        plain, plain_report = _embed(small_bunny, key, "never", monkeypatch, **params)
        compiled, compiled_report = _embed(small_bunny, key, "always", monkeypatch, **params)
        assert np.array_equal(plain.vertices, compiled.vertices)
        assert compiled_report.details["moved_per_pass"] == plain_report.details["moved_per_pass"]
        assert compiled_report.ratio == plain_report.ratio
        assert compiled_report.converged == plain_report.converged


def test_compiled_passes_match_when_the_passes_run_out(bunny, monkeypatch):
    plain, plain_report = _embed(bunny, "short", "never", monkeypatch, max_iterations=4)
    compiled, compiled_report = _embed(bunny, "short", "always", monkeypatch, max_iterations=4)
    assert not plain_report.converged and plain_report.iterations == 4
    assert np.array_equal(plain.vertices, compiled.vertices)
    assert compiled_report.details["interval_ratios"] == plain_report.details["interval_ratios"]


def test_when_the_compiled_kernels_run(monkeypatch):
    import numba

    loads = []
    monkeypatch.setattr(compiled, "available", lambda: loads.append(1) or True)  # stands for the import
    monkeypatch.setenv("MESHMARK_COMPILED", "auto")
    monkeypatch.delitem(sys.modules, "numba")
    monkeypatch.setattr(compiled, "_numpy_seconds", 0.0)  # a process that has not embedded yet
    assert not compiled.active(compiled.MIN_VERTICES)  # never loads numba itself
    assert not compiled.wanted(compiled.MIN_VERTICES - 1)
    assert not loads
    assert not compiled.wanted(10**7, by_size=False)  # a detection loads it by the time rule only
    assert not loads
    assert compiled.wanted(compiled.MIN_VERTICES)  # an embedding this large loads it
    assert loads
    monkeypatch.setitem(sys.modules, "numba", numba)
    assert compiled.active(compiled.LOADED_MIN_VERTICES) and compiled.wanted(compiled.LOADED_MIN_VERTICES)
    assert not compiled.active(compiled.LOADED_MIN_VERTICES - 1)
    monkeypatch.setenv("MESHMARK_COMPILED", "always")
    assert compiled.active(10) and compiled.wanted(10)
    monkeypatch.setenv("MESHMARK_COMPILED", "never")
    assert not compiled.active(10**7) and not compiled.wanted(10**7)


def test_auto_loads_numba_once_the_numpy_embeddings_have_cost_as_much_as_loading_it(bunny, monkeypatch):
    loads = []
    monkeypatch.setattr(compiled, "available", lambda: loads.append(1) or True)  # stands for the import
    monkeypatch.setenv("MESHMARK_COMPILED", "auto")
    monkeypatch.delitem(sys.modules, "numba")
    monkeypatch.setattr(compiled, "_numpy_seconds", 0.0)
    n = compiled.LOADED_MIN_VERTICES
    compiled.record_numpy(n - 1, 10 * compiled.LOAD_SECONDS)  # small meshes never count
    assert not compiled.wanted(n) and not loads
    compiled.record_numpy(n, 0.6 * compiled.LOAD_SECONDS)
    assert not compiled.wanted(n) and not loads
    compiled.record_numpy(n, 0.6 * compiled.LOAD_SECONDS)
    assert not compiled.wanted(n - 1) and not loads  # too small to run the kernels
    assert compiled.wanted(n) and loads == [1]
    # a real numpy embedding counts its own time (here of the Bunny, above the minimum)
    monkeypatch.setattr(compiled, "_numpy_seconds", 0.0)
    monkeypatch.setattr(compiled, "available", lambda: False)  # numpy passes
    get_scheme("spoa").embed(bunny, "counts")
    assert 0 < compiled._numpy_seconds < 60
    monkeypatch.setattr(compiled, "_numpy_seconds", 0.0)
    get_scheme("spoa", operator="median").embed(bunny, "counts")  # not linear: no kernel to run
    assert compiled._numpy_seconds == 0.0


def test_the_median_operator_runs_the_numpy_passes(small_bunny, monkeypatch):
    called = []
    monkeypatch.setattr(spoa, "compiled_cut_passes", lambda *a: called.append(a))
    monkeypatch.setenv("MESHMARK_COMPILED", "always")
    get_scheme("spoa", operator="median").embed(small_bunny, "median-key")  # H is not linear in r
    assert not called


def test_a_bad_compiled_mode_is_a_config_error(small_bunny, monkeypatch):
    monkeypatch.setenv("MESHMARK_COMPILED", "sometimes")
    with pytest.raises(ConfigError, match="MESHMARK_COMPILED='sometimes'"):
        get_scheme("spoa").embed(small_bunny, 1)


def test_without_numba_numpy_runs(small_bunny, monkeypatch):
    from meshmark.errors import MissingExtraError

    monkeypatch.setitem(sys.modules, "numba", None)  # import numba now raises ImportError
    assert compiled.available.__wrapped__() is False  # quietly: the numpy code gives the same results
    monkeypatch.setenv("MESHMARK_COMPILED", "always")  # asked for by name: a one-line error
    with pytest.raises(MissingExtraError, match=r"pip install 'meshmark\[fast\]'"):
        compiled.available.__wrapped__()
    monkeypatch.setattr(compiled, "available", lambda: False)
    assert not compiled.active(10**6) and not compiled.wanted(10**6)
    fallback, _ = get_scheme("spoa").embed(small_bunny, "no-numba-key-01")
    plain, _ = _embed(small_bunny, "no-numba-key-01", "never", monkeypatch)
    assert np.array_equal(fallback.vertices, plain.vertices)


def _ring_mesh_cases(bunny):
    """The Bunny, and a small mesh with a degenerate face, an isolated vertex and a
    high-valence fan."""
    yield bunny.vertices, bunny.faces
    rim = 40
    fan = [[0, 1 + k, 1 + (k + 1) % rim] for k in range(rim)]
    faces = np.array(fan + [[3, 3, 7], [5, 9, 9], [2, 1, 2]])
    vertices = np.random.default_rng(4).normal(size=(rim + 2, 3))  # the last vertex is isolated
    yield vertices, faces


def test_the_compiled_ring_one_neighbourhood_equals_numpys(bunny, monkeypatch):
    for vertices, faces in _ring_mesh_cases(bunny):
        monkeypatch.setenv("MESHMARK_COMPILED", "never")
        plain = build_operator("mean", vertices, faces)
        monkeypatch.setenv("MESHMARK_COMPILED", "always")
        fast = build_operator("mean", vertices, faces)
        assert plain._kernel is None and fast._kernel is not None
        assert np.array_equal(fast._u, plain._u) and np.array_equal(fast._v, plain._v)
        assert np.array_equal(fast.valid, plain.valid)
        for name in ("support", "radial_weights_t"):
            a, b = getattr(plain, name), getattr(fast, name)
            assert a.has_canonical_format and b.has_canonical_format
            assert np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
            assert np.array_equal(a.data, b.data) and a.data.dtype == b.data.dtype
        points = vertices - vertices.mean(axis=0)
        assert np.array_equal(fast(points), plain(points), equal_nan=True)  # eq 11, bit for bit


def test_the_edge_kernel_of_mid_sized_meshes_equals_numpy(bunny, monkeypatch):
    """With numba loaded, below the ring-1 kernel's size numpy sorts the edge keys and a kernel does
    the rest: the same edges, degrees, adjacency and eq 11, bit for bit."""
    import numba  # noqa: F401  (loaded)

    monkeypatch.setattr(MeanOperator, "edge_kernel_min_vertices", 10)  # the fan case too
    for vertices, faces in _ring_mesh_cases(bunny):
        monkeypatch.setenv("MESHMARK_COMPILED", "never")
        plain = build_operator("mean", vertices, faces)
        monkeypatch.setenv("MESHMARK_COMPILED", "auto")
        fast = build_operator("mean", vertices, faces)
        assert plain._edge_kernel is None and fast._edge_kernel is not None and fast._kernel is None
        assert np.array_equal(fast._u, plain._u) and np.array_equal(fast._v, plain._v)
        assert fast._u.dtype == plain._u.dtype == np.int64
        assert np.array_equal(fast.valid, plain.valid)
        assert np.array_equal(fast._inv_degree, plain._inv_degree, equal_nan=True)
        a, b = plain.support, fast.support
        assert np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
        points = vertices - vertices.mean(axis=0)
        assert np.array_equal(fast(points), plain(points), equal_nan=True)  # eq 11, bit for bit


def test_the_compiled_cotangent_structures_equal_numpys(bunny, monkeypatch):
    """The edge pattern and the cotangent weights compiled give numpy's arrays bit for bit (on the
    Bunny and on a mesh with degenerate faces, an isolated vertex and a fan), so the cotan
    operator's d_r is the same; below the kernel's size numpy runs even with numba loaded."""
    from meshmark import compiled, geometry

    for vertices, faces in _ring_mesh_cases(bunny):
        n = vertices.shape[0]
        monkeypatch.setenv("MESHMARK_COMPILED", "never")
        plain_pattern = geometry.edge_pattern(faces.copy(), n)
        plain_weights = geometry.cotangent_weights(vertices, faces, plain_pattern[2], plain_pattern[0].size)
        plain = build_operator("cotan", vertices, faces.copy())
        monkeypatch.setenv("MESHMARK_COMPILED", "always")
        assert geometry._cotan_kernel(n)
        pattern = geometry.edge_pattern(faces.copy(), n)
        weights = geometry.cotangent_weights(vertices, faces, pattern[2], pattern[0].size)
        fast = build_operator("cotan", vertices, faces.copy())
        for a, b in zip(plain_pattern, pattern, strict=True):
            assert np.array_equal(a, b) and a.dtype == b.dtype == np.int64
        for a, b in zip(plain_weights, weights, strict=True):
            assert np.array_equal(a, b, equal_nan=True) and a.dtype == b.dtype
        points = vertices - vertices.mean(axis=0)
        assert np.array_equal(fast(points), plain(points), equal_nan=True)
        assert np.array_equal(fast.noise_gain, plain.noise_gain, equal_nan=True)
    monkeypatch.setenv("MESHMARK_COMPILED", "auto")
    assert compiled.preload()
    assert geometry._cotan_kernel(geometry.COTAN_KERNEL_MIN_VERTICES)
    assert not geometry._cotan_kernel(geometry.COTAN_KERNEL_MIN_VERTICES - 1)


def test_the_compiled_prefix_sums_and_searches_equal_numpys(monkeypatch):
    import numba  # noqa: F401  (loaded)

    from meshmark.schemes import spoa_tails

    rng = np.random.default_rng(11)
    d = np.round(rng.standard_normal(5_000), 2)  # ties and exact zeros
    d[::97] = 0.0
    a = np.sort(np.round(rng.uniform(0, 3, 4_000), 3))  # repeated values
    x = np.concatenate([rng.choice(a, 1_500), rng.uniform(-1, 4, 1_500), [a[0], a[-1], -np.inf]])
    found = {}
    for mode in ("never", "auto"):
        monkeypatch.setenv("MESHMARK_COMPILED", mode)
        found[mode] = (spoa_tails.prefix_sums(d), spoa_tails.search_many(a, x, "left"),
                       spoa_tails.search_many(a, x, "right"), spoa_tails.search_many(a, x[:-1], "right"))
    for plain, fast in zip(found["never"], found["auto"], strict=True):
        assert plain.dtype == fast.dtype and np.array_equal(plain, fast)
    assert np.array_equal(found["auto"][1], np.searchsorted(a, x, "left"))
    assert np.array_equal(found["auto"][3], np.searchsorted(a, x[:-1], "right"))
    assert found["auto"][0][0, -1] == (d < 0).sum() and found["auto"][0][2, -1] == (d > 0).sum()


def test_the_ring_one_kernel_waits_for_large_meshes(small_bunny, monkeypatch):
    import numba  # noqa: F401  (loaded)

    monkeypatch.setenv("MESHMARK_COMPILED", "auto")
    op = build_operator("mean", small_bunny.vertices, small_bunny.faces)
    assert op._kernel is None  # below MeanOperator.compiled_min_vertices numpy's sort is faster
    monkeypatch.setattr(type(op), "compiled_min_vertices", 10)
    assert build_operator("mean", small_bunny.vertices, small_bunny.faces)._kernel is not None


def test_the_compiled_membership_equals_numpys_at_the_edges(monkeypatch):
    scheme = get_scheme("spoa", min_interval_vertices=3)
    starts, w = scheme.intervals("edges")
    rng = np.random.default_rng(5)
    # interval starts and ends exactly, just below them, the poles, and NaN
    ends = starts + scheme.t
    special = np.concatenate([starts, ends, np.nextafter(starts, 0), np.nextafter(ends, 0),
                              [0.0, np.pi, np.nan]])
    theta = np.concatenate([rng.uniform(0, np.pi, 30_000), special])
    d = rng.normal(size=theta.size)
    d[::7] = 0.0
    d[::11] = np.nan
    valid = rng.random(theta.size) > 0.05
    members = {}
    for mode in ("never", "always"):
        monkeypatch.setenv("MESHMARK_COMPILED", mode)
        members[mode] = scheme._membership(theta, d, valid, starts, w)
    assert np.array_equal(members["never"], members["always"])
    assert members["always"].dtype == np.int64
    assert (members["always"] >= 0).sum() > 20_000 and (members["always"] == -1).sum() > 1_000
    # a sparse interval (fewer than min_interval_vertices) is dropped by both
    sparse = np.where(np.arange(theta.size) % 500 == 0, theta, np.nan)
    for mode in ("never", "always"):
        monkeypatch.setenv("MESHMARK_COMPILED", mode)
        members[mode] = scheme._membership(sparse, d, valid, starts, w)
    assert np.array_equal(members["never"], members["always"])
    assert (members["always"] == -1).mean() > 0.99


@pytest.mark.parametrize("statistic", ["tail", "tail-contrast", "tail-mean-2", "tail-mean-4"])
def test_the_compiled_tail_counts_give_numpys_ratios(small_bunny, statistic, monkeypatch):
    """Few keys (direct comparison), many (the range counter) and the kernels (one tail per pass,
    or two: contrast's two sides, two thresholds): the same D_w."""
    if statistic == "tail":
        scheme = get_scheme("spoa")
    elif statistic.startswith("tail-mean"):
        thresholds = [0.2, 0.3] if statistic.endswith("2") else [0.2, 0.3, 0.4, 0.5]
        scheme = get_scheme("spoa-robust", statistic="tail-mean", thresholds=thresholds)
    else:
        scheme = get_scheme("spoa-robust", statistic=statistic)
    marked, _ = scheme.embed(small_bunny, "tails-key-2026")
    for keys in (["tails-key-2026"], [f"k{i}" for i in range(40)]):
        found = {}
        for mode in ("never", "always"):
            monkeypatch.setenv("MESHMARK_COMPILED", mode)
            found[mode] = scheme.ratios_by_orientation(scheme.prepare(marked), keys)
        assert np.array_equal(found["never"], found["always"], equal_nan=True)
        assert np.isfinite(found["always"]).all()


def test_the_generated_normal_equations_are_what_the_generator_writes():
    from meshmark.compiled import generate

    assert generate.TARGET.read_text() == generate.source(), "run python -m meshmark.compiled.generate"


def test_the_unrolled_solve_equals_the_numpy_cholesky_bit_for_bit():
    from meshmark.compiled.normal_equations import first_column_of_inverse
    from meshmark.operators.bezier_fit import GRID, MOMENTS, N_COEF, RIDGED, _first_column_of_inverse

    rng = np.random.default_rng(3)
    a, b = np.divmod(np.arange(N_COEF), GRID)
    for ridge, spread in ((1e-3, 1.0), (0.0, 1.0), (0.5, 30.0), (1e-3, 1e-4)):
        X, Y = spread * rng.normal(size=(2, 40))
        moments = np.array([[np.sum(X**p * Y**q) for q in range(MOMENTS)] for p in range(MOMENTS)])
        M = moments[a[:, None] + a[None, :], b[:, None] + b[None, :]]
        trace = 0.0
        for i in range(N_COEF):  # in order, as patch_rows sums it
            trace = trace + M[i, i]
        M[RIDGED, RIDGED] += ridge * (trace / N_COEF)
        expected, ok = _first_column_of_inverse(M[None])
        coef = np.empty(N_COEF)
        assert first_column_of_inverse(moments, ridge, coef) == bool(ok[0])
        assert np.array_equal(coef, expected[0])
    flat = np.zeros((MOMENTS, MOMENTS))
    flat[0, 0] = 1.0  # one point at the origin: a zero pivot
    assert not first_column_of_inverse(flat, 0.0, np.empty(N_COEF))
