"""POA and SPOA: embedding invariants, blind detection, similarity invariance, test vectors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import apply_similarity, moved_along_rays, random_similarity

import meshmark
from meshmark.errors import ConfigError, DegenerateFrameError, InsufficientVerticesError
from meshmark.keys import key_streams
from meshmark.schemes import get_scheme, scheme_names

SPOA_KEY = "alice-2026-Qx7-spoa"


@pytest.fixture(scope="module")
def spoa_marked(bunny):
    return meshmark.embed(bunny, key=SPOA_KEY, scheme="spoa")


@pytest.fixture(scope="module")
def poa_marked(small_bunny):
    with warnings.catch_warnings():  # a plain key with n_marks on purpose
        warnings.filterwarnings("ignore", "a plain key records no settings")
        return meshmark.embed(small_bunny, key="poa-key-Qx7-0011", scheme="poa", n_marks=150)


def test_registry_names_and_errors():
    assert {"poa", "spoa"} <= set(scheme_names())
    with pytest.raises(ConfigError, match="unknown scheme"):
        get_scheme("nope")
    with pytest.raises(ConfigError, match="t_deg"):
        get_scheme("spoa", t_deg=-1)
    with pytest.raises(ConfigError, match="either power or snr_db"):
        get_scheme("poa", power=0.01, snr_db=60)


def test_spoa_embed_keeps_faces_order_and_moves_radially(bunny, spoa_marked):
    marked, report = spoa_marked
    assert marked.n_vertices == bunny.n_vertices
    assert np.array_equal(marked.faces, bunny.faces)
    assert marked.vertices.dtype == np.float64
    moved_along_rays(bunny.vertices, marked.vertices, report.centre)
    assert report.converged and report.ratio < 0.01
    assert report.iterations >= 2  # one pass is not enough
    assert 45 < report.snr_db < 80


def test_spoa_detects_correct_key_and_rejects_wrong_keys(bunny, spoa_marked):
    marked, _ = spoa_marked
    scheme = get_scheme("spoa")
    prepared = scheme.prepare(marked)
    result = scheme.detect(marked, SPOA_KEY, prepared=prepared)
    assert result.detected and result.score > 10 and result.ratio < 0.02
    wrong = [f"wrong-{i}" for i in range(100)]
    wrong_results = [scheme.detect(marked, k, prepared=prepared, n_reference=64) for k in wrong[:10]]
    assert not any(r.detected for r in wrong_results)
    wrong_ratios = scheme.ratios(prepared, wrong)
    assert wrong_ratios.min() > 0.08  # far from the marked ratio
    original = scheme.detect(bunny, SPOA_KEY)
    assert not original.detected
    assert abs(original.score) < 3.5
    # the unwatermarked ratio is the mesh's own level (0.187 on the Bunny), not G(-b) = 0.274
    assert 0.17 < original.ratio < 0.21


def test_poa_detects_and_rejects(small_bunny, poa_marked):
    marked, report = poa_marked
    assert np.array_equal(marked.faces, small_bunny.faces)
    assert report.details["marks"] == 150
    scheme = get_scheme("poa", n_marks=150)
    res = scheme.detect(marked, "poa-key-Qx7-0011", n_reference=64)
    assert res.detected and res.ratio > 0.9
    assert not scheme.detect(small_bunny, "poa-key-Qx7-0011", n_reference=64).detected
    ratios = scheme.ratios(scheme.prepare(marked), [f"w{i}" for i in range(40)])
    assert abs(ratios.mean() - 0.5) < 0.06 and ratios.max() < 0.75


@pytest.mark.parametrize("scale", [0.01, 1.0, 100.0])
@pytest.mark.parametrize("scheme_name", ["spoa", "poa"])
def test_similarity_invariance(small_bunny, scheme_name, scale):
    params = {"n_marks": 120} if scheme_name == "poa" else {}
    scheme = get_scheme(scheme_name, **params)
    marked, _ = scheme.embed(small_bunny, "inv")
    before = scheme.detect(marked, "inv", n_reference=32)
    rng = np.random.default_rng(int(scale * 100))
    moved = apply_similarity(marked, *random_similarity(rng, scale))
    after = scheme.detect(moved, "inv", n_reference=32)
    assert after.ratio == pytest.approx(before.ratio, abs=1e-12)
    assert after.score == pytest.approx(before.score, rel=1e-9, abs=1e-9)
    # a 180-degree turn that flips the principal axis
    frame = meshmark.canonical_frame(marked.vertices)
    axis = frame.axes[1]
    flip = 2 * np.outer(axis, axis) - np.eye(3)  # rotation by pi about a perpendicular axis
    flipped = scheme.detect(marked.with_vertices(marked.vertices @ flip.T), "inv", n_reference=32)
    assert flipped.ratio == pytest.approx(before.ratio, abs=1e-12)
    assert flipped.score == pytest.approx(before.score, rel=1e-9, abs=1e-9)


def test_both_orientations_are_tried(small_bunny):
    scheme = get_scheme("spoa")
    marked, _ = scheme.embed(small_bunny, "orient")
    both = scheme.ratios_by_orientation(scheme.prepare(marked), ["orient"])[0]
    assert both[0] < 0.05 < both[1]  # embedded in +z; the -z reading looks unmarked
    res = scheme.detect(marked, "orient", n_reference=32)
    assert res.orientation == "+z"


def test_key_test_vector():
    # Pinned: a change here changes every watermark ever embedded.
    positions, labels = key_streams("spoa", "alice-2026")
    assert positions.uniform(3).tolist() == pytest.approx(
        [0.5991622559036451, 0.9570135275535518, 0.39507073991895014], abs=0
    )
    assert labels.signs(8).tolist() == [-1, -1, 1, 1, 1, 1, -1, -1]
    starts, w = get_scheme("spoa").intervals("alice-2026")
    assert starts.size == 103
    assert starts[0] == pytest.approx(0.5991622559036451 * np.radians(2.1), rel=1e-14)
    assert w[:4].tolist() == [-1.0, -1.0, 1.0, 1.0]
    assert key_streams("spoa", 42)[0].uniform(1)[0] == key_streams("spoa", "42")[0].uniform(1)[0]


def test_vectorised_ratios_match_per_interval(small_bunny):
    scheme = get_scheme("spoa")
    prepared = scheme.prepare(small_bunny)
    keys = [f"k{i}" for i in range(12)]
    batch = scheme.ratios_by_orientation(prepared, keys)
    for i, key in enumerate(keys):
        for o in (0, 1):
            assert batch[i, o] == pytest.approx(np.nanmean(scheme.interval_ratios(prepared, key, o)))


def test_direct_count_and_range_counter_give_the_same_ratios(small_bunny, monkeypatch):
    """Few keys are counted member by member, many through the range counter: the same bits."""
    from meshmark.schemes.spoa import DIRECT_COUNT_FACTOR

    monkeypatch.setenv("MESHMARK_COMPILED", "never")  # the numpy paths (the kernel: test_compiled)

    scheme = get_scheme("spoa")
    marked, _ = scheme.embed(small_bunny, "k0")
    keys = ["k0", "k1", "k2"]
    direct_prepared = scheme.prepare(marked)
    direct = scheme.ratios_by_orientation(direct_prepared, keys)
    assert direct_prepared._counter is None  # three keys stay under DIRECT_COUNT_FACTOR
    counted_prepared = scheme.prepare(marked)
    assert counted_prepared.counter is not None  # built first: every call uses it
    counted = scheme.ratios_by_orientation(counted_prepared, keys)
    np.testing.assert_array_equal(direct, counted)
    many = [f"k{i}" for i in range(4 * DIRECT_COUNT_FACTOR)]  # past the factor: the counter is built
    scheme.ratios_by_orientation(direct_prepared, many)
    assert direct_prepared._counter is not None


def test_poa_snr_target(small_bunny):
    scheme = get_scheme("poa", n_marks=100, snr_db=55.0)
    marked, report = scheme.embed(small_bunny, 5)
    assert report.snr_db >= 55.0
    with pytest.raises(ConfigError, match="out of reach"):
        get_scheme("poa", n_marks=100, snr_db=150.0).embed(small_bunny, 5)


def test_too_few_vertices_for_marks(small_bunny):
    with pytest.raises(InsufficientVerticesError, match="marks fit"):
        get_scheme("poa", n_marks=3000).embed(small_bunny, 1)
    tiny = meshmark.Mesh(
        np.random.default_rng(0).normal(size=(40, 3)) * [1, 2, 4],
        np.array([[i, i + 1, i + 2] for i in range(38)]),
    )
    with pytest.raises(InsufficientVerticesError, match="intervals"):
        get_scheme("spoa").embed(tiny, 1)


def test_degenerate_frames_are_reported():
    sphere = meshmark.data.load("sphere")
    with pytest.raises(DegenerateFrameError, match="nearly equal"):
        meshmark.embed(sphere, key="sphere-key-Qx7-01", scheme="spoa")
    rng = np.random.default_rng(1)
    flat = np.c_[rng.normal(size=(100, 2)) * [1, 3], np.zeros(100)]
    with pytest.raises(DegenerateFrameError, match="coplanar"):
        meshmark.canonical_frame(flat)
    line = np.outer(np.arange(50.0), [1, 2, 3])
    with pytest.raises(DegenerateFrameError, match="collinear"):
        meshmark.canonical_frame(line)


def test_isolated_vertices_take_no_part(small_bunny):
    V = np.vstack([small_bunny.vertices, small_bunny.vertices[:5] * 1.01])
    mesh = meshmark.Mesh(V, small_bunny.faces, "with-isolated")
    scheme = get_scheme("spoa")
    marked, report = scheme.embed(mesh, "iso")
    assert report.details["unused_vertices"] == 5
    assert np.array_equal(marked.vertices[-5:], V[-5:])
    assert scheme.detect(marked, "iso", n_reference=32).details["n_unused"] == 5


def test_spoa_robust_is_a_separate_named_option():
    assert get_scheme("spoa").params["frame"] == "vertex"  # the paper's, unchanged
    robust = get_scheme("spoa-robust")
    assert robust.params["frame"] == "area" and robust.name == "spoa-robust"
    # its default: the scale embedding at the faithful SNR, with the cotan operator, t 0.5, ε 0.5,
    # ten corrections and tail-contrast at 0.4 (measured best)
    names = ("embedding", "snr_db", "t_deg", "eps_deg", "operator", "refresh", "statistic", "thresholds")
    assert {k: robust.params[k] for k in names} == {
        "embedding": "scale", "snr_db": "spoa", "t_deg": 0.5, "eps_deg": 0.5, "operator": "cotan",
        "refresh": 10, "statistic": "tail-contrast", "thresholds": (0.4,)}
    assert get_scheme("spoa-robust", statistic="tail-mean").params["thresholds"] == (0.2, 0.3, 0.4, 0.5)
    # with the cut and the vertex frame it is the paper's spoa, parameter for parameter
    extra = {"embedding": "cut", "strength": 0.75, "snr_db": None, "statistic": "tail", "refresh": 0}
    cut = get_scheme("spoa-robust", frame="vertex", embedding="cut")
    assert cut.params == {**get_scheme("spoa").params, **extra}
    # a strength without an SNR target means that strength
    assert get_scheme("spoa-robust", strength=0.5).params["snr_db"] is None


def _sequential_labels(theta_sorted, order, support, angles, bits, n_marks):
    """Appendix A, literally: one angle after the other (reference for the vectorised rule)."""
    pos = np.clip(np.searchsorted(theta_sorted, angles), 1, theta_sorted.size - 1)
    left = (angles - theta_sorted[pos - 1]) <= (theta_sorted[pos] - angles)
    nearest = order[np.where(left, pos - 1, pos)]
    labelled = np.zeros(support.shape[0], dtype=bool)
    marked, marked_bits = [], []
    for v, bit in zip(nearest.tolist(), bits.tolist(), strict=True):
        if labelled[v]:
            continue
        labelled[v] = True
        labelled[support.indices[support.indptr[v]:support.indptr[v + 1]]] = True
        marked.append(v)
        marked_bits.append(bit)
        if len(marked) == n_marks:
            break
    return np.array(marked), np.array(marked_bits)


@pytest.mark.parametrize("n_marks", [50, 300, 800])
def test_poa_vectorised_labelling_equals_appendix_a_loop(small_bunny, n_marks):
    from meshmark.schemes.poa import label_vertices

    scheme = get_scheme("poa", n_marks=n_marks)
    prepared = scheme.prepare(small_bunny)
    for key in ("a", "b", 3):
        angles, bits = scheme.sequence(key)
        for o in (0, 1):
            args = (prepared.theta[o], prepared.order[o], prepared.support, angles, bits, n_marks)
            got, got_bits = label_vertices(*args)
            want, want_bits = _sequential_labels(*args)
            assert np.array_equal(got, want) and np.array_equal(got_bits, want_bits)


def test_unknown_scheme_parameter_is_a_config_error(small_bunny):
    with pytest.raises(ConfigError, match="colour"):
        meshmark.embed(small_bunny, key="a-long-enough-key-2026", scheme="spoa", colour="red")


@pytest.mark.parametrize("n", [1, 7, 8, 9, 100, 5000])
def test_range_counter_matches_brute_force(n):
    from meshmark.schemes.spoa_tails import RangeCounter

    rng = np.random.default_rng(n)
    d = rng.normal(size=n)
    d[rng.random(n) < 0.1] = 0.0  # ties
    counter = RangeCounter(d)
    lo = rng.integers(0, n + 1, 400)
    hi = np.minimum(lo + rng.integers(0, max(n // 3, 2), 400), n)
    q = rng.integers(0, n + 1, 400)
    expected = [int(np.sum(counter.rank[a:b] < k)) for a, b, k in zip(lo, hi, q, strict=True)]
    assert counter.count_below(lo, hi, q).tolist() == expected
    # the ranks order d: rank < searchsorted(values, τ, "left") ⇔ d < τ
    tau = 0.3
    k = np.searchsorted(counter.values, tau, side="left")
    assert counter.count_below(np.array([0]), np.array([n]), np.array([k]))[0] == np.sum(d < tau)


def test_detect_many_equals_detect(spoa_marked):
    spoa = get_scheme("spoa")
    marked, _ = spoa_marked
    keys = [SPOA_KEY, "wrong-key-000001", "wrong-key-000002"]
    many = spoa.detect_many(marked, keys, n_reference=32)
    for key, result in zip(keys, many, strict=True):
        single = spoa.detect(marked, key, n_reference=32)
        assert result.score == pytest.approx(single.score, rel=1e-12, abs=1e-12)
        assert result.ratio == single.ratio and result.orientation == single.orientation
    assert [r.detected for r in many] == [True, False, False]


def test_spoa_embed_report_reads_the_marked_mesh_as_detection_does(bunny, spoa_marked):
    # the report reuses the last embedding round's state; it must equal a fresh prepare
    spoa = get_scheme("spoa")
    marked, report = spoa_marked
    fresh = spoa.interval_ratios(spoa.prepare(marked), SPOA_KEY, 0)
    assert report.details["interval_ratios"] == [None if np.isnan(x) else float(x) for x in fresh]
    assert report.converged


def test_unconverged_embed_report_reads_the_marked_mesh_as_detection_does(bunny):
    # passes run out: the report reads the marked mesh in its own, recomputed frame
    spoa = get_scheme("spoa", max_iterations=3)
    marked, report = spoa.embed(bunny, SPOA_KEY)
    assert not report.converged and report.iterations == 3
    fresh = spoa.interval_ratios(spoa.prepare(marked), SPOA_KEY, 0)
    assert report.details["interval_ratios"] == [None if np.isnan(x) else float(x) for x in fresh]
    assert report.ratio > 0.001  # three passes leave part of the tail


@pytest.mark.parametrize("t_deg", [0.5, 1.4, 7.0])
def test_interval_lookup_equals_searchsorted(t_deg):
    spoa = get_scheme("spoa", t_deg=t_deg, eps_deg=t_deg / 2)
    rng = np.random.default_rng(1)
    for k in range(50):
        starts, _ = spoa.intervals(f"key-{k}")
        theta = np.concatenate(
            [rng.uniform(0, np.pi, 2000), starts, starts + spoa.t, np.nextafter(starts, -1), [0.0, np.pi]]
        )
        expected = np.searchsorted(starts, theta, side="right") - 1
        assert np.array_equal(spoa._interval_lookup(starts, theta), expected)


def test_spoa_robust_scale_embedding_shrinks_the_labelled_side(small_bunny):
    key = "scale-embedding-key"
    # the ring-1 mean's weights do not move with the vertices: one solve is exact
    exact = {"operator": "mean", "refresh": 0, "statistic": "tail"}
    scheme = get_scheme("spoa-robust", embedding="scale", strength=0.6, **exact)
    marked, report = scheme.embed(small_bunny, key)
    assert np.array_equal(marked.faces, small_bunny.faces)
    # in the original frame, every vertex of the labelled side keeps 40 % of its d_r, the rest 100 %
    frame = scheme._frame(small_bunny.vertices, small_bunny.faces, "x")
    op = scheme._operator(small_bunny)
    r0, theta = frame.polar(small_bunny.vertices)
    d0 = r0 - op(small_bunny.vertices - frame.centre)
    r1, _ = frame.polar(marked.vertices)
    d1 = r1 - op(marked.vertices - frame.centre)
    starts, w = scheme.intervals(key)
    member = scheme._membership(theta, d0, op.valid, starts, w)
    inside = member >= 0
    side = inside & (w[np.where(inside, member, 0)] * d0 > 0)
    assert side.sum() > 100
    assert np.allclose(d1[side], 0.4 * d0[side], rtol=1e-6, atol=1e-12 * r0.max())
    moved = np.linalg.norm(marked.vertices - small_bunny.vertices, axis=1) > 0
    assert np.array_equal(moved, side)  # only the labelled side moves
    assert scheme.detect(marked, key, n_reference=32).detected
    assert not scheme.detect(small_bunny, key, n_reference=32).detected
    # the SNR target is met exactly (displacement is linear in the strength)
    _, at_target = get_scheme("spoa-robust", embedding="scale", snr_db=52.0, **exact).embed(small_bunny, key)
    assert at_target.snr_db == pytest.approx(52.0, abs=1e-9)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"embedding": "smear"}, "embedding = 'smear' is not a valid choice; valid: one of scale, cut"),
        ({"embedding": "scale", "strength": 0}, "strength"),
        ({"embedding": "cut", "snr_db": 50.0}, "snr_db applies only"),
        ({"statistic": "kurtosis"}, "statistic = 'kurtosis' is not a valid choice; valid: one of tail, "),
    ],
)
def test_spoa_robust_embedding_options_are_checked(params, message):
    with pytest.raises(ConfigError, match=message):
        get_scheme("spoa-robust", **params)


def test_scale_embedding_needs_a_linear_operator(small_bunny):
    scheme = get_scheme("spoa-robust", embedding="scale", operator="median")
    with pytest.raises(ConfigError, match="linear"):
        scheme.embed(small_bunny, "scale-embedding-key")


def test_scale_embedding_can_match_the_faithful_spoa_snr(small_bunny):
    key = "scale-embedding-key"
    _, faithful = get_scheme("spoa").embed(small_bunny, key)
    _, matched = get_scheme("spoa-robust", embedding="scale", snr_db="spoa").embed(small_bunny, key)
    assert matched.snr_db == pytest.approx(faithful.snr_db, abs=1e-9)
    assert matched.details["snr_target_db"] == pytest.approx(faithful.snr_db)
    with pytest.raises(ConfigError, match="snr_db"):
        get_scheme("spoa-robust", embedding="scale", snr_db="paper")


def test_detect_many_keeps_the_other_keys_when_one_finds_nothing(spoa_marked):
    class PartlyBlind(type(get_scheme("spoa"))):
        def ratios_by_orientation(self, prepared, keys):
            out = super().ratios_by_orientation(prepared, keys)
            out[[i for i, k in enumerate(keys) if k == "blind-key-000001"]] = np.nan
            return out

    marked, _ = spoa_marked
    scheme = PartlyBlind()
    many = scheme.detect_many(marked, [SPOA_KEY, "blind-key-000001"], n_reference=32)
    assert many[0].detected and np.isfinite(many[0].score)
    assert np.isnan(many[1].score) and not many[1].detected and np.isnan(many[1].p_value_empirical)
    with pytest.raises(ConfigError, match="nothing to score"):
        scheme.detect(marked, "blind-key-000001", n_reference=32)


def _usable_intervals_by_hand(scheme, mesh, key, flip=False):
    """(label, members' d_r, σ_l, σ_r) of each usable interval, one after the other (eq 17–18)."""
    prepared = scheme.prepare(mesh)
    theta, d = prepared.theta_sorted[int(flip)], prepared.d_sorted[int(flip)]
    starts, w = scheme.intervals(key)
    for start, label in zip(starts, w, strict=True):
        inside = d[(theta >= start) & (theta < start + scheme.t)]
        neg, pos = inside[inside < 0], inside[inside > 0]
        if inside.size < scheme.params["min_interval_vertices"] or neg.size < 2 or pos.size < 2:
            continue
        sigma_l = np.sqrt(np.sum(neg**2) / (neg.size - 1))  # eq 17
        sigma_r = np.sqrt(np.sum(pos**2) / (pos.size - 1))  # eq 18
        yield label, inside, sigma_l, sigma_r


def test_tail_mean_statistic_is_the_mean_of_the_per_threshold_ratios_and_detects(small_bunny):
    thresholds = (0.2, 0.35, 0.5)
    tail_mean = get_scheme("spoa-robust", statistic="tail-mean", thresholds=thresholds)
    assert tail_mean.params["thresholds"] == thresholds and not tail_mean.higher_is_marked
    assert get_scheme("spoa-robust", statistic="tail-mean").params["thresholds"] == (0.2, 0.3, 0.4, 0.5)
    assert "thresholds" not in get_scheme("spoa-robust", statistic="tail").params  # others keep theirs
    key = "tail-mean-key"
    marked, _ = tail_mean.embed(small_bunny, key)
    keys = [key] + [f"another-key-{i:04d}" for i in range(30)]  # past the direct count: the range counter
    prepared = tail_mean.prepare(marked)
    per_threshold = [get_scheme("spoa-robust", b=b, statistic="tail").ratios_by_orientation(prepared, keys)
                     for b in thresholds]
    both = tail_mean.ratios_by_orientation(prepared, keys)
    np.testing.assert_allclose(both, np.mean(per_threshold, axis=0), rtol=1e-12)
    one = tail_mean.ratios_by_orientation(tail_mean.prepare(marked), [key])  # the direct count
    np.testing.assert_allclose(one, both[:1], rtol=1e-12)
    found = tail_mean.detect(marked, key, n_reference=32)
    assert found.detected and found.ratio == pytest.approx(both[0].min())
    assert not tail_mean.detect(small_bunny, key, n_reference=32).detected
    wrong = tail_mean.detect_many(marked, [f"wrong-key-{i:04d}" for i in range(20)], n_reference=32)
    assert not any(r.detected for r in wrong)


def _contrast_by_hand(scheme, mesh, key, flip=False):
    """Mean over thresholds and usable intervals of the labelled tail's share less the opposite
    tail's (eq 26, both sides)."""
    intervals = list(_usable_intervals_by_hand(scheme, mesh, key, flip))
    per_threshold = []
    for b in scheme.params["thresholds"]:
        values = []
        for label, inside, sigma_l, sigma_r in intervals:
            upper, lower = np.sum(inside > b * sigma_l), np.sum(inside < -b * sigma_r)  # eq 26's two tails
            labelled, opposite = (upper, lower) if label > 0 else (lower, upper)
            values.append((labelled - opposite) / inside.size)
        per_threshold.append(np.mean(values))
    return float(np.mean(per_threshold))


@pytest.mark.parametrize("power", [0.5, 1.0])
def test_whiten_reads_the_same_marks_with_each_d_r_over_its_noise_gain(small_bunny, power):
    plain, whitened = get_scheme("spoa-robust", whiten=0), get_scheme("spoa-robust", whiten=power)
    assert "whiten" not in plain.params and whitened.params["whiten"] == power
    assert "whiten" in whitened.detection_only_params
    assert plain.preparation == () and whitened.preparation == ("whiten", power)
    key = "whiten-reading-key"
    marked, _ = plain.embed(small_bunny, key)
    again, _ = whitened.embed(small_bunny, key)
    np.testing.assert_allclose(again.vertices, marked.vertices, rtol=0, atol=1e-12)  # detection only
    # the prepared d_r is the plain one over the marked mesh's noise gain to the power, vertex by vertex
    op = whitened._operator(marked)
    frame = whitened._frame(marked.vertices, marked.faces, marked.name)
    r, theta = frame.polar(marked.vertices)
    d = (r - op(marked.vertices - frame.centre)) / op.noise_gain ** power
    read = whitened.prepare(marked)
    np.testing.assert_allclose(np.sort(read.d_sorted[0]), np.sort(d[op.valid]), rtol=1e-12)
    assert not np.allclose(np.sort(read.d_sorted[0]), np.sort(plain.prepare(marked).d_sorted[0]))
    found = whitened.detect(marked, key, n_reference=32)
    assert found.detected
    assert not whitened.detect(small_bunny, key, n_reference=32).detected
    wrong = whitened.detect_many(marked, [f"wrong-key-{i:04d}" for i in range(20)], n_reference=32)
    assert not any(r.detected for r in wrong)


@pytest.mark.parametrize("params", [{"operator": "mean"}, {"embedding": "cut"}])
def test_whiten_needs_the_scale_embedding_with_cotan(params):
    with pytest.raises(ConfigError, match="whiten applies only to embedding='scale' with operator='cotan'"):
        get_scheme("spoa-robust", whiten=0.5, **params)


def test_tail_contrast_equals_the_per_interval_reading_and_detects(small_bunny):
    contrast = get_scheme("spoa-robust", statistic="tail-contrast", thresholds=(0.2, 0.4))
    assert contrast.params["thresholds"] == (0.2, 0.4) and not contrast.higher_is_marked
    assert get_scheme("spoa-robust", statistic="tail-contrast").params["thresholds"] == (0.4,)
    key = "tail-contrast-key"
    marked, _ = contrast.embed(small_bunny, key)
    keys = [key] + [f"another-key-{i:04d}" for i in range(30)]  # past the direct count: the range counter
    both = contrast.ratios_by_orientation(contrast.prepare(marked), keys)
    for i in (0, 1, 7):
        for flip in (False, True):
            assert both[i, int(flip)] == pytest.approx(_contrast_by_hand(contrast, marked, keys[i], flip),
                                                       rel=1e-9)
    one = contrast.ratios_by_orientation(contrast.prepare(marked), [key])  # the direct count
    np.testing.assert_allclose(one, both[:1], rtol=1e-12)
    # the opposite tail grows on the marked mesh: the contrast falls by more than the labelled tail
    tail_mean = get_scheme("spoa-robust", statistic="tail-mean", thresholds=(0.2, 0.4))
    opposite_marked = tail_mean.ratios_by_orientation(tail_mean.prepare(marked), [key])[0, 0] - both[0, 0]
    original = contrast.prepare(small_bunny)
    opposite_original = (tail_mean.ratios_by_orientation(original, [key])[0, 0]
                         - contrast.ratios_by_orientation(original, [key])[0, 0])
    assert opposite_marked > opposite_original + 0.05
    found = contrast.detect(marked, key, n_reference=32)
    assert found.detected and found.ratio == pytest.approx(both[0].min())
    assert not contrast.detect(small_bunny, key, n_reference=32).detected
    wrong = contrast.detect_many(marked, [f"wrong-key-{i:04d}" for i in range(20)], n_reference=32)
    assert not any(r.detected for r in wrong)


@pytest.mark.parametrize(("params", "message"), [
    ({"statistic": "tail-mean", "thresholds": []}, r"thresholds = \[\] is empty; valid: a list of numbers"),
    ({"statistic": "tail-mean", "thresholds": "0.3"}, "thresholds = '0.3' is text, not a list of numbers"),
    ({"statistic": "tail-mean", "thresholds": [0.3, 0]},
     r"thresholds = 0.3,0 is out of range; valid: a list of numbers, each in \(0, 10\]"),
    ({"statistic": "tail-mean", "thresholds": [0.3, float("nan")]}, r"each in \(0, 10\]"),
    ({"statistic": "tail-contrast", "thresholds": [-0.3]}, r"each in \(0, 10\]"),
    ({"statistic": "tail", "thresholds": [0.3]}, "only to statistic='tail-mean' or 'tail-contrast'"),
    ({"statistic": "spread", "thresholds": [0.3]},
     "statistic = 'spread' is not a valid choice; valid: one of tail, tail-mean, tail-contrast"),
])
def test_tail_mean_thresholds_are_validated(params, message):
    with pytest.raises(ConfigError, match=message):
        get_scheme("spoa-robust", **params)


def test_spoa_robust_says_when_a_mesh_is_small_for_it(small_bunny):
    from meshmark.schemes.spoa_robust import SpoaRobust

    _, small = get_scheme("spoa-robust", refresh=0).embed(small_bunny, "small-mesh-note-key")
    assert small_bunny.n_vertices < SpoaRobust.SMALL_MESH_VERTICES
    assert "spoa gives the stronger mark" in small.details["note"]
    big = small_bunny.with_vertices(small_bunny.vertices)
    scheme = get_scheme("spoa-robust", refresh=0)
    scheme.SMALL_MESH_VERTICES = small_bunny.n_vertices  # as if the mesh were large enough
    assert "note" not in scheme.embed(big, "small-mesh-note-key")[1].details


def test_poa_support_patterns_equal_scipy_and_detection_imports_no_scipy(small_bunny):
    """POA's labelling reads the ring-1 support and the support plus the identity as CSR arrays
    built in numpy: the same arrays as scipy's, and a detection that imports no scipy.sparse
    (0.18 s of a command that reads a plain key with every scheme)."""
    import os
    import subprocess
    import sys

    import scipy.sparse as sp

    from meshmark.operators import build_operator
    from meshmark.schemes.poa import _support_pattern, _with_self

    op = build_operator("mean", small_bunny.vertices, small_bunny.faces)
    support, scipy_support = _support_pattern(op), op.support.tocsr()
    scipy_support.sort_indices()
    plus_identity = (scipy_support + sp.identity(scipy_support.shape[0], format="csr")).tocsr()
    plus_identity.sort_indices()
    for got, want in ((support, scipy_support), (_with_self(support), plus_identity),
                      (_with_self(plus_identity), plus_identity)):  # a diagonal already there: kept once
        assert np.array_equal(got.indptr, want.indptr) and np.array_equal(got.indices, want.indices)
    script = ("import sys, meshmark\n"
              "meshmark.get_scheme('poa').detect(meshmark.data.load('bunny-small'), 'k', n_reference=16)\n"
              "print('scipy.sparse' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", script], capture_output=True, text=True,
                         check=True, env={**os.environ, "MESHMARK_COMPILED": "never"})
    assert out.stdout.strip() == "False"
