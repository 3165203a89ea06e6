"""ROC statistics of a detector (Sec. 4, eq 31–33).

Every function takes two samples of detection scores, ``h1`` (correct keys: the
watermark is there) and ``h0`` (wrong keys or unmarked meshes), **oriented so that a
larger score is more watermark-like** (SPOA's ``D_w`` falls with the watermark: pass
``-D_w``, as :meth:`meshmark.schemes.base.Scheme.scores` does).

Decision rule and ties
----------------------
A detector with threshold ``T`` declares "watermarked" when ``score > T``.  Hence

* ``P_fa(T) = P(score > T | H0)`` — eq 31;
* ``P_fr(T) = P(score ≤ T | H1)`` — eq 32 with the tie ``score = T`` counted as a
  rejection, so that every ``T`` is a real decision rule and the two error rates at one
  threshold always add up over the same partition of the score axis.  For continuous
  scores this is eq 32 exactly.

Empirical curves are evaluated at ``T = −∞`` and at every distinct pooled score, so
they run from ``(P_fa, P_fr) = (1, 0)`` to ``(0, 1)``.

Gaussian fit (eq 33, corrected)
-------------------------------
With ``H0 ~ N(μ0, σ0²)`` and ``H1 ~ N(μ1, σ1²)``, eliminating ``T`` from
``P_fa = 1 − Φ((T − μ0)/σ0)`` and ``P_fr = Φ((T − μ1)/σ1)`` gives

    ``P_fa = ½[1 − erf((√2 σ1 erf⁻¹(2 P_fr − 1) + μ1 − μ0) / (√2 σ0))]``.

The paper's eq 33 has ``σ0`` and ``σ1`` swapped and ``μ0 − μ1`` in place of
``μ1 − μ0``; solved literally for ``P_fa = P_fr`` it returns ``1 − EER``.  Setting
``P_fa = P_fr`` in the corrected form gives the Gaussian EER

    ``EER = Φ(−(μ1 − μ0) / (σ0 + σ1))``,

which is ``Φ(−|μ1 − μ0| / (σ0 + σ1))`` whenever the scores are oriented correctly
(``μ1 ≥ μ0``).  :func:`gaussian_eer` keeps the sign by default, so a detector whose
correct keys score *below* the wrong keys reports an EER above ½, as the empirical
EER does; ``absolute=True`` gives the orientation-free value.

The paper's 1e-9-sized EERs can only come from such a fit: ``n`` trials per
hypothesis resolve an empirical EER of about ``1/n``.  Never report one for the other.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> h0, h1 = rng.normal(0, 1, 2000), rng.normal(4, 1, 2000)
>>> round(gaussian_eer(h1, h0), 2)  # Φ(−4/2) = 0.0228
0.02
>>> 0.01 < empirical_eer(h1, h0) < 0.04
True
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from scipy.special import betaincinv, ndtr, ndtri  # not scipy.stats: ~0.7 s to import

from .errors import ConfigError

__all__ = [
    "auc",
    "clopper_pearson",
    "eer_confidence_interval",
    "empirical_eer",
    "gaussian_eer",
    "gaussian_roc",
    "roc_curve",
    "threshold_at_pfa",
]


# ---- input checks ---------------------------------------------------------------------------
def _sample(values, what: str) -> np.ndarray:
    """A 1-D, finite float64 sample of at least two scores, or a precise ConfigError."""
    try:
        x = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what} scores must be numbers ({exc})") from None
    if x.ndim != 1:
        raise ConfigError(f"{what} scores must be a 1-D array, got shape {x.shape}")
    if x.size < 2:
        raise ConfigError(f"{what} scores need at least 2 samples, got {x.size}")
    bad = ~np.isfinite(x)
    if bad.any():
        raise ConfigError(
            f"{what} scores contain {int(bad.sum())} NaN or infinite values "
            f"(first at index {int(np.flatnonzero(bad)[0])}); drop them before computing the ROC"
        )
    return x


def _samples(h1, h0) -> tuple[np.ndarray, np.ndarray]:
    return _sample(h1, "H1 (correct-key)"), _sample(h0, "H0 (wrong-key)")


def _probability(p, what: str, *, open_interval: bool = True) -> np.ndarray:
    arr = np.asarray(p, dtype=np.float64)
    ok = np.isfinite(arr) & ((arr > 0) & (arr < 1) if open_interval else (arr >= 0) & (arr <= 1))
    if not np.all(ok):
        span = "(0, 1)" if open_interval else "[0, 1]"
        raise ConfigError(f"{what} must lie in {span}, got {p!r}")
    return arr


def _moments(x: np.ndarray) -> tuple[float, float]:
    return float(np.mean(x)), float(np.std(x, ddof=1))


# ---- empirical ROC --------------------------------------------------------------------------
def roc_curve(h1, h0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empirical ROC: thresholds and the two error rates at each (eq 31–32).

    Parameters
    ----------
    h1, h0 : 1-D array_like
        Oriented scores (larger = more watermark-like) of correct keys (H1) and of
        wrong keys (H0); at least two finite values each.

    Returns
    -------
    thresholds : (k,) array
        ``−∞`` followed by the distinct pooled scores, ascending.
    p_fa : (k,) array
        ``P(score > T | H0)`` (eq 31), non-increasing from 1 to 0.
    p_fr : (k,) array
        ``P(score ≤ T | H1)`` (eq 32, ties counted as rejections), non-decreasing from
        0 to 1.

    Examples
    --------
    >>> t, p_fa, p_fr = roc_curve([2.0, 3.0], [0.0, 1.0])
    >>> t.tolist(), p_fa.tolist(), p_fr.tolist()
    ([-inf, 0.0, 1.0, 2.0, 3.0], [1.0, 0.5, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.5, 1.0])
    """
    s1, s0 = _samples(h1, h0)
    thresholds = np.concatenate(([-np.inf], np.unique(np.concatenate((s1, s0)))))
    s0_sorted, s1_sorted = np.sort(s0), np.sort(s1)
    # number of scores ≤ T, for every threshold at once
    h0_at_or_below = np.searchsorted(s0_sorted, thresholds, side="right")
    h1_at_or_below = np.searchsorted(s1_sorted, thresholds, side="right")
    p_fa = (s0.size - h0_at_or_below) / s0.size  # eq 31 (a count, so exact at k/n)
    p_fr = h1_at_or_below / s1.size  # eq 32
    return thresholds, p_fa, p_fr


