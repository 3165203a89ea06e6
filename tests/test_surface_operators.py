"""Tests of the surface-fitting operators ``quadric`` (eq 15) and ``bezier`` (eq 12–14),
and of eq 6 and rotation invariance for every registered operator."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

import meshmark.operators.bezier as bz
import meshmark.operators.surface as so
from meshmark import data
from meshmark.errors import ConfigError
from meshmark.geometry import vertex_adjacency
from meshmark.mesh import Mesh
from meshmark.operators import MeanOperator, build_operator, operator_names
from meshmark.operators.bezier import BezierOperator
from meshmark.operators.surface import QuadricOperator
from meshmark.schemes import get_scheme

SURFACE = ("quadric", "bezier")


@pytest.fixture(scope="module")
def small():
    """bunny-small: vertices, faces and the points relative to the vertex mean."""
    mesh = data.load("bunny-small")
    return mesh.vertices, mesh.faces, mesh.vertices - mesh.vertices.mean(axis=0)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _icosphere(radius: float) -> tuple[np.ndarray, np.ndarray]:
    ico = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    return np.asarray(ico.vertices, np.float64), np.asarray(ico.faces, np.int64)


def _grid_faces(n: int) -> np.ndarray:
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.c_[a, b, d], np.c_[a, d, c]])


def _interior(n: int, margin: int) -> np.ndarray:
    i, j = np.divmod(np.arange(n * n), n)
    return (i >= margin) & (i < n - margin) & (j >= margin) & (j < n - margin)


def _random_quadric_patch(rng: np.random.Generator, n: int = 25):
    """A grid mesh whose vertices lie exactly on a random non-spherical quadric.

    ``f(q) = qᵀAq + 2bᵀq + ρ`` with a random indefinite ``A``; each vertex is where a ray
    from the origin, inside a cone around a random axis, meets the surface near r = 5.
    """
    axis = _rotation(rng)
    A = axis @ np.diag(rng.uniform(-0.25, 0.25, 3) + [0.15, -0.15, 0.0]) @ axis.T
    b = -axis[:, 2] * 1.5 + rng.normal(scale=0.3, size=3)
    p0 = 5.0 * axis[:, 2]
    rho = -(p0 @ A @ p0 + 2 * b @ p0)
    s, t = np.meshgrid(np.linspace(-0.3, 0.3, n), np.linspace(-0.3, 0.3, n), indexing="ij")
    d = axis[:, 2] + s.ravel()[:, None] * axis[:, 0] + t.ravel()[:, None] * axis[:, 1]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    qa = np.einsum("ci,ij,cj->c", d, A, d)
    qb = 2 * d @ b
    roots = np.stack(
        [(-qb + sgn * np.sqrt(qb**2 - 4 * qa * rho)) / (2 * qa) for sgn in (-1.0, 1.0)], 1
    )
    radius = roots[np.arange(n * n), np.argmin(np.abs(roots - 5.0), axis=1)]
    assert np.all(np.isfinite(radius)) and np.all(np.abs(radius - 5.0) < 2.0)
    V = radius[:, None] * d
    residual = np.einsum("ci,ij,cj->c", V, A, V) + 2 * V @ b + rho
    assert np.abs(residual).max() < 1e-9  # the mesh really lies on the quadric
    return V, _grid_faces(n)


# --- registration and plumbing ------------------------------------------------------


def test_every_lazily_registered_operator_is_registered_by_its_module():
    import importlib

    from meshmark.operators import base

    for name, module in base._BUILTIN_MODULES.items():
        importlib.import_module(f"meshmark.operators.{module}")
        assert base._OPERATORS[name].__module__ == f"meshmark.operators.{module}", name
    # and no registered operator is missing from the table or defined in operators.py
    for name, cls in base._OPERATORS.items():
        assert name in base._BUILTIN_MODULES or not cls.__module__.startswith("meshmark."), name
    # an unknown name lists every operator, the lazily registered ones too
    V = np.random.default_rng(0).normal(size=(200, 3))
    with pytest.raises(ConfigError, match="unknown operator 'nope'; choose one of bezier, .*quadric"):
        build_operator("nope", V, np.zeros((0, 3), dtype=int))


def test_a_default_embedding_and_detection_load_neither_scipy_spatial_nor_scipy_special():
    """They cost ~0.4 s of a command-line call and the default ``mean`` operator needs neither, nor
    does the verification of an embedding (a detection); a detection alone needs no scipy at all
    (scipy.sparse alone costs a command ~0.2 s)."""
    import subprocess
    import sys

    script = (
        "import sys, meshmark\n"
        "mesh = meshmark.data.load('bunny-small')\n"
        "meshmark.detect(mesh, key='k', scheme='spoa')\n"  # unnamed, a plain key would try three
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))\n"
        "meshmark.embed(mesh, key='k', scheme='spoa', verify=False)\n"
        "print(sorted(m for m in ('scipy.spatial', 'scipy.special') if m in sys.modules))\n"
        "meshmark.embed(mesh, key='k', scheme='spoa')\n"
        "print(sorted(m for m in ('scipy.spatial', 'scipy.special') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", script], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split("\n")[:3] == ["[]", "[]", "[]"]


def test_registered_and_built(small):
    V, F, P = small
    assert set(SURFACE) <= set(operator_names())
    for name, cls in (("quadric", QuadricOperator), ("bezier", BezierOperator)):
        H = build_operator(name, V, F)
        assert isinstance(H, cls) and H.name == name
        assert H.describe()["last_fallbacks"] is None  # not called yet
        h = H(P)
        assert h.shape == (V.shape[0],) and np.isfinite(h).all()
        info = H.describe()
        assert info["operator"] == name
        assert info["last_fallbacks"] == H.last_fallbacks
        assert info["fallback_share"] == pytest.approx(H.last_fallbacks / H.valid.sum())
        S = H.support
        assert (S != S.T).nnz == 0 and S.diagonal().sum() == 0


@pytest.mark.parametrize(("name", "depth"), [("quadric", 2), ("bezier", 3), ("quadric", 1)])
def test_support_is_the_ring_neighbourhood(small, name, depth):
    V, F, _ = small
    H = build_operator(name, V, F, depth=depth, **({"form": "height"} if depth == 1 else {}))
    A = vertex_adjacency(F, V.shape[0])
    # breadth-first search, vertex by vertex: the reference for the sparse products
    expected = np.zeros(A.shape, dtype=bool)
    for i in range(V.shape[0]):
        seen, frontier = {i}, {i}
        for _ in range(depth):
            frontier = {int(j) for v in frontier for j in A.indices[A.indptr[v]:A.indptr[v + 1]]} - seen
            seen |= frontier
        expected[i, sorted(seen - {i})] = True
    assert (H.support.toarray().astype(bool) != expected).sum() == 0


def test_chunking_does_not_change_the_result(small, monkeypatch):
    V, F, P = small
    monkeypatch.setenv("MESHMARK_COMPILED", "never")  # bezier's numpy fit works in chunks too
    reference = {name: build_operator(name, V, F)(P) for name in SURFACE}
    calls = []
    chunks = so._row_chunks
    counted = lambda *a, **k: calls.append(out := chunks(*a, **k)) or out  # noqa: E731
    monkeypatch.setattr(so, "_row_chunks", counted)
    monkeypatch.setattr(bz, "_row_chunks", counted)
    monkeypatch.setattr(so, "CHUNK_SLOTS", 1000)  # many small chunks
    for name in SURFACE:
        calls.clear()
        H = build_operator(name, V, F)
        h = H(P)
        assert len(calls[-1]) > 20
        if name == "bezier":  # every sum runs over the neighbours in order: padding changes no bit
            np.testing.assert_array_equal(h, reference[name])
        else:
            np.testing.assert_allclose(h, reference[name], rtol=1e-12, atol=0)


@pytest.mark.parametrize(
    "name, options",
    [("quadric", {"form": "cubic"}), ("quadric", {"fit": "exact"}), ("quadric", {"root": "far"}),
     ("quadric", {"min_neighbours": 5}), ("quadric", {"min_incidence": 1.5}),
     ("quadric", {"depth": 0}), ("bezier", {"tolerance": 2.0}),
     ("bezier", {"max_iterations": 0}), ("bezier", {"grid": 5}), ("bezier", {"fit": "exact"}),
     ("bezier", {"ridge": -1.0}), ("bezier", {"ridge": "small"}), ("bezier", {"depth": 0})],
)
def test_bad_options_raise_config_error(small, name, options):
    V, F, _ = small
    with pytest.raises(ConfigError):
        build_operator(name, V, F, **options)


# --- eq 6 and rotation invariance, for every registered operator ----------------------


@pytest.mark.parametrize("name", operator_names())
def test_scale_equivariance_eq6(small, name):
    V, F, P = small
    H = build_operator(name, V, F)
    h = H(P)
    assert np.isfinite(h).all()
    for gamma in (0.01, 3.7, 100.0):
        np.testing.assert_allclose(H(gamma * P) / gamma, h, rtol=1e-9, atol=0)


@pytest.mark.parametrize("name", operator_names())
def test_rotation_invariance(small, name):
    V, F, P = small
    R = _rotation(np.random.default_rng(7))
    h = build_operator(name, V, F)(P)
    h_rotated = build_operator(name, V @ R.T, F)(P @ R.T)
    np.testing.assert_allclose(h_rotated, h, rtol=1e-9, atol=0)


def _independent_vertices(support, n: int, rng: np.random.Generator) -> np.ndarray:
    """Vertices none of which is in another's support."""
    blocked = np.zeros(n, dtype=bool)
    chosen = []
    for i in rng.permutation(n):
        if not blocked[i]:
            chosen.append(i)
            blocked[support.indices[support.indptr[i]:support.indptr[i + 1]]] = True
            blocked[i] = True
    return np.array(chosen)


