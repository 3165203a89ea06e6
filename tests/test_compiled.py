"""SPOA's compiled cut passes (numba) against the numpy passes: the same watermark bit for bit."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from meshmark.errors import ConfigError
from meshmark.operators import build_operator
from meshmark.schemes import get_scheme, spoa

pytest.importorskip("numba")


def _embed(mesh, key, mode, monkeypatch, **params):
    monkeypatch.setenv("MESHMARK_COMPILED", mode)
    return get_scheme("spoa", **params).embed(mesh, key)


@pytest.mark.parametrize(
    "params",
    [{}, {"interval_weights": "area"}, {"margin": 0.9}, {"t_deg": 2.0, "b": 0.4}, {"operator": "knn"}],
    ids=["defaults", "area-weights", "margin", "t2-b0.4", "knn"],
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


def test_when_the_compiled_passes_are_used(small_bunny, monkeypatch):
    mean = build_operator("mean", small_bunny.vertices, small_bunny.faces)
    median = build_operator("median", small_bunny.vertices, small_bunny.faces)
    monkeypatch.setenv("MESHMARK_COMPILED", "auto")
    assert spoa.use_compiled(mean, spoa.COMPILED_MIN_VERTICES)
    import numba  # noqa: F401  (loaded: then smaller meshes pay too)

    assert spoa.use_compiled(mean, spoa.COMPILED_LOADED_MIN_VERTICES)
    assert not spoa.use_compiled(mean, spoa.COMPILED_LOADED_MIN_VERTICES - 1)
    monkeypatch.delitem(sys.modules, "numba")
    assert not spoa.use_compiled(mean, spoa.COMPILED_MIN_VERTICES - 1)
    monkeypatch.setenv("MESHMARK_COMPILED", "always")
    assert spoa.use_compiled(mean, 10)
    assert not spoa.use_compiled(median, 10**6)  # H is not linear in r: numpy recomputes it
    monkeypatch.setenv("MESHMARK_COMPILED", "never")
    assert not spoa.use_compiled(mean, 10**6)


def test_a_bad_compiled_mode_is_a_config_error(small_bunny, monkeypatch):
    monkeypatch.setenv("MESHMARK_COMPILED", "sometimes")
    with pytest.raises(ConfigError, match="MESHMARK_COMPILED='sometimes'"):
        get_scheme("spoa").embed(small_bunny, 1)


def test_without_numba_the_numpy_passes_run(small_bunny, monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba now raises ImportError
    monkeypatch.delitem(sys.modules, "meshmark.schemes._cut_kernel", raising=False)
    with pytest.warns(RuntimeWarning, match="compiled passes are unavailable"):
        assert spoa._compiled_kernel.__wrapped__() is None
    monkeypatch.setattr(spoa, "_compiled_kernel", lambda: None)
    mean = build_operator("mean", small_bunny.vertices, small_bunny.faces)
    monkeypatch.setenv("MESHMARK_COMPILED", "always")
    assert not spoa.use_compiled(mean, 10**6)
    fallback, _ = get_scheme("spoa").embed(small_bunny, "no-numba-key-01")
    plain, _ = _embed(small_bunny, "no-numba-key-01", "never", monkeypatch)
    assert np.array_equal(fallback.vertices, plain.vertices)
