"""A plain key names no scheme: detection tries the built-in schemes in turn (meshmark.search), so
that a mark embedded with any of them at its defaults is found without naming it, and p_fa bounds
the whole search."""

from __future__ import annotations

import json
import re
import warnings

import pytest
from as_typed import meshmark_cli
from scipy.special import ndtri

import meshmark
from meshmark import data
from meshmark.errors import ConfigError, InsufficientVerticesError
from meshmark.keys import Key
from meshmark.schemes import get_scheme
from meshmark.search import SEARCHED_SCHEMES, detect_any

PLAIN = "search-Zq7m-Lx29-Rwe4"


@pytest.fixture(scope="module")
def horse():
    return data.load("horse")


@pytest.fixture(scope="module")
def robust_marked(horse):
    return meshmark.embed(horse, PLAIN, scheme="spoa-robust")[0]


def test_a_plain_key_finds_a_spoa_robust_mark_that_the_default_scheme_misses(robust_marked):
    assert not meshmark.detect(robust_marked, PLAIN, "spoa").detected  # what a forgotten --scheme gave
    result = meshmark.detect(robust_marked, PLAIN)
    assert result.detected and result.scheme == "spoa-robust"
    assert result.details["searched"] == ["spoa", "spoa-robust"]  # stopped at the first that found it
    k = len(SEARCHED_SCHEMES)
    assert result.p_fa == 1e-6 and result.details["per_scheme_p_fa"] == pytest.approx(1e-6 / k)
    assert result.threshold == pytest.approx(ndtri(1 - 1e-6 / k))
    alone = get_scheme("spoa-robust").detect(robust_marked, PLAIN, p_fa=1e-6 / k)
    assert result.score == alone.score and result.p_value == pytest.approx(min(1.0, k * alone.p_value))


def test_an_unmarked_mesh_is_read_by_every_scheme_and_stays_unmarked(horse):
    result = meshmark.detect(horse, PLAIN)
    assert not result.detected and result.details["searched"] == list(SEARCHED_SCHEMES)
    assert result.scheme == SEARCHED_SCHEMES[0]  # nothing found: the default scheme's reading
    assert result.threshold > ndtri(1 - 1e-6)


@pytest.mark.parametrize("scheme", ["poa", "cho-2"])
def test_a_mark_of_any_built_in_scheme_is_found_in_its_turn(scheme):
    mesh = data.load("bunny")
    marked, _ = meshmark.embed(mesh, PLAIN, scheme=scheme)
    result = meshmark.detect(marked, PLAIN, n_reference=64)
    turn = SEARCHED_SCHEMES.index(scheme) + 1
    assert result.detected and result.scheme == scheme
    assert result.details["searched"] == list(SEARCHED_SCHEMES[:turn])


def test_every_built_in_scheme_is_searched():
    import subprocess
    import sys

    script = "import meshmark; print(' '.join(sorted(meshmark.scheme_names())))"  # a process without plugins
    built_in = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert sorted(SEARCHED_SCHEMES) == built_in.stdout.split() and SEARCHED_SCHEMES[0] == "spoa"


def test_a_named_scheme_a_parameter_or_a_key_with_settings_reads_one_scheme(robust_marked):
    assert "searched" not in meshmark.detect(robust_marked, PLAIN, "spoa-robust").details
    assert "searched" not in meshmark.detect(robust_marked, PLAIN, t_deg=1.4).details
    key = Key(PLAIN, "spoa-robust", {})
    result = meshmark.detect(robust_marked, key)
    assert result.detected and "searched" not in result.details
    assert result.threshold == pytest.approx(ndtri(1 - 1e-6))


def test_bad_settings_are_refused_before_any_detection(horse):
    with pytest.raises(ConfigError, match="p_fa must be a number in"):
        meshmark.detect(horse, PLAIN, p_fa=0.9)  # 0.3 a scheme would be valid: the search's is not
    with pytest.raises(ConfigError, match="unknown scheme 'spoa-robusst'"):
        detect_any(horse, PLAIN, ("spoa", "spoa-robusst"), n_reference=32, p_fa=1e-6)


def test_a_scheme_that_cannot_read_the_mesh_is_skipped_and_said(horse, monkeypatch):
    def refuse(self, mesh, key, **kwargs):
        raise InsufficientVerticesError("too few vertices for poa here")

    monkeypatch.setattr(type(get_scheme("poa")), "detect", refuse)
    result = meshmark.detect(horse, PLAIN)
    assert result.details["searched"] == [name for name in SEARCHED_SCHEMES if name != "poa"]
    assert result.details["search_errors"] == {"poa": "too few vertices for poa here"}