@pytest.mark.parametrize("name", operator_names())
def test_radial_move_keeps_own_h(small, name):
    """H of a vertex does not read its own r (POA re-reads H at marked vertices)."""
    V, F, P = small
    options = {"root": "centre"} if name == "quadric" else {}
    H = build_operator(name, V, F, **options)
    if not H.local:  # weights over every vertex (heat): POA must refuse it instead
        with pytest.raises(ConfigError, match="reads every vertex"):
            get_scheme("poa", operator=name).prepare(Mesh(V, F))
        return
    h = H(P)
    rng = np.random.default_rng(3)
    moved = _independent_vertices(H.support, V.shape[0], rng)
    assert moved.size > 50
    P2 = P.copy()
    P2[moved] *= 1 + 0.02 * rng.choice([-1.0, 1.0], moved.size)[:, None]
    np.testing.assert_allclose(H(P2)[moved], h[moved], rtol=1e-9, atol=0)


def test_nearest_vertex_root_rarely_depends_on_own_r(small):
    """Default ``root="vertex"``: only a choice between two close roots reads r."""
    V, F, P = small
    H = build_operator("quadric", V, F)
    h = H(P)
    rng = np.random.default_rng(4)
    moved = _independent_vertices(H.support, V.shape[0], rng)
    P2 = P.copy()
    P2[moved] *= 1 + 0.02 * rng.choice([-1.0, 1.0], moved.size)[:, None]
    changed = ~np.isclose(H(P2)[moved], h[moved], rtol=1e-9, atol=0)
    assert changed.mean() < 0.02