def _eer_crossing(h1, h0) -> tuple[float, int, np.ndarray, np.ndarray, np.ndarray]:
    """EER by linear interpolation, and the index of the ROC point nearest to it."""
    thresholds, p_fa, p_fr = roc_curve(h1, h0)
    gap = p_fa - p_fr  # non-increasing, from +1 to −1
    i = int(np.argmax(gap <= 0))  # first point at or past the crossing (i ≥ 1 as gap[0] = 1)
    lam = gap[i - 1] / (gap[i - 1] - gap[i])
    eer = float(p_fa[i - 1] + lam * (p_fa[i] - p_fa[i - 1]))
    nearest = i if abs(gap[i]) <= abs(gap[i - 1]) else i - 1
    return eer, nearest, thresholds, p_fa, p_fr


def empirical_eer(h1, h0) -> float:
    """Empirical equal error rate: where ``P_fa = P_fr`` on the empirical ROC.

    The crossing is interpolated linearly between the two ROC points that bracket it.
    It is exactly 0 when every correct-key score is above every wrong-key score, and ½
    for two identical samples of even size.  It resolves only about ``1/n``.

    Examples
    --------
    >>> empirical_eer([5.0, 6.0, 7.0], [1.0, 2.0])
    0.0
    >>> empirical_eer([1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0])
    0.5
    """
    return _eer_crossing(h1, h0)[0]


def eer_confidence_interval(
    h1,
    h0,
    level: float = 0.95,
    method: Literal["binomial", "bootstrap"] = "binomial",
    seed: int = 0,
    n_bootstrap: int = 2000,
) -> tuple[float, float]:
    """Confidence interval of the empirical EER.

    Parameters
    ----------
    h1, h0 : 1-D array_like
        Oriented correct-key and wrong-key scores.
    level : float
        Confidence level in (0, 1).
    method : {"binomial", "bootstrap"}
        ``"binomial"``: exact Clopper–Pearson interval of the pooled error count at the
        ROC point nearest the EER: ``k = k_fa + k_fr`` errors out of ``n0 + n1`` trials.
        It treats that threshold as fixed (it ignores that the threshold was chosen from
        the same data), and with no errors at all it still gives a useful upper bound,
        ``1 − ((1 − level)/2)^(1/(n0 + n1))``.
        ``"bootstrap"``: percentile interval of the empirical EER over ``n_bootstrap``
        resamples (each sample resampled with replacement, separately).
    seed : int
        Seed of the bootstrap resampling.

    Returns
    -------
    (low, high) : tuple of float

    Examples
    --------
    >>> low, high = eer_confidence_interval(np.arange(10.0, 20.0), np.arange(10.0))
    >>> low, round(high, 3)
    (0.0, 0.168)
    """
    s1, s0 = _samples(h1, h0)
    if not (isinstance(level, (int, float)) and 0.0 < level < 1.0):
        raise ConfigError(f"level must be in (0, 1), got {level!r}")
    alpha = 1.0 - float(level)
    if method == "binomial":
        _, nearest, _, p_fa, p_fr = _eer_crossing(s1, s0)
        errors = int(round(p_fa[nearest] * s0.size)) + int(round(p_fr[nearest] * s1.size))
        return clopper_pearson(errors, s0.size + s1.size, level)
    if method == "bootstrap":
        if not (isinstance(n_bootstrap, int) and n_bootstrap >= 100):
            raise ConfigError(f"n_bootstrap must be an int of at least 100, got {n_bootstrap!r}")
        rng = np.random.default_rng(seed)
        eers = np.empty(n_bootstrap)
        for b in range(n_bootstrap):
            eers[b] = _eer_crossing(rng.choice(s1, s1.size), rng.choice(s0, s0.size))[0]
        low, high = np.quantile(eers, [alpha / 2, 1 - alpha / 2])
        return float(low), float(high)
    raise ConfigError(f"unknown EER interval method {method!r}; choose 'binomial' or 'bootstrap'")


