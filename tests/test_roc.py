"""ROC statistics (meshmark.roc) against samples with known closed-form answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import erfc, erfinv, ndtr, ndtri

from meshmark.errors import ConfigError
from meshmark.roc import (
    auc,
    eer_confidence_interval,
    empirical_eer,
    gaussian_eer,
    gaussian_roc,
    roc_curve,
    threshold_at_pfa,
)


def exact_gaussian_sample(n: int, mean: float, std: float, seed: int) -> np.ndarray:
    """A sample whose mean and std (ddof=1) are exactly ``mean`` and ``std``."""
    z = np.random.default_rng(seed).normal(size=n)
    z = (z - z.mean()) / z.std(ddof=1)
    return mean + std * z


# ---- roc_curve -------------------------------------------------------------------------------
def test_roc_curve_runs_from_all_alarms_to_all_rejections_and_is_monotone():
    rng = np.random.default_rng(3)
    h1, h0 = rng.normal(1, 1, 300), rng.normal(0, 1, 400)
    t, p_fa, p_fr = roc_curve(h1, h0)
    assert t[0] == -np.inf and np.all(np.diff(t) > 0)
    assert (p_fa[0], p_fr[0]) == (1.0, 0.0) and (p_fa[-1], p_fr[-1]) == (0.0, 1.0)
    assert np.all(np.diff(p_fa) <= 0) and np.all(np.diff(p_fr) >= 0)
    # eq 31/32 at an arbitrary interior threshold, counted directly
    k = len(t) // 3
    assert p_fa[k] == np.mean(h0 > t[k])
    assert p_fr[k] == np.mean(h1 <= t[k])


def test_roc_curve_counts_a_tie_as_rejection_not_as_false_alarm():
    # the score 1.0 occurs in both samples; at T = 1.0 neither tie is "watermarked"
    t, p_fa, p_fr = roc_curve([1.0, 2.0], [0.0, 1.0])
    at = int(np.flatnonzero(t == 1.0)[0])
    assert p_fa[at] == 0.0  # the H0 score 1.0 is not > T
    assert p_fr[at] == 0.5  # the H1 score 1.0 is ≤ T: rejected


# ---- empirical EER ---------------------------------------------------------------------------
def test_empirical_eer_is_zero_for_separated_samples():
    h0 = np.linspace(0.0, 1.0, 50)
    assert empirical_eer(h0 + 1.001, h0) == 0.0
    assert empirical_eer(h0 + 0.5, h0) > 0.0  # overlapping: not zero


@pytest.mark.parametrize("n", [2, 10, 1000])
def test_empirical_eer_of_identical_samples_is_one_half(n):
    x = np.random.default_rng(n).normal(size=n)
    assert empirical_eer(x, x) == pytest.approx(0.5)


def test_empirical_eer_is_interpolated_between_roc_points():
    # h1 = {1, 3}, h0 = {0, 2}: at T = 1: P_fa = 0.5, P_fr = 0.5 exactly
    assert empirical_eer([1.0, 3.0], [0.0, 2.0]) == pytest.approx(0.5)
    # h1 = {2, 3, 4}, h0 = {0, 1, 2.5}: at T = 2: (1/3, 1/3)
    assert empirical_eer([2.0, 3.0, 4.0], [0.0, 1.0, 2.5]) == pytest.approx(1 / 3)


def test_empirical_eer_is_above_one_half_for_reversed_scores():
    assert empirical_eer([0.0, 1.0], [2.0, 3.0]) == 1.0


def test_empirical_eer_matches_the_gaussian_eer_for_large_gaussian_samples():
    d = 2.0
    rng = np.random.default_rng(11)
    h0, h1 = rng.normal(0, 1, 20_000), rng.normal(d, 1, 20_000)
    assert empirical_eer(h1, h0) == pytest.approx(ndtr(-d / 2), abs=0.006)


# ---- Gaussian EER and ROC (eq 33 corrected) ---------------------------------------------------
@pytest.mark.parametrize("d", [0.5, 2.0, 6.0, 12.0])
def test_gaussian_eer_equals_phi_of_minus_half_separation_for_exact_samples(d):
    h0 = exact_gaussian_sample(500, 0.0, 1.0, seed=1)
    h1 = exact_gaussian_sample(700, d, 1.0, seed=2)
    assert gaussian_eer(h1, h0) == pytest.approx(ndtr(-d / 2), rel=1e-10)


def test_gaussian_eer_uses_the_sum_of_the_two_sigmas():
    h0 = exact_gaussian_sample(100, 0.2, 0.01, seed=4)  # SPOA-like null
    h1 = exact_gaussian_sample(100, 0.3, 0.03, seed=5)
    assert gaussian_eer(h1, h0) == pytest.approx(ndtr(-0.1 / 0.04), rel=1e-10)


def test_gaussian_eer_keeps_the_orientation_unless_absolute():
    h0 = exact_gaussian_sample(100, 1.0, 1.0, seed=6)
    h1 = exact_gaussian_sample(100, 0.0, 1.0, seed=7)
    assert gaussian_eer(h1, h0) == pytest.approx(ndtr(0.5), rel=1e-10)
    assert gaussian_eer(h1, h0, absolute=True) == pytest.approx(ndtr(-0.5), rel=1e-10)


def test_gaussian_eer_of_constant_samples():
    assert gaussian_eer([1.0, 1.0], [0.0, 0.0]) == 0.0
    assert gaussian_eer([0.0, 0.0], [0.0, 0.0]) == 0.5


def test_gaussian_roc_is_the_corrected_eq33_and_passes_through_the_eer():
    mu0, s0, mu1, s1 = 0.25, 0.01, 0.05, 0.03
    h0 = exact_gaussian_sample(300, -mu0, s0, seed=8)  # oriented: -D_w
    h1 = exact_gaussian_sample(300, -mu1, s1, seed=9)
    p_fa = np.logspace(-12, -0.5, 40)
    p_fr = gaussian_roc(h1, h0, p_fa)
    # the inverse relation (corrected eq 33): P_fa as a function of P_fr
    m0, m1 = -mu0, -mu1
    # ½[1 − erf(x)] written as ½ erfc(x) to keep the 1e-12 tail accurate
    back = 0.5 * erfc((np.sqrt(2) * s1 * erfinv(2 * p_fr - 1) + m1 - m0) / (np.sqrt(2) * s0))
    ok = (p_fr > 1e-9) & (p_fr < 1 - 1e-9)  # erfinv(2p − 1) loses digits as p → 1
    assert ok.sum() > 10
    np.testing.assert_allclose(back[ok], p_fa[ok], rtol=1e-4)
    eer = gaussian_eer(h1, h0)
    assert gaussian_roc(h1, h0, eer) == pytest.approx(eer, rel=1e-9)


def test_the_papers_eq33_solved_literally_for_equal_errors_gives_one_minus_the_eer():
    m0, s0, m1, s1 = 0.0, 1.0, 1.5, 2.0
    h0 = exact_gaussian_sample(300, m0, s0, seed=10)
    h1 = exact_gaussian_sample(300, m1, s1, seed=11)
    eer = gaussian_eer(h1, h0)
    assert eer == pytest.approx(ndtr(-0.5), rel=1e-12)

    def literal_eq33(p_fr):
        return 0.5 * erfc((np.sqrt(2) * s0 * erfinv(2 * p_fr - 1) + m0 - m1) / (np.sqrt(2) * s1))

    # the literal curve meets the diagonal P_fa = P_fr at 1 - EER, not at the EER
    assert literal_eq33(1 - eer) == pytest.approx(1 - eer, rel=1e-9)
    assert abs(literal_eq33(eer) - eer) > 0.1


def test_gaussian_roc_accepts_scalars_and_rejects_probabilities_outside_zero_one():
    h0, h1 = [0.0, 1.0], [2.0, 3.0]
    assert isinstance(gaussian_roc(h1, h0, 0.1), float)
    with pytest.raises(ConfigError, match="p_fa must lie in"):
        gaussian_roc(h1, h0, [0.1, 1.0])


# ---- AUC -------------------------------------------------------------------------------------
@pytest.mark.parametrize("shift", [0.0, 0.25, 0.5, 0.9])
def test_auc_of_shifted_uniform_samples(shift):
    # U(shift, 1 + shift) vs U(0, 1): P(X > Y) = 1 - (1 - shift)^2 / 2
    rng = np.random.default_rng(int(shift * 100))
    h1, h0 = rng.uniform(shift, 1 + shift, 4000), rng.uniform(0, 1, 4000)
    assert auc(h1, h0) == pytest.approx(1 - (1 - shift) ** 2 / 2, abs=0.01)


def test_auc_counts_ties_as_half_and_equals_pairwise_count():
    h1 = np.array([1.0, 2.0, 2.0, 5.0])
    h0 = np.array([0.0, 2.0, 3.0])
    pairwise = np.mean((h1[:, None] > h0[None, :]) + 0.5 * (h1[:, None] == h0[None, :]))
    assert auc(h1, h0) == pytest.approx(pairwise)
    assert auc(h0, h1) == pytest.approx(1 - pairwise)


# ---- thresholds -------------------------------------------------------------------------------
def test_threshold_at_pfa_empirical_keeps_false_alarms_at_or_below_target():
    rng = np.random.default_rng(12)
    h1, h0 = rng.normal(2, 1, 500), rng.normal(0, 1, 1000)
    for target in (0.5, 0.1, 0.01, 0.0011):
        t, p_fr = threshold_at_pfa(h1, h0, target)
        assert np.mean(h0 > t) <= target
        assert p_fr == np.mean(h1 <= t)
        # the next smaller pooled score would exceed the target: T is the smallest such
        smaller = np.concatenate((h1, h0))
        smaller = smaller[smaller < t]
        if smaller.size:
            assert np.mean(h0 > smaller.max()) > target


def test_threshold_at_pfa_gaussian_uses_the_fit():
    h0 = exact_gaussian_sample(200, 0.0, 1.0, seed=13)
    h1 = exact_gaussian_sample(200, 3.0, 2.0, seed=14)
    t, p_fr = threshold_at_pfa(h1, h0, 1e-3, method="gaussian")
    assert t == pytest.approx(ndtri(1 - 1e-3), rel=1e-10)
    assert p_fr == pytest.approx(ndtr((t - 3.0) / 2.0), rel=1e-10)
    with pytest.raises(ConfigError, match="unknown threshold method"):
        threshold_at_pfa(h1, h0, 1e-3, method="magic")


# ---- confidence interval ------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["binomial", "bootstrap"])
def test_eer_confidence_interval_contains_the_truth_in_a_seeded_simulation(method):
    truth = float(ndtr(-1.0))  # N(0,1) vs N(2,1)
    rng = np.random.default_rng(21)
    n_sim = 80 if method == "binomial" else 30
    hits = 0
    for s in range(n_sim):
        h0, h1 = rng.normal(0, 1, 200), rng.normal(2, 1, 200)
        low, high = eer_confidence_interval(h1, h0, method=method, seed=s, n_bootstrap=200)
        assert low <= empirical_eer(h1, h0) <= high
        hits += low <= truth <= high
    assert hits / n_sim >= 0.85


def test_eer_confidence_interval_of_separated_samples_is_the_zero_count_bound():
    h1, h0 = np.arange(100.0, 200.0), np.arange(100.0)
    low, high = eer_confidence_interval(h1, h0, level=0.95)
    assert low == 0.0
    assert high == pytest.approx(1 - 0.025 ** (1 / 200))
    narrower = eer_confidence_interval(h1, h0, level=0.5)[1]
    assert narrower < high


def test_eer_confidence_interval_rejects_bad_options():
    with pytest.raises(ConfigError, match="level must be in"):
        eer_confidence_interval([1.0, 2.0], [0.0, 1.0], level=1.5)
    with pytest.raises(ConfigError, match="unknown EER interval method"):
        eer_confidence_interval([1.0, 2.0], [0.0, 1.0], method="wald")


# ---- input validation ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("h1", "message"),
    [
        ([1.0], "H1 .* need at least 2 samples, got 1"),
        ([[1.0, 2.0]], r"H1 .* must be a 1-D array, got shape \(1, 2\)"),
        ([1.0, np.nan, 3.0], "H1 .* contain 1 NaN or infinite values .*index 1"),
        (["a", "b"], "H1 .* must be numbers"),
    ],
)
@pytest.mark.parametrize(
    "function", [roc_curve, empirical_eer, gaussian_eer, auc, eer_confidence_interval]
)
def test_inputs_are_validated_with_precise_messages(function, h1, message):
    with pytest.raises(ConfigError, match=message):
        function(h1, [0.0, 1.0])


def test_wrong_key_sample_is_named_in_its_error():
    with pytest.raises(ValueError, match=r"H0 \(wrong-key\) scores contain 1 NaN"):
        empirical_eer([0.0, 1.0], [0.0, np.inf])


def test_correct_keys_that_could_not_be_scored_count_as_misses():
    """A missed correct key is rejected at every threshold: the EER is never below their share."""
    from experiments.tables import _eer_columns

    rng = np.random.default_rng(3)
    h1, h0 = rng.normal(10, 1, 95), rng.normal(0, 1, 100)
    clean = _eer_columns(h1, h0, "x")
    assert clean["eer_emp_x"] == 0.0 and clean["eer_gauss_x"] < 1e-4
    missed = _eer_columns(h1, h0, "x", missed=5)  # 5 of 100 correct keys not scored
    assert missed["eer_emp_x"] == pytest.approx(0.05, abs=0.006)
    assert missed["eer_gauss_x"] == pytest.approx(0.05, rel=1e-6)
    assert missed["auc_x"] == pytest.approx(0.95)
    # no misses: the closed form, bit for bit
    assert gaussian_eer(h1, h0, missed=0) == gaussian_eer(h1, h0)


def test_the_schemes_normal_tail_and_quantile_match_scipys():
    from meshmark.schemes.base import normal_quantile, normal_sf

    z = np.linspace(-38.0, 38.0, 2001)
    expected = ndtr(-z)
    got = np.array([normal_sf(float(x)) for x in z])
    assert np.all(np.abs(got - expected) <= 1e-9 * expected + 1e-300)  # scipy flushes below ~1e-308
    p = np.logspace(-15, -0.31, 200)
    quantiles = np.array([normal_quantile(1.0 - float(x)) for x in p])
    np.testing.assert_allclose(quantiles, ndtri(1.0 - p), rtol=1e-14)
    assert np.isnan(normal_sf(math.nan)) and normal_sf(math.inf) == 0.0 and normal_sf(-math.inf) == 1.0


def test_clopper_pearson_and_auc_match_scipy_stats():
    from scipy import stats

    from meshmark.roc import _average_ranks, auc, clopper_pearson

    for errors, trials in [(0, 20), (1, 20), (5, 1000), (999, 1000), (1000, 1000), (3, 7)]:
        low, high = clopper_pearson(errors, trials)
        want_low = stats.beta.ppf(0.025, errors, trials - errors + 1) if errors else 0.0
        want_high = stats.beta.ppf(0.975, errors + 1, trials - errors) if errors < trials else 1.0
        assert low == pytest.approx(want_low, rel=1e-12, abs=0)
        assert high == pytest.approx(want_high, rel=1e-12)
    rng = np.random.default_rng(3)
    values = np.round(rng.normal(size=500), 1)  # many ties
    assert np.array_equal(_average_ranks(values), stats.rankdata(values))
    h1, h0 = values[:250] + 0.3, values[250:]
    u = stats.mannwhitneyu(h1, h0, method="asymptotic").statistic
    assert auc(h1, h0) == pytest.approx(u / (h1.size * h0.size), rel=1e-12)