# --- exactness -----------------------------------------------------------------------


@pytest.mark.parametrize("fit", ["gradient", "taubin", "algebraic"])
def test_quadric_is_exact_on_a_sphere(fit):
    R = 2.5
    V, F = _icosphere(R)
    H = build_operator("quadric", V, F, fit=fit)
    h = H(V)
    assert H.last_fallbacks == 0
    np.testing.assert_allclose(h, R, rtol=1e-8)


def test_height_form_is_not_exact_on_a_sphere():
    V, F = _icosphere(2.5)
    error = np.abs(build_operator("quadric", V, F, form="height")(V) - 2.5)
    assert error.max() > 1e-6  # a sphere is not a quadratic height field


def test_literal_bezier_lies_inside_a_sphere():
    """The paper's construction: a patch lies in the convex hull of its control points."""
    R = 2.5
    V, F = _icosphere(R)
    H = build_operator("bezier", V, F, fit="control-points")
    h = H(V)
    assert H.last_fallbacks == 0
    assert np.all(h <= R * (1 + 1e-12))
    assert np.abs(h - R).max() < 0.05 * R
    assert np.mean(h < R * (1 - 1e-4)) > 0.9  # biased inward


@pytest.mark.parametrize("projection", ["orthogonal", "central"])
def test_least_squares_bezier_passes_through_a_sphere(projection):
    """r over the directions (central) is constant on a sphere about the centre, so the fit is
    exact; heights along the ray (orthogonal) leave the sphere's quartic terms out."""
    R = 2.5
    V, F = _icosphere(R)
    H = build_operator("bezier", V, F, projection=projection)
    h = H(V)
    assert H.last_fallbacks == 0
    if projection == "central":
        assert np.abs(h - R).max() < 1e-12 * R
    else:
        assert 1e-6 * R < np.abs(h - R).max() < 2e-3 * R  # far closer than the control-point patch
    literal = build_operator("bezier", V, F, fit="control-points")(V)
    assert np.abs(h - R).mean() < 0.05 * np.abs(literal - R).mean()


def _balanced(name: str, **params) -> tuple[bool, float, float]:
    """Whether eq 14's ``d_r`` on a shipped mesh meets SPOA's eq 19 (a sign balance within
    50 ± 3 %, |mean / rms| within 0.05), and the two numbers."""
    from meshmark.frame import canonical_frame

    mesh = data.load(name)
    points = mesh.vertices - canonical_frame(mesh.vertices, mesh.faces).centre
    d = np.linalg.norm(points, axis=1) - build_operator("bezier", mesh.vertices, mesh.faces, **params)(points)
    share, bias = float(np.mean(d > 0)), float(d.mean() / np.sqrt(np.mean(d * d)))
    return abs(share - 0.5) <= 0.03 and abs(bias) <= 0.05, share, bias


@pytest.mark.parametrize("name", ["foot", "bunny"])
def test_least_squares_bezier_is_unbiased_where_the_literal_patch_is_not(name):
    """The default fit balances d_r on the Foot and the Bunny; the literal patch does not."""
    for fit, balanced in (("least-squares", True), ("control-points", False)):
        result = _balanced(name, fit=fit)
        assert result[0] == balanced, (fit, result)


def test_the_central_projection_balances_the_small_bunny_where_heights_along_the_ray_do_not():
    for projection, balanced in (("central", True), ("orthogonal", False)):
        result = _balanced("bunny-small", projection=projection)
        assert result[0] == balanced, (projection, result)


@pytest.mark.parametrize("fit, projection", [("least-squares", "orthogonal"), ("least-squares", "central"),
                                             ("control-points", "orthogonal")])
def test_linearised_bezier_reproduces_h_and_stays_close_for_small_moves(small, fit, projection):
    from meshmark.operators import LinearisedOperator

    V, F, P = small
    H = build_operator("bezier", V, F, fit=fit, projection=projection)
    h = H(P)
    lin = H.linearised(P)
    assert isinstance(lin, LinearisedOperator) and lin.radial_weights_t is not None
    r = np.linalg.norm(P, axis=1)
    np.testing.assert_allclose(lin.with_radii(None, r), h, rtol=1e-9, atol=0)
    assert lin.W.indptr[-1] > 10 * V.shape[0]  # a patch reads many neighbours
    rng = np.random.default_rng(0)
    for size in (1e-6, 1e-4):
        step = size * r * rng.normal(size=r.size)
        exact = H(P * ((r + step) / r)[:, None])
        error = np.abs(lin.with_radii(None, r + step) - exact)
        response = np.abs(exact - h)  # what the moves did to H
        if projection == "central":
            # radial moves leave every direction, so every weight, as it was: exact to rounding
            assert error.max() < 1e-12 * r.max() < 1e-3 * np.median(response)
        else:
            # the fixed weights miss how the moved neighbours shift in the plane of the ray (a
            # first-order effect), a small share of the move itself
            assert np.percentile(error, 99) < 0.3 * np.percentile(response, 99)
            assert np.median(error) < 0.1 * np.median(response)