def clopper_pearson(errors: int, trials: int, level: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper–Pearson) interval of a rate of ``errors`` out of ``trials``.

    With no errors the low end is 0 and the high end still bounds the rate,
    ``1 − ((1 − level)/2)^(1/trials)``; with no trials the interval is ``(nan, nan)``.

    Examples
    --------
    >>> low, high = clopper_pearson(0, 20)
    >>> low, round(high, 3)
    (0.0, 0.168)
    """
    if trials <= 0:
        return math.nan, math.nan
    alpha = 1.0 - float(level)
    low, high = 0.0, 1.0
    if errors > 0:
        low = float(betaincinv(errors, trials - errors + 1, alpha / 2))  # the beta quantile
    if errors < trials:
        high = float(betaincinv(errors + 1, trials - errors, 1 - alpha / 2))
    return low, high


def _average_ranks(values: np.ndarray) -> np.ndarray:
    """Ranks from 1, tied values sharing the mean of their ranks (``scipy.stats.rankdata``)."""
    order = np.argsort(values, kind="stable")
    ordered = values[order]
    new = np.concatenate(([True], ordered[1:] != ordered[:-1]))
    group = np.cumsum(new) - 1
    starts = np.flatnonzero(np.concatenate((new, [True])))
    mean_rank = 0.5 * (starts[:-1] + starts[1:] + 1)  # ranks starts+1 .. ends, averaged
    ranks = np.empty(values.size)
    ranks[order] = mean_rank[group]
    return ranks


def auc(h1, h0) -> float:
    """Area under the ROC: ``P(s1 > s0) + ½ P(s1 = s0)`` (Mann–Whitney U / (n1 n0)).

    Examples
    --------
    >>> auc([2.0, 3.0], [0.0, 1.0]), auc([0.0, 1.0], [0.0, 1.0])
    (1.0, 0.5)
    """
    s1, s0 = _samples(h1, h0)
    ranks = _average_ranks(np.concatenate((s1, s0)))  # ties count ½
    u1 = float(np.sum(ranks[: s1.size])) - s1.size * (s1.size + 1) / 2.0
    return u1 / (s1.size * s0.size)


# ---- Gaussian fit (eq 33) -------------------------------------------------------------------
def gaussian_eer(h1, h0, *, absolute: bool = False, missed: int = 0) -> float:
    """Gaussian EER ``Φ(−(μ1 − μ0) / (σ0 + σ1))`` (eq 33 with its orientation fixed).

    Means and standard deviations (``ddof=1``) are fitted to the two samples.  See the
    module docstring for why this is not eq 33 solved literally (that gives 1 − EER).

    Parameters
    ----------
    absolute : bool
        Use ``|μ1 − μ0|`` (an EER of at most ½ whatever the orientation).  By default
        the sign is kept, so wrongly oriented scores give an EER above ½.
    missed : int
        Correct keys that could not be scored (not in ``h1``): they are rejected at every
        threshold, so ``P_fr(T) = m + (1 − m)·Φ((T − μ1)/σ1)`` with ``m`` their share, and the
        EER is where that meets ``P_fa(T)`` (never below ``m``; found by bisection).

    Examples
    --------
    >>> round(gaussian_eer([1.0, 3.0], [-1.0, 1.0]), 4)  # μ1 − μ0 = 2, σ0 = σ1 = √2
    0.2398
    >>> round(gaussian_eer([10.0, 11.0, 10.5, 10.2], [0.0, 1.0, 0.5], missed=1), 6)  # 1 of 5 keys missed
    0.2
    """
    s1, s0 = _samples(h1, h0)
    mu1, sigma1 = _moments(s1)
    mu0, sigma0 = _moments(s0)
    separation = abs(mu1 - mu0) if absolute else mu1 - mu0
    spread = sigma0 + sigma1
    if missed:
        return _gaussian_eer_with_misses(mu1 if not absolute or mu1 >= mu0 else 2 * mu0 - mu1, sigma1, mu0,
                                         sigma0, missed / (missed + s1.size))
    if spread == 0.0:
        return 0.0 if separation > 0 else (0.5 if separation == 0 else 1.0)
    return float(ndtr(-separation / spread))


def _gaussian_eer_with_misses(mu1: float, sigma1: float, mu0: float, sigma0: float, share: float) -> float:
    """EER of the Gaussian fits when a share of the correct keys is rejected at every threshold."""

    def p_fa(t: float) -> float:
        return float(ndtr(-(t - mu0) / sigma0)) if sigma0 > 0 else float(t < mu0)

    def p_fr(t: float) -> float:
        scored = float(ndtr((t - mu1) / sigma1)) if sigma1 > 0 else float(t >= mu1)
        return share + (1.0 - share) * scored

    span = max(abs(mu1), abs(mu0), 1.0) + 50.0 * (sigma0 + sigma1 + 1e-300)
    lo, hi = min(mu0, mu1) - span, max(mu0, mu1) + span  # P_fa − P_fr falls from +(1 − m) to −1
    for _ in range(200):
        middle = 0.5 * (lo + hi)
        if p_fa(middle) > p_fr(middle):
            lo = middle
        else:
            hi = middle
    return 0.5 * (p_fa(lo) + p_fr(hi))


def gaussian_roc(h1, h0, p_fa):
    """False-rejection rate of the Gaussian fit at given false-alarm rates (eq 33 corrected).

    ``P_fr = Φ((μ0 − μ1 + σ0 Φ⁻¹(1 − P_fa)) / σ1)``: the threshold is
    ``T = μ0 + σ0 Φ⁻¹(1 − P_fa)`` and ``P_fr = P(N(μ1, σ1²) ≤ T)``.

    Parameters
    ----------
    p_fa : float or array_like of float in (0, 1)

    Returns
    -------
    float or ndarray, the shape of ``p_fa``.

    Examples
    --------
    >>> h0, h1 = [-1.0, 1.0], [1.0, 3.0]
    >>> eer = gaussian_eer(h1, h0)
    >>> bool(np.isclose(gaussian_roc(h1, h0, eer), eer))
    True
    """
    s1, s0 = _samples(h1, h0)
    p = _probability(p_fa, "p_fa")
    mu1, sigma1 = _moments(s1)
    mu0, sigma0 = _moments(s0)
    threshold = mu0 + sigma0 * ndtri(1.0 - p)
    if sigma1 == 0.0:
        p_fr = np.where(threshold >= mu1, 1.0, 0.0)
    else:
        p_fr = ndtr((threshold - mu1) / sigma1)
    return float(p_fr) if np.ndim(p_fr) == 0 else p_fr


def threshold_at_pfa(
    h1,
    h0,
    p_fa: float,
    method: Literal["empirical", "gaussian"] = "empirical",
) -> tuple[float, float]:
    """The threshold that keeps the false-alarm rate at or below ``p_fa``, and its ``P_fr``.

    Parameters
    ----------
    p_fa : float
        Target false-alarm rate in (0, 1).
    method : {"empirical", "gaussian"}
        ``"empirical"``: the smallest ROC threshold (a pooled score) with empirical
        ``P_fa(T) ≤ p_fa``, and the empirical ``P_fr`` there.  ``"gaussian"``:
        ``T = μ0 + σ0 Φ⁻¹(1 − p_fa)`` and ``P_fr`` from the H1 fit.

    Returns
    -------
    (threshold, p_fr) : tuple of float

    Examples
    --------
    >>> threshold_at_pfa([5.0, 6.0], [0.0, 1.0, 2.0, 3.0], 0.25)
    (2.0, 0.0)
    """
    s1, s0 = _samples(h1, h0)
    p = float(_probability(p_fa, "p_fa"))
    if method == "empirical":
        thresholds, fa, fr = roc_curve(s1, s0)
        i = int(np.argmax(fa <= p))  # fa is non-increasing and ends at 0
        return float(thresholds[i]), float(fr[i])
    if method == "gaussian":
        mu0, sigma0 = _moments(s0)
        threshold = mu0 + sigma0 * float(ndtri(1.0 - p))
        return float(threshold), float(gaussian_roc(s1, s0, p))
    raise ConfigError(f"unknown threshold method {method!r}; choose 'empirical' or 'gaussian'")