def test_the_command_line_finds_the_mark_without_the_scheme_and_says_what_it_read(tmp_path):
    assert meshmark_cli(f"meshmark embed horse marked.ply --scheme spoa-robust --key {PLAIN}",
                        tmp_path).returncode == 0
    out = meshmark_cli(f"meshmark detect marked.ply --key {PLAIN}", tmp_path)
    assert out.returncode == 0 and out.stdout.startswith("marked: z = "), out.stdout
    assert "scheme spoa-robust" in out.stdout and "read: spoa, spoa-robust" in out.stdout
    assert "each at p_fa/5, so that p_fa 1e-06 bounds the whole search" in out.stdout
    out = meshmark_cli(f"meshmark detect horse --key {PLAIN}", tmp_path)
    assert out.stdout.startswith("not marked: ") and f"read: {', '.join(SEARCHED_SCHEMES)}" in out.stdout
    out = meshmark_cli(f"meshmark detect marked.ply --key {PLAIN} --scheme spoa", tmp_path)
    assert out.stdout.startswith("not marked: z = ") and "≤ 4.75" in out.stdout and "read:" not in out.stdout


def test_the_detect_help_names_the_searched_schemes(tmp_path):
    text = " ".join(meshmark_cli("meshmark detect --help", tmp_path).stdout.split())
    said = text.split("--scheme SCHEME registered", 1)[1].split("--param NAME=VALUE", 1)[0]
    assert all(name in said for name in SEARCHED_SCHEMES) and f"p_fa/{len(SEARCHED_SCHEMES)}" in said


def test_an_embedding_that_a_key_alone_would_not_find_names_what_detection_needs(tmp_path):
    """A plain key with settings other than a searched scheme's defaults: embed says which flags
    detect needs (they find the mark, the key alone does not); defaults and key files say nothing."""
    out = meshmark_cli(f"meshmark embed bunny-small marked.ply --scheme spoa --param t_deg=1.0 --key {PLAIN}",
                       tmp_path)
    assert out.returncode == 0, out.stderr
    note = [line for line in out.stdout.splitlines()
            if line.startswith("note: a plain key records no settings")]
    assert len(note) == 1, out.stdout
    flags = re.search(r"detect this mark with (.*?), or use", note[0]).group(1)
    assert flags == "--scheme spoa --param t_deg=1"
    assert "meshmark keygen KEYFILE --scheme spoa --param t_deg=1, then embed with --key-file" in note[0]
    named = meshmark_cli(f"meshmark detect marked.ply --key {PLAIN} {flags}", tmp_path)
    assert named.stdout.startswith("marked: z = "), named.stdout
    alone = meshmark_cli(f"meshmark detect marked.ply --key {PLAIN}", tmp_path)
    assert alone.stdout.startswith("not marked: "), alone.stdout
    assert meshmark_cli("meshmark keygen t1.key --scheme spoa --param t_deg=1.0", tmp_path).returncode == 0
    for flags in (f"--scheme spoa-robust --allow-weak --key {PLAIN}",
                  f"--scheme spoa --param b=0.6 --key {PLAIN}", "--key-file t1.key"):
        quiet = meshmark_cli(f"meshmark embed bunny-small other.ply {flags} --json", tmp_path)
        assert quiet.returncode == 0 and json.loads(quiet.stdout)["note"] is None, (flags, quiet.stdout)
        (tmp_path / "other.ply").unlink()


def test_the_api_warns_when_a_key_alone_would_not_find_the_mark():
    mesh = data.load("bunny-small")
    with pytest.warns(UserWarning, match=r"detect this mark with scheme='spoa', t_deg=1, or use a key"):
        marked, _ = meshmark.embed(mesh, PLAIN, scheme="spoa", t_deg=1.0)
    assert not meshmark.detect(marked, PLAIN).detected
    assert meshmark.detect(marked, PLAIN, scheme="spoa", t_deg=1.0).detected
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        meshmark.embed(mesh, PLAIN, scheme="spoa-robust", allow_weak=True)
        meshmark.embed(mesh, Key.generate(scheme="spoa", t_deg=1.0))


def test_an_unregistered_scheme_instance_embeds_and_is_named_as_the_one_to_detect_with():
    from meshmark.schemes.spoa import SPOA

    class Unregistered(SPOA):
        name = "spoa-unregistered"

    scheme = Unregistered(t_deg=1.0)
    mesh = data.load("bunny-small")
    with pytest.warns(UserWarning, match="'spoa-unregistered', which is not a registered scheme"):
        marked, report = meshmark.embed(mesh, PLAIN, scheme=scheme)
    assert report.scheme == "spoa-unregistered"
    assert meshmark.detect(marked, PLAIN, scheme=scheme).detected


@pytest.mark.parametrize("given", [
    "--scheme spoa --param operator=bezier --param operator_params.projection=central",
    "--scheme spoa-robust --param thresholds=0.3,0.5 --allow-weak",
])
def test_the_flags_the_note_names_are_ones_the_command_line_reads(tmp_path, given):
    """Nested settings come back as dotted --param flags, lists as comma-separated values."""
    out = meshmark_cli(f"meshmark embed bunny-small marked.ply {given} --key {PLAIN} --json", tmp_path)
    assert out.returncode == 0, out.stderr
    flags = re.search(r"detect this mark with (.*?), or use", json.loads(out.stdout)["note"]).group(1)
    assert flags == given.replace(" --allow-weak", "")
    named = meshmark_cli(f"meshmark detect marked.ply --key {PLAIN} {flags} --json", tmp_path)
    assert named.returncode == 0 and json.loads(named.stdout)["detected"], named.stdout