@pytest.mark.parametrize("projection", bz.BEZIER_PROJECTIONS)
@pytest.mark.parametrize("mode", ["never", "always"])
def test_bezier_values_of_a_round_are_the_linearisations(small, mode, projection, monkeypatch):
    """The embedding reads H at the moved vertices from the patches; it is what the weights found
    there give (to rounding), the vertices that fall back are the same, and the weights kept from
    that fit are the ones that fitting again finds."""
    if mode == "always":
        pytest.importorskip("numba")
    monkeypatch.setenv("MESHMARK_COMPILED", mode)
    V, F, P = small
    H = build_operator("bezier", V, F, projection=projection)
    values = H.linearised_values(P)
    fitted = H.last_fitted.copy()
    lin = H.linearised(P)
    assert np.array_equal(fitted, H.last_fitted) and H.last_fallbacks < V.shape[0] // 20
    np.testing.assert_allclose(values, lin.with_radii(None, np.linalg.norm(P, axis=1)), rtol=1e-12, atol=0)
    # from the same fit, the weights that finding them anew gives, bit for bit
    _, later = H.values_then_linearised(P)
    kept = later()
    assert np.array_equal(fitted, H.last_fitted)
    for part in ("indptr", "indices", "data"):
        np.testing.assert_array_equal(getattr(kept.W, part), getattr(lin.W, part))


@pytest.mark.parametrize("projection", bz.BEZIER_PROJECTIONS)
def test_compiled_and_numpy_bezier_agree(small, projection, monkeypatch):
    """The embedding weights are the same bits; H from the compiled search differs in the last bits
    (the neighbours are summed in another order)."""
    pytest.importorskip("numba")
    V, F, P = small
    out = {}
    for mode in ("never", "always"):
        monkeypatch.setenv("MESHMARK_COMPILED", mode)
        H = build_operator("bezier", V, F, projection=projection)
        out[mode] = H(P), H.linearised(P).W, H.support
    (h0, W0, S0), (h1, W1, S1) = out["never"], out["always"]
    assert (S0 != S1).nnz == 0
    np.testing.assert_array_equal(W0.indptr, W1.indptr)
    np.testing.assert_array_equal(W0.indices, W1.indices)
    np.testing.assert_array_equal(W0.data, W1.data)
    np.testing.assert_allclose(h1, h0, rtol=1e-9, atol=0)


def test_spoa_with_bezier_reads_the_marked_mesh_as_detection_does(small_bunny):
    """The embedding linearises eq 14 anew each round, so the ratio it reports is what the exact
    operator reads on the marked mesh."""
    scheme = get_scheme("spoa", operator="bezier")
    key = "bezier-embedding-key-1"
    marked, report = scheme.embed(small_bunny, key)
    fresh = get_scheme("spoa", operator="bezier")
    detected = float(fresh.ratios(fresh.prepare(marked), [key])[0])
    unmarked = float(fresh.ratios(fresh.prepare(small_bunny), [key])[0])
    assert report.ratio < 0.02 and unmarked > 0.15
    assert detected == pytest.approx(report.ratio, abs=2e-3)


@pytest.mark.parametrize("mode", ["never", "always"])
def test_spoa_with_bezier_fits_the_patches_once_per_round(small_bunny, mode, monkeypatch):
    """Each round reads H at its moved vertices; the weights found in the same fit serve the next
    round, so the patches are fitted once on the original and once per round, and the marked mesh
    is, bit for bit, the one that fitting the weights again would give."""
    if mode == "always":
        pytest.importorskip("numba")
        import meshmark.compiled.bezier as kernels
    monkeypatch.setenv("MESHMARK_COMPILED", mode)
    kept = bz.BezierOperator.values_then_linearised
    with monkeypatch.context() as patched:  # the weights fitted again for each further round
        patched.setattr(bz.BezierOperator, "values_then_linearised",
                        lambda self, P: (kept(self, P)[0], lambda: self.linearised(P)))
        reference, _ = get_scheme("spoa", operator="bezier").embed(small_bunny, "a")
    calls = {"linearised": 0, "rounds": 0, "fits": 0}

    def counting(owner, name, key):
        original = getattr(owner, name)

        def spy(*args, **kwargs):
            calls[key] += 1
            return original(*args, **kwargs)

        monkeypatch.setattr(owner, name, spy)

    counting(bz.BezierOperator, "linearised", "linearised")
    counting(bz.BezierOperator, "values_then_linearised", "rounds")
    if mode == "always":
        counting(kernels, "patch_csr", "fits")
    else:
        counting(bz.BezierOperator, "_patches", "fits")
    marked, report = get_scheme("spoa", operator="bezier").embed(small_bunny, "a")
    assert report.converged and calls["rounds"] >= 2, calls  # two rounds at least
    assert calls["linearised"] == 1  # the original's weights
    assert calls["fits"] == 1 + calls["rounds"], calls
    np.testing.assert_array_equal(marked.vertices, reference.vertices)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_quadric_recovers_a_random_quadric_patch(seed):
    V, F = _random_quadric_patch(np.random.default_rng(seed))
    r = np.linalg.norm(V, axis=1)
    H = build_operator("quadric", V, F)
    h = H(V)
    interior = _interior(25, 2)
    assert H.last_fitted[interior].mean() > 0.95
    np.testing.assert_allclose(h[H.last_fitted], r[H.last_fitted], rtol=1e-7)
    # the z terms matter: the height-field form misses this quadric
    h_height = build_operator("quadric", V, F, form="height")(V)
    assert np.abs(h_height - r)[interior].max() > 100 * np.abs(h - r)[interior].max()


