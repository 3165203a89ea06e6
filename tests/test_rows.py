"""Column-wise row arithmetic: the same bits as numpy's broadcasting and einsum forms."""

from __future__ import annotations

import numpy as np
import pytest

from meshmark.rows import norms, offsets
from meshmark.schemes import get_scheme, spoa_cut


@pytest.mark.parametrize("n", [1, 2, 3, 7, 16, 33, 1001])
def test_rows_equal_the_broadcast_and_einsum_forms(n):
    rng = np.random.default_rng(n)
    points = rng.normal(size=(n, 3)) * rng.lognormal(sigma=3.0, size=(n, 1))
    origin = rng.normal(size=3)
    d = points - origin
    assert np.array_equal(offsets(points, origin), d)
    assert np.array_equal(norms(d), np.sqrt(np.einsum("ij,ij->i", d, d)))
    every_other = d[::2]  # a strided view
    assert np.array_equal(norms(every_other), np.sqrt(np.einsum("ij,ij->i", every_other, every_other)))


def test_rows_on_the_bunny(bunny):
    V = bunny.vertices
    centre = np.ones(V.shape[0]) @ V / V.shape[0]
    d = V - centre
    assert np.array_equal(offsets(V, centre), d)
    assert np.array_equal(norms(d), np.sqrt(np.einsum("ij,ij->i", d, d)))


@pytest.mark.parametrize("fraction", [0.0, 0.999])
def test_the_cut_passes_candidates_do_not_change_the_watermark(small_bunny, monkeypatch, fraction):
    # 0 lists every member on its labelled side (a full scan); 0.999 lists again nearly every pass
    reference = {key: get_scheme("spoa").embed(small_bunny, key) for key in ("alice-2026", 7)}
    monkeypatch.setattr(spoa_cut, "CANDIDATE_FRACTION", fraction)
    for key, (marked, report) in reference.items():
        again, again_report = get_scheme("spoa").embed(small_bunny, key)
        assert np.array_equal(again.vertices, marked.vertices)
        assert again_report.details["moved_per_pass"] == report.details["moved_per_pass"]