def test_random_ellipsoid_is_recovered():
    rng = np.random.default_rng(5)
    V, F = _icosphere(1.0)
    V = (V * [3.0, 2.0, 1.2]) @ _rotation(rng).T + [0.3, -0.2, 0.1]
    H = build_operator("quadric", V, F)
    h = H(V)
    fitted = H.last_fitted
    assert fitted.mean() > 0.95
    np.testing.assert_allclose(h[fitted], np.linalg.norm(V, axis=1)[fitted], rtol=1e-7)


@pytest.mark.parametrize("name, params", [("quadric", {}), ("bezier", {}),
                                          ("bezier", {"projection": "central"})])
def test_exact_on_a_plane(name, params):
    """A plane is a quadric and a Bezier patch of coplanar control points is planar; r over the
    directions from the centre (the central projection) is not, r = d / cos, but comes within a
    few millionths over a field of view of ±14°."""
    n = 20
    g = np.linspace(-1.0, 1.0, n)
    X, Y = np.meshgrid(g, g, indexing="ij")
    V = np.c_[X.ravel(), Y.ravel(), np.full(n * n, 4.0)]
    V[:, :2] += np.random.default_rng(0).normal(scale=0.01, size=(n * n, 2))  # irregular
    V = V @ _rotation(np.random.default_rng(1)).T
    H = build_operator(name, V, _grid_faces(n), **params)
    h = H(V)
    assert H.last_fitted[_interior(n, 3)].all()
    np.testing.assert_allclose(h[H.last_fitted], np.linalg.norm(V, axis=1)[H.last_fitted],
                               rtol=1e-5 if params else 1e-10)


# --- degenerate neighbourhoods and fallbacks -----------------------------------------


@pytest.mark.parametrize("name", SURFACE)
def test_vertex_without_neighbours_gets_nan(name):
    V, F = _icosphere(1.0)
    V = np.vstack([V, [[0.1, 0.2, 0.3]]])  # referenced by no face
    H = build_operator(name, V, F)
    h = H(V)
    assert np.isnan(h[-1]) and not H.valid[-1]
    assert np.isfinite(h[:-1]).all()
    assert H.last_fallbacks == 0  # an invalid vertex is not a fallback


def test_bezier_with_fewer_than_16_neighbours_falls_back():
    ico = trimesh.creation.icosahedron()  # 12 vertices: 11 within any depth
    V, F = np.asarray(ico.vertices) * 2.0, np.asarray(ico.faces)
    H = build_operator("bezier", V, F)
    h = H(V)
    assert H.n_fit_candidates == 0 and H.last_fallbacks == V.shape[0]
    np.testing.assert_array_equal(h, MeanOperator(V, F)(V))


@pytest.mark.parametrize("name", SURFACE)
def test_fallbacks_are_the_mean_and_rare_on_the_bunny(small, name):
    V, F, P = small
    H = build_operator(name, V, F)
    h = H(P)
    fallback = H.valid & ~H.last_fitted
    assert fallback.sum() == H.last_fallbacks
    np.testing.assert_array_equal(h[fallback], MeanOperator(V, F)(P)[fallback])
    assert H.last_fallbacks / H.valid.sum() < (0.15 if name == "quadric" else 0.1)
    # where the fit succeeded it is a genuinely different prediction from eq 11
    assert np.mean(h[H.last_fitted] != MeanOperator(V, F)(P)[H.last_fitted]) > 0.99


def test_bernstein_polynomials_eq13():
    """Eq 13 with τ^l (as printed, τ^k): partition of unity, symmetry, derivative."""
    tau = np.linspace(0.0, 1.0, 11)
    value, slope = bz._bernstein3(tau)
    for l in range(4):
        np.testing.assert_allclose(value[:, l], math.comb(3, l) * tau**l * (1 - tau) ** (3 - l))
    np.testing.assert_allclose(value.sum(axis=1), 1.0)
    np.testing.assert_allclose(value[::-1, ::-1], value, atol=1e-15)
    h = 1e-6
    numeric = (bz._bernstein3(tau + h)[0] - bz._bernstein3(tau - h)[0]) / (2 * h)
    np.testing.assert_allclose(slope, numeric, atol=1e-8)


# --- heat (beyond the paper): resolution-independent d_r ----------------------------------


def test_cotangent_laplacian_is_exact_on_a_plane_and_symmetric():
    from meshmark.geometry import cotangent_laplacian

    sphere = trimesh.creation.icosphere(subdivisions=3)
    L = cotangent_laplacian(np.asarray(sphere.vertices), np.asarray(sphere.faces))
    assert abs(L - L.T).max() < 1e-12 and np.allclose(L @ np.ones(L.shape[0]), 0)
    grid = trimesh.creation.box().subdivide().subdivide()  # a linear function on a plane: L f = 0 inside
    V, F = np.asarray(grid.vertices), np.asarray(grid.faces)
    L = cotangent_laplacian(V, F)
    inside = np.all(np.abs(V[:, :2]) < 0.49, axis=1) & (V[:, 2] > 0.49)  # interior of the top face
    assert inside.sum() > 5
    np.testing.assert_allclose((L @ (2.0 * V[:, 0] + V[:, 1]))[inside], 0, atol=1e-12)


def test_heat_detail_of_survivors_holds_under_decimation():
    from scipy.spatial import cKDTree

    import attacks
    from meshmark.frame import canonical_frame

    mesh = data.load("bunny")
    frame = canonical_frame(mesh.vertices, mesh.faces, kind="area")

    def details(m, name, **options):
        op = build_operator(name, m.vertices, m.faces, **options)
        r, _ = frame.polar(m.vertices)
        return r - op.with_radii(m.vertices - frame.centre, r)

    decimated, _ = attacks.apply_attack(mesh, "simplify", 0.7, seed=0)
    _, match = cKDTree(mesh.vertices).query(decimated.vertices)
    for name, options, low, high in (("mean", {}, 0.0, 0.6), ("heat", {"scale": 0.01}, 0.95, 1.0)):
        before, after = details(mesh, name, **options)[match], details(decimated, name, **options)
        correlation = np.corrcoef(before, after)[0, 1]
        assert low < correlation < high, (name, correlation)


def _readings(scheme, mesh, marked, key):
    """``d_r`` of the original and of the marked mesh, both in the original's frame and operator,
    the original's interval membership and the key's labels."""
    op = scheme._operator(mesh)
    frame = scheme._frame(mesh.vertices, mesh.faces, "x")
    r0, theta = frame.polar(mesh.vertices)
    d0 = r0 - op.with_radii(None, r0)
    r1, _ = frame.polar(marked.vertices)
    d1 = r1 - op.with_radii(None, r1)
    starts, w = scheme.intervals(key)
    return d0, d1, r0, scheme._membership(theta, d0, op.valid, starts, w), w


def test_heat_operator_checks_its_options_and_scale_embedding_uses_it(small_bunny):
    with pytest.raises(ConfigError, match="scale must be a number"):
        build_operator("heat", small_bunny.vertices, small_bunny.faces, scale=0)
    scheme = get_scheme("spoa-robust", operator="heat", strength=0.5, refresh=0, statistic="tail")
    marked, report = scheme.embed(small_bunny, "heat-embedding-key")
    d0, d1, r0, member, w = _readings(scheme, small_bunny, marked, "heat-embedding-key")
    inside = member >= 0
    side = inside & (w[np.where(inside, member, 0)] * d0 > 0)
    np.testing.assert_allclose(d1[side], 0.5 * d0[side], rtol=1e-6, atol=1e-9 * r0.max())  # the solve holds
    unmarked = scheme.ratios(scheme.prepare(small_bunny), ["heat-embedding-key"])[0]
    assert report.ratio < 0.8 * unmarked  # a half-shrunk side: fewer members beyond b·σ


def test_refresh_flattens_against_the_marked_meshs_own_heat_operator(small_bunny):
    key = "heat-refresh-key-01"
    ratios = {}
    for refresh in (0, 2):
        scheme = get_scheme("spoa-robust", operator="heat", operator_params={"scale": 0.004}, strength=1.0,
                            refresh=refresh, statistic="tail", t_deg=0.7, eps_deg=0.7)
        marked, report = scheme.embed(small_bunny, key)
        read = get_scheme("spoa-robust", operator="heat", operator_params={"scale": 0.004}, refresh=refresh,
                          statistic="tail", t_deg=0.7, eps_deg=0.7)
        ratios[refresh] = float(read.ratios(read.prepare(marked), [key])[0])  # as detection reads it
        assert report.iterations == 1 + refresh
        if refresh:
            assert report.ratio == pytest.approx(ratios[refresh], abs=1e-12)  # the report reads the same
    # the weights moved with the vertices: without refresh the mark reads weaker than with it
    assert ratios[2] < 0.7 * ratios[0]


@pytest.mark.parametrize("params, message", [
    ({"refresh": -1}, r"refresh = -1 is out of range; valid: an integer in \[0, 10\]"),
    ({"refresh": 1.5}, r"refresh = 1.5 is not a whole number; valid: an integer in \[0, 10\]"),
    ({"refresh": True}, r"refresh = true is true/false, not an integer; valid: an integer in \[0, 10\]"),
    ({"refresh": 1, "embedding": "cut"}, "refresh applies only"),
])
def test_refresh_is_checked(params, message):
    with pytest.raises(ConfigError, match=message):
        get_scheme("spoa-robust", **params)


def test_refresh_spends_no_more_than_the_snr_target(small_bunny):
    key = "heat-refresh-key-02"
    options = {"operator": "heat", "operator_params": {"scale": 0.004}, "t_deg": 0.7, "eps_deg": 0.7}
    _, flat = get_scheme("spoa-robust", strength=1.0, refresh=0, **options).embed(small_bunny, key)
    target = flat.snr_db - 1.0  # room for part of the corrections only
    _, report = get_scheme("spoa-robust", snr_db=target, refresh=3, **options).embed(small_bunny, key)
    assert report.details["strength"] == 1.0  # the first flattening fits the target
    assert 1 <= report.details["refresh_corrections"] <= 3
    assert report.snr_db == pytest.approx(target, abs=1e-6)  # the last correction was cut to the budget


def _mesh_snr_scheme(**params):
    params = {"refresh": 0, "t_deg": 0.7, "eps_deg": 0.7, **params}  # the settings these tests were made for
    return get_scheme("spoa-robust", operator="heat", operator_params={"scale": 0.004}, snr_db="spoa-mesh",
                      **params)


@pytest.fixture
def fresh_bunny(small_bunny, monkeypatch):
    """The small Bunny as a new mesh object (the ``spoa-mesh`` calibration is kept per mesh), with
    four reference keys instead of sixteen, to keep the tests short."""
    from meshmark.schemes import spoa_robust

    monkeypatch.setattr(spoa_robust, "MESH_SNR_KEYS", 4)
    return Mesh(small_bunny.vertices, small_bunny.faces, "bunny-small")


# the budget ends inside the corrections
@pytest.mark.parametrize("refresh, top", [(2, 1.0)])
def test_spoa_mesh_marks_every_key_alike_at_the_faithful_mean_snr(fresh_bunny, refresh, top):
    scheme = _mesh_snr_scheme(refresh=refresh)
    references = [f"spoa-mesh-reference-{i}" for i in range(4)]
    reports = [scheme.embed(fresh_bunny, key)[1] for key in references]
    faithful = np.mean([get_scheme("spoa").embed(fresh_bunny, key)[1].snr_db for key in references])
    amounts = {report.details["amount"] for report in reports}
    assert len(amounts) == 1  # one amount of marking for every key
    amount = amounts.pop()
    # the budget is spent, so the mean SNR is the faithful mean
    assert (0 < amount < top) if not refresh else (top < amount < top + refresh)
    assert np.mean([report.snr_db for report in reports]) == pytest.approx(faithful, abs=1e-6)
    assert len({round(report.snr_db, 6) for report in reports}) == 4  # each key's own cost
    for report in reports:
        assert report.details["snr_target_db"] == pytest.approx(faithful, abs=1e-9)
        assert report.details["strength"] == min(amount, top)
        assert report.details["refresh_corrections"] == max(0, math.ceil(amount - top))
    # a key outside the references gets the same marking, at its own SNR
    _, other = scheme.embed(fresh_bunny, "another-key")
    assert other.details["amount"] == amount and other.details["strength"] == min(amount, top)


def test_spoa_mesh_keeps_the_budget_that_the_whole_marking_does_not_need(fresh_bunny):
    # the heat operator flattens a side for less than the faithful SNR
    scheme = _mesh_snr_scheme()
    _, report = scheme.embed(fresh_bunny, "spoa-mesh-key-01")
    assert report.details["amount"] == 1.0 and report.details["strength"] == 1.0
    _, per_key = get_scheme("spoa-robust", operator="heat", operator_params={"scale": 0.004}, refresh=0,
                            t_deg=0.7, eps_deg=0.7).embed(fresh_bunny, "spoa-mesh-key-01")
    assert per_key.details["strength"] == 1.0  # the per-key match is capped the same way
    assert report.snr_db == pytest.approx(per_key.snr_db, abs=1e-9)


def test_spoa_mesh_is_calibrated_once_per_mesh_and_setting(fresh_bunny, monkeypatch):
    from meshmark.schemes.spoa_robust import SpoaRobust

    calls = []
    faithful = SpoaRobust._faithful_snr
    monkeypatch.setattr(SpoaRobust, "_faithful_snr", lambda self, mesh, key: calls.append(key) or
                        faithful(self, mesh, key))
    _mesh_snr_scheme(refresh=1).embed(fresh_bunny, "k1")
    assert len(calls) == 4
    _mesh_snr_scheme(refresh=1).embed(fresh_bunny, "k2")  # a new scheme object, as a sweep's task makes
    assert len(calls) == 4
    _mesh_snr_scheme(refresh=2).embed(fresh_bunny, "k1")  # another setting
    assert len(calls) == 8
    # detection-only parameters do not change the marking: the calibration is shared
    _, tail = _mesh_snr_scheme(refresh=2, b=0.5).embed(fresh_bunny, "k1")
    _, tail_mean = _mesh_snr_scheme(refresh=2, statistic="tail-mean").embed(fresh_bunny, "k1")
    assert len(calls) == 8
    assert tail.details["amount"] == tail_mean.details["amount"]
    _mesh_snr_scheme(refresh=2, t_deg=0.6).embed(fresh_bunny, "k1")  # the intervals change the marking
    assert len(calls) == 12


def test_spoa_mesh_margin_aims_the_reference_keys_above_the_faithful_mean(fresh_bunny):
    references = [f"spoa-mesh-reference-{i}" for i in range(4)]
    faithful = np.array([get_scheme("spoa").embed(fresh_bunny, key)[1].snr_db for key in references])
    plain = [_mesh_snr_scheme(refresh=2).embed(fresh_bunny, key)[1] for key in references]
    assert "snr_margin_db" not in _mesh_snr_scheme(refresh=2, snr_margin_db=0).params  # as without
    assert _mesh_snr_scheme(refresh=2, snr_margin_db=0).embed(fresh_bunny, "k")[1].details["amount"] == \
        plain[0].details["amount"]
    fixed = [_mesh_snr_scheme(refresh=2, snr_margin_db=0.5).embed(fresh_bunny, key)[1] for key in references]
    assert np.mean([r.snr_db for r in fixed]) == pytest.approx(faithful.mean() + 0.5, abs=1e-6)
    assert fixed[0].details["snr_margin_db"] == 0.5
    assert fixed[0].details["amount"] < plain[0].details["amount"]
    auto_scheme = _mesh_snr_scheme(refresh=2, snr_margin_db="auto")
    auto = [auto_scheme.embed(fresh_bunny, key)[1] for key in references]
    difference = np.array([r.snr_db for r in plain]) - faithful
    expected = 2.0 * np.std(difference, ddof=1) / 2.0  # two standard errors of a mean of 4
    assert auto[0].details["snr_margin_db"] == pytest.approx(expected, rel=1e-6) and expected > 0.05
    assert np.mean([r.snr_db for r in auto]) == pytest.approx(faithful.mean() + expected, abs=1e-6)
    assert auto[0].details["snr_target_db"] == pytest.approx(faithful.mean() + expected, abs=1e-9)


@pytest.mark.parametrize(("params", "message"), [
    ({"snr_db": "spoa", "snr_margin_db": 0.3}, "applies only to snr_db='spoa-mesh'"),
    ({"snr_db": "spoa-mesh", "snr_margin_db": -0.1}, r"valid: a number in \[0, 10\] \(dB\), or 'auto'"),
    ({"snr_db": "spoa-mesh", "snr_margin_db": "big"}, r"snr_margin_db = 'big' is text, not a number"),
    ({"snr_db": "spoa-mesh", "snr_margin_db": True}, r"snr_margin_db = true is true/false, not a number"),
])
def test_spoa_mesh_margin_is_checked(params, message):
    with pytest.raises(ConfigError, match=message):
        get_scheme("spoa-robust", **params)


def test_spoa_mesh_is_checked():
    with pytest.raises(ConfigError, match="snr_db applies only"):
        get_scheme("spoa-robust", embedding="cut", snr_db="spoa-mesh")
    with pytest.raises(ConfigError, match="'spoa' or 'spoa-mesh'"):
        get_scheme("spoa-robust", snr_db="spoa-median")


# --- cotan (beyond the paper): the explicit step, sparse ------------------------------------


def test_cotan_is_one_explicit_heat_step_of_the_cotangent_laplacian(small):
    from meshmark.geometry import cotangent_laplacian, vertex_areas

    V, F, P = small
    op = build_operator("cotan", V, F, scale=0.003)
    L, mass = cotangent_laplacian(V, F), vertex_areas(V, F)
    tau = (0.003 * math.sqrt(mass.sum())) ** 2
    r = np.linalg.norm(P, axis=1)
    expected = r - tau * (L @ r) / mass  # H = r − τ M⁻¹ L r
    np.testing.assert_allclose(op(P), expected, rtol=0, atol=1e-12 * r.max())
    np.testing.assert_allclose(op.radial_weights_t.T @ r, expected, rtol=0, atol=1e-12 * r.max())
    assert op.describe() == {"operator": "cotan", "scale": 0.003, "tau": pytest.approx(tau)}


def test_cotan_solve_side_is_the_generic_sparse_solve(small):
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    V, F, P = small
    op = build_operator("cotan", V, F)
    side = np.sort(np.random.default_rng(5).choice(V.shape[0], V.shape[0] // 3, replace=False))
    change = np.random.default_rng(6).normal(size=side.size)
    W = op.radial_weights_t.T.tocsr()
    generic = spsolve((sp.identity(side.size, format="csr") - W[side][:, side]).tocsc(), change)
    np.testing.assert_allclose(op.solve_side(side, change), generic, rtol=1e-8,
                               atol=1e-10 * abs(generic).max())


def test_cotan_scale_embedding_shrinks_the_side_as_asked(small_bunny):
    scheme = get_scheme("spoa-robust", operator="cotan", strength=0.5, refresh=0)
    marked, report = scheme.embed(small_bunny, "cotan-embedding-key")
    d0, d1, r0, member, w = _readings(scheme, small_bunny, marked, "cotan-embedding-key")
    inside = member >= 0
    side = inside & (w[np.where(inside, member, 0)] * d0 > 0)
    assert side.sum() > 100
    # read with the original's operator, one solve is exact (the marked mesh's own weights differ:
    # what refresh corrects)
    np.testing.assert_allclose(d1[side], 0.5 * d0[side], rtol=1e-6, atol=1e-9 * r0.max())
    marked_reading = scheme.ratios(scheme.prepare(marked), ["cotan-embedding-key"])[0]
    assert marked_reading < scheme.ratios(scheme.prepare(small_bunny), ["cotan-embedding-key"])[0]


def test_cotan_noise_gain_is_the_spread_that_noise_in_r_gives_d_r(small):
    V, F, P = small
    op = build_operator("cotan", V, F)
    W = op.radial_weights_t.T.toarray()
    rows = np.linalg.norm(np.eye(W.shape[0]) - W, axis=1)  # d_r = (I − W) r
    valid = op.valid
    np.testing.assert_allclose(op.noise_gain[valid], rows[valid], rtol=1e-10)
    assert np.isnan(op.noise_gain[~valid]).all()
    # and by sampling: unit noise in r spreads each d_r by its gain
    rng = np.random.default_rng(3)
    noise = rng.normal(size=(4000, V.shape[0]))
    spread = (noise - noise @ W.T).std(axis=0)
    np.testing.assert_allclose(spread[valid], op.noise_gain[valid], rtol=0.08)


def test_cotan_needs_faces_and_a_positive_scale(small):
    V, F, _ = small
    with pytest.raises(ConfigError, match="scale"):
        build_operator("cotan", V, F, scale=0)
    with pytest.raises(Exception, match="no faces"):
        build_operator("cotan", V, np.zeros((0, 3), dtype=np.int64))


def test_edge_pattern_by_packed_sort_equals_the_stable_argsort():
    """The packed sort (key and position in one integer) and the stable argsort it replaces give
    the same edges and corner map; a vertex count too large to pack takes the argsort."""
    from meshmark.geometry import edge_pattern

    faces = data.load("bunny-small").faces
    n = int(faces.max()) + 1
    F = np.asarray(faces, dtype=np.int64)
    first, second = F[:, [1, 2, 0]].ravel(), F[:, [2, 0, 1]].ravel()
    keys = np.minimum(first, second) * n + np.maximum(first, second)
    order = np.argsort(keys, kind="stable")
    new = np.concatenate(([True], keys[order][1:] != keys[order][:-1]))
    corner_edge = np.empty(keys.size, dtype=np.int64)
    corner_edge[order] = np.cumsum(new) - 1
    want = (keys[order][new] // n, keys[order][new] % n, corner_edge)
    for vertex_count in (n, 2**31):  # packed; too large to pack (n² alone needs 63 bits)
        got = edge_pattern(faces.copy(), vertex_count)  # a copy: the cache is keyed by the array
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
