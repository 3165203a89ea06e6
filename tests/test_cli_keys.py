"""Key files, embeddings that verify themselves and the detect verdict, run through the command line
as a user types it (``meshmark ...`` in a shell), and the same through the Python API.

The mesh that a key file made by ``keygen --scheme spoa-robust`` marks with no scheme flag is one
the project has never seen: a noisy ellipsoid made here.
"""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest
from as_typed import meshmark_cli, one_line_error

import meshmark
from meshmark import data
from meshmark.errors import EmbedVerificationError, KeyFileError
from meshmark.keys import Key, key_fingerprint
from meshmark.schemes import get_scheme

#: a plain key for the cases that need none of a key file's settings
PLAIN = "p7Zq-Lm2x-9Rwe-Tk4b-Vc8n"


def noisy_ellipsoid(path: Path, seed: int = 7) -> Path:
    """A mesh outside the test data: an icosphere stretched to an ellipsoid, its radii jittered by 1 %."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=5)
    rng = np.random.default_rng(seed)
    jitter = 1 + 0.01 * rng.standard_normal((len(sphere.vertices), 1))
    vertices = sphere.vertices * [1.0, 0.7, 0.45] * jitter
    meshmark.save(meshmark.Mesh(vertices, sphere.faces, "ellipsoid"), path)
    return path


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A directory with the small bunny as ``bunny.off`` and the noisy ellipsoid as ``ellipsoid.ply``."""
    folder = tmp_path_factory.mktemp("cli-keys")
    meshmark.save(data.load("bunny-small"), folder / "bunny.off")
    noisy_ellipsoid(folder / "ellipsoid.ply")
    return folder


@pytest.fixture(scope="module")
def robust(work) -> Path:
    """``robust.key`` from ``keygen --scheme spoa-robust``, and ``marked.ply``, the ellipsoid marked
    with it."""
    assert meshmark_cli("meshmark keygen robust.key --scheme spoa-robust", work).returncode == 0
    # a random key: on this 10k-vertex ellipsoid about 1 in 7 reads below spoa-robust's WEAK_SCORE
    # (found, but refused as weak), which is not what these tests are about
    out = meshmark_cli("meshmark embed ellipsoid.ply marked.ply --key-file robust.key --allow-weak", work)
    assert out.returncode == 0, out.stderr
    return work / "robust.key"


# ---- the issue's cases ----------------------------------------------------------------------------
WHY = [
    # a mesh marked with spoa-robust, checked with the default scheme
    ("meshmark detect marked.ply --key-file robust.key --scheme spoa",
     "--scheme spoa disagrees with the key file robust.key, which records scheme = spoa-robust",
     "leave it out"),
    # marked with t_deg=0.7, checked with the defaults
    ("meshmark detect bunny.off --key-file t07.key --param t_deg=1.4",
     "--param t_deg=1.4 disagrees with the key file t07.key, which records t_deg = 0.7", "leave it out"),
    # an embedding that embeds nothing
    (f"meshmark embed bunny.off out.ply --key {PLAIN} --param b=100",
     "out.ply was not written: nothing was embedded: b = 100 leaves no vertex in the tails",
     "use a smaller b"),
    # parameter errors
    (f"meshmark embed bunny.off out.ply --key {PLAIN} --param t_deg=abc",
     "spoa: t_deg = 'abc' is text, not a number",
     "valid: a number in (0, 90) (degrees); see meshmark schemes spoa"),
    (f"meshmark embed bunny.off out.ply --key {PLAIN} --param tdeg=1.4",
     "spoa: unknown parameter tdeg = 1.4", "(did you mean t_deg?); valid parameters: t_deg, b, eps_deg"),
    (f"meshmark embed bunny.off out.ply --key {PLAIN} --param 'operator_params={{scale: 0.002}}'",
     "braces and brackets are not read here", "nested value with a dot (e.g. operator_params.scale=0.02)"),
    (f"meshmark embed bunny.off out.ply --key {PLAIN} --param operator=heat "
     "--param 'operator_params={scale:0.002}'",
     "braces and brackets are not read here", "nested value with a dot (e.g. operator_params.scale=0.02)"),
    # the STL refusal names the option that allows it
    (f"meshmark embed bunny.off out.stl --key {PLAIN}", "STL stores float32 coordinates", "--allow-lossy"),
    ("meshmark attack bunny.off out.stl --attack noise:60", "STL stores float32 coordinates",
     "--allow-lossy"),
    # a conflicting --level
    ("meshmark attack bunny.off out.ply --attack simplify:0.3 --level 0.5",
     "--attack simplify:0.3 gives level 0.3 and --level gives 0.5", "give the level once"),
]


@pytest.mark.parametrize(("command", "problem", "fix"), WHY)
def test_every_case_of_the_issue_exits_2_with_one_line_naming_the_problem_and_the_fix_writing_nothing(
        work, robust, command, problem, fix):
    if not (work / "t07.key").exists():
        assert meshmark_cli("meshmark keygen t07.key --scheme spoa --param t_deg=0.7", work).returncode == 0
    before = sorted(p.name for p in work.iterdir())
    error = one_line_error(meshmark_cli(command, work))
    assert problem in error and fix in error, error
    assert sorted(p.name for p in work.iterdir()) == before


# ---- keygen ---------------------------------------------------------------------------------------
def test_keygen_writes_a_documented_key_file_of_mode_0600_that_holds_every_parameter(tmp_path):
    out = meshmark_cli("meshmark keygen my.key --scheme spoa-robust --param t_deg=0.6 --json", tmp_path)
    assert out.returncode == 0, out.stderr
    path = tmp_path / "my.key"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    fields = json.loads(path.read_text())
    assert set(fields) == {"meshmark_key", "comment", "secret", "fingerprint", "scheme", "params",
                           "meshmark_version", "created"}
    assert fields["meshmark_key"] == 1 and fields["meshmark_version"] == meshmark.__version__
    # a secret of at least 128 bits (43 URL-safe characters: 256), from the secrets module
    assert len(fields["secret"]) >= 22 and fields["fingerprint"] == key_fingerprint(fields["secret"])
    # the scheme and every parameter, resolved to its value
    built = get_scheme("spoa-robust", t_deg=0.6).params
    assert fields["scheme"] == "spoa-robust"
    assert fields["params"] == json.loads(json.dumps(built)) and fields["params"]["b"] == 0.3
    # the fingerprint is shown, never the secret
    assert fields["secret"] not in out.stdout + out.stderr
    assert json.loads(out.stdout)["fingerprint"] == fields["fingerprint"]
    assert meshmark_cli("meshmark keygen other.key", tmp_path).returncode == 0
    assert json.loads((tmp_path / "other.key").read_text())["secret"] != fields["secret"]


def test_keygen_never_overwrites_and_refuses_bad_settings_without_writing(tmp_path):
    assert meshmark_cli("meshmark keygen my.key", tmp_path).returncode == 0
    before = (tmp_path / "my.key").read_bytes()
    error = one_line_error(meshmark_cli("meshmark keygen my.key --scheme poa", tmp_path))
    assert "my.key: exists" in error and "never overwritten" in error and "choose another path" in error
    assert (tmp_path / "my.key").read_bytes() == before
    error = one_line_error(meshmark_cli("meshmark keygen new.key --scheme spoa --param b=-1", tmp_path))
    assert "b = -1 is out of range" in error and "meshmark schemes spoa" in error
    error = one_line_error(meshmark_cli("meshmark keygen new.key --scheme spoa-robus", tmp_path))
    assert "did you mean spoa-robust?" in error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my.key"]


# ---- a key file carries its settings ----------------------------------------------------------------
def test_a_spoa_robust_key_file_embeds_and_detects_with_no_scheme_flag_on_a_mesh_never_seen(work, robust):
    out = meshmark_cli("meshmark detect marked.ply --key-file robust.key", work)
    assert out.returncode == 0, out.stderr
    first, second = out.stdout.splitlines()[:2]
    assert first.startswith("marked: z = ") and "> 4.75 (p ≈ " in first
    assert "scheme spoa-robust" in second and key_fingerprint(Key.load(robust).secret) in second
    out = meshmark_cli("meshmark detect ellipsoid.ply --key-file robust.key", work)
    assert out.returncode == 0 and out.stdout.startswith("not marked: z = ")
    # the scheme and parameters came from the file: the same as spoa-robust's defaults
    result = meshmark.detect(meshmark.load(work / "marked.ply"), Key.load(robust))
    assert result.detected and result.scheme == "spoa-robust"


@pytest.mark.filterwarnings("ignore:a plain key records no settings")  # settings given on purpose
def test_the_key_file_secret_embeds_the_watermark_of_the_same_text_as_a_plain_key(tmp_path, work):
    assert meshmark_cli("meshmark keygen k.key --scheme spoa --param t_deg=1.2", tmp_path).returncode == 0
    secret = json.loads((tmp_path / "k.key").read_text())["secret"]
    bunny = work / "bunny.off"
    assert meshmark_cli(f"meshmark embed {bunny} a.ply --key-file k.key", tmp_path).returncode == 0
    out = meshmark_cli(f"meshmark embed {bunny} b.ply --scheme spoa --param t_deg=1.2", tmp_path,
                       env={"MESHMARK_KEY": secret})
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "a.ply").read_bytes() == (tmp_path / "b.ply").read_bytes()
    mesh = data.load("bunny-small")
    by_key = meshmark.embed(mesh, Key.load(tmp_path / "k.key"))[0]
    assert np.array_equal(by_key.vertices, meshmark.embed(mesh, secret, "spoa", t_deg=1.2)[0].vertices)


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        ("--scheme spoa", ["--scheme spoa", "records scheme = spoa-robust"]),
        ("--param t_deg=1.4", ["--param t_deg=1.4", "records t_deg = 0.5"]),
        ("--param frame=vertex", ["--param frame=vertex", "records frame = 'area'"]),
    ],
)
def test_a_scheme_or_parameter_that_disagrees_with_the_key_file_is_an_error_naming_both(work, robust, flags,
                                                                                     named):
    for command in (f"meshmark detect marked.ply --key-file robust.key {flags}",
                    f"meshmark embed ellipsoid.ply again.ply --key-file robust.key {flags}"):
        error = one_line_error(meshmark_cli(command, work))
        assert all(text in error for text in named) and "robust.key" in error and "leave it out" in error
    assert not (work / "again.ply").exists()


def test_detection_only_settings_may_still_be_given_beside_a_key_file(work, robust):
    out = meshmark_cli("meshmark detect marked.ply --key-file robust.key --p-fa 1e-3 --n-reference 64 "
                       "--param statistic=tail-mean --json", work)
    assert out.returncode == 0, out.stderr
    payload = json.loads(out.stdout)
    assert payload["detected"] and payload["p_fa"] == 1e-3
    assert payload["scheme_params"]["statistic"] == "tail-mean"


def test_a_plain_key_file_the_environment_and_key_keep_working(tmp_path, work):
    (tmp_path / "plain.txt").write_text(f"{PLAIN}\n")
    bunny = work / "bunny.off"
    assert meshmark_cli(f"meshmark embed {bunny} m.ply --key-file plain.txt", tmp_path).returncode == 0
    for command, env in ((f"meshmark detect m.ply --key {PLAIN}", None),
                         ("meshmark detect m.ply", {"MESHMARK_KEY": PLAIN}),
                         ("meshmark detect m.ply --key-file plain.txt", None)):
        out = meshmark_cli(command + " --n-reference 32", tmp_path, env=env)
        assert out.returncode == 0 and out.stdout.startswith("marked: "), (command, out.stderr)
    out = meshmark_cli("meshmark detect m.ply --key-file plain.txt --param t_deg=0.7", tmp_path)
    assert out.stdout.startswith("not marked: ") and "records no scheme or settings" in out.stdout


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ("", "the key file is empty"),
        ('{"meshmark_key": 1, "secret": "x"', "invalid JSON at line 1"),
        ('{"meshmark_key": 2, "secret": "x", "scheme": "spoa", "params": {}}', '"meshmark_key": 1'),
        ('{"meshmark_key": 1, "secret": "abcdefghijklmnopq", "scheme": "spoa", "params": {}, "sceme": 1}',
         "unknown field 'sceme' (did you mean scheme?)"),
        ('{"meshmark_key": 1, "secret": "abcdefghijklmnopq", "scheme": "spoa", "params": {}, '
         '"fingerprint": "0000000000000000"}', "fingerprint does not match its secret"),
        ('{"meshmark_key": 1, "secret": "abcdefghijklmnopq", "scheme": "spoa", "params": {"t_deg": 200}}',
         "t_deg = 200 is out of range"),
    ],
)
def test_a_bad_key_file_is_a_one_line_error_naming_it(tmp_path, content, problem):
    (tmp_path / "bad.key").write_text(content)
    error = one_line_error(meshmark_cli("meshmark detect bunny-small --key-file bad.key", tmp_path))
    assert "bad.key" in error and problem in error
    with pytest.raises(KeyFileError, match="bad.key"):
        Key.load(tmp_path / "bad.key")


def test_a_missing_key_file_or_one_that_is_not_a_regular_file_is_refused(tmp_path):
    error = one_line_error(meshmark_cli("meshmark detect bunny-small --key-file absent.key", tmp_path))
    assert "absent.key: no such key file; make one with meshmark keygen absent.key" in error
    os.mkfifo(tmp_path / "pipe.key")  # reading it would block for ever
    out = meshmark_cli("meshmark detect bunny-small --key-file pipe.key", tmp_path, timeout=60)
    error = one_line_error(out)
    assert "pipe.key: not a regular file" in error


# ---- the embedding verifies itself --------------------------------------------------------------------
def test_an_embedding_that_its_own_detection_does_not_find_writes_nothing_and_says_why(work):
    out = meshmark_cli(f"meshmark embed bunny.off weak.ply --key {PLAIN} --param b=100", work)
    error = one_line_error(out)
    assert "weak.ply was not written: nothing was embedded: b = 100 leaves no vertex in the tails" in error
    assert "use a smaller b (default 0.6)" in error and not (work / "weak.ply").exists()
    # a mark too weak for the mesh: not found, and what would make it stronger
    error = one_line_error(meshmark_cli(f"meshmark embed bunny.off weak.ply --key {PLAIN} "
                                        "--scheme spoa-robust --param strength=0.002", work))
    assert "not found in the marked mesh" in error and "z = " in error and "strength nearer 1" in error
    assert not list(work.glob("*weak*"))


#: a key whose spoa-robust mark on Spot (2,930 vertices) is found, at z ~ 10, below WEAK_SCORE
SPOT_WEAK_KEY = "weak-check-0"


def test_a_mark_found_but_weaker_than_the_scheme_asks_is_refused_unless_allowed(work):
    from meshmark.schemes.spoa_robust import SpoaRobust

    command = f"meshmark embed spot weak.obj --key {SPOT_WEAK_KEY} --scheme spoa-robust"
    error = one_line_error(meshmark_cli(command, work))
    assert "weak.obj was not written: the mark is weak on this mesh: z = " in error
    assert f"below the {SpoaRobust.WEAK_SCORE:g} that spoa-robust asks" in error and "--allow-weak" in error
    assert "spoa gives the stronger mark" in error and not list(work.glob("*weak*"))
    out = meshmark_cli(command + " --allow-weak --json", work)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["verified"] is True and report["threshold"] < report["score"] < SpoaRobust.WEAK_SCORE
    # the API: the same refusal, and allow_weak
    with pytest.raises(EmbedVerificationError, match="the mark is weak on this mesh"):
        meshmark.embed(data.load("spot"), SPOT_WEAK_KEY, scheme="spoa-robust")
    marked, report = meshmark.embed(data.load("spot"), SPOT_WEAK_KEY, scheme="spoa-robust", allow_weak=True)
    assert report.verified and report.score < SpoaRobust.WEAK_SCORE
    # spoa asks nothing beyond being found: the same key's spoa mark on Spot is written
    assert meshmark_cli(f"meshmark embed spot s.obj --key {SPOT_WEAK_KEY}", work).returncode == 0
    # and meshmark schemes says what spoa-robust refuses
    described = meshmark_cli("meshmark schemes spoa-robust", work).stdout
    assert f"refuses: a mark that its embedding finds below z = {SpoaRobust.WEAK_SCORE:g}" in described


def test_the_embed_report_gives_the_z_score_reached(work):
    out = meshmark_cli(f"meshmark embed bunny.off m.ply --key {PLAIN}", work)
    assert out.returncode == 0 and "verified: z = " in out.stdout.splitlines()[1]
    out = meshmark_cli(f"meshmark embed bunny.off m.ply --key {PLAIN} --json", work)
    report = json.loads(out.stdout)
    assert report["verified"] is True and report["score"] > report["threshold"] > 4.7
    assert report["key_fingerprint"] == key_fingerprint(PLAIN) and PLAIN not in out.stdout


@pytest.mark.filterwarnings("ignore:a plain key records no settings")  # settings given on purpose
def test_the_api_raises_the_same_error_unless_verify_is_false(small_bunny):
    with pytest.raises(EmbedVerificationError, match="b = 100 leaves no vertex in the tails") as caught:
        meshmark.embed(small_bunny, PLAIN, "spoa", b=100)
    assert caught.value.report.moved_vertices == 0 and not caught.value.report.verified
    marked, report = meshmark.embed(small_bunny, PLAIN, "spoa", verify=False, b=100)
    assert report.moved_vertices == 0 and not report.verified and np.isnan(report.score)
    marked, report = meshmark.embed(small_bunny, PLAIN)
    assert report.verified and report.score == pytest.approx(meshmark.detect(marked, PLAIN).score)


def test_a_lossy_output_is_verified_as_the_file_holds_it(work):
    out = meshmark_cli(f"meshmark embed bunny.off m.stl --key {PLAIN} --allow-lossy", work)
    assert out.returncode == 0, out.stderr
    assert "float32" in out.stdout.splitlines()[0] and "verified: z = " in out.stdout
    assert (work / "m.stl").is_file() and not list(work.glob(".meshmark-*"))
    out = meshmark_cli("meshmark attack m.stl a.stl --attack noise:60 --allow-lossy", work)
    assert out.returncode == 0 and "warning: a.stl: coordinates stored as float32" in out.stdout


# ---- detect: the verdict first ------------------------------------------------------------------------
def test_detect_prints_a_one_line_verdict_first_and_orientation_internals_only_in_json(work, robust):
    out = meshmark_cli("meshmark detect marked.ply --key-file robust.key", work)
    assert re.fullmatch(r"marked: z = \d+\.\d > 4\.75 \(p ≈ \de-\d+\)", out.stdout.splitlines()[0])
    assert "oriented" not in out.stdout and "axis" not in out.stdout
    assert "ratio -0." in out.stdout and "statistic tail-contrast" in out.stdout  # the default's statistic
    full = json.loads(meshmark_cli("meshmark detect marked.ply --key-file robust.key --json", work).stdout)
    fields = set(meshmark.DetectionResult.__dataclass_fields__)
    assert fields <= set(full) and {"orientation", "null_mean", "raw_score"} <= set(full)
    assert full["verdict"] == out.stdout.splitlines()[0]


# ---- the Python API ---------------------------------------------------------------------------------
def test_key_generate_save_load_and_settings(tmp_path, small_bunny):
    key = Key.generate(scheme="spoa", b=0.5)
    assert key.scheme == "spoa" and key.params == get_scheme("spoa", b=0.5).params
    assert key.secret not in repr(key) and key.fingerprint in repr(key)
    key.save(tmp_path / "k.key")
    assert stat.S_IMODE((tmp_path / "k.key").stat().st_mode) == 0o600
    with pytest.raises(KeyFileError, match="exists"):
        key.save(tmp_path / "k.key")
    loaded = Key.load(tmp_path / "k.key")
    assert loaded == key and loaded.path == str(tmp_path / "k.key")
    marked, report = meshmark.embed(small_bunny, loaded)
    assert report.params["b"] == 0.5 and meshmark.detect(marked, key).detected
    with pytest.raises(KeyFileError, match=r"scheme 'poa' disagrees with the key file .*records scheme = "):
        meshmark.detect(marked, loaded, "poa")
    with pytest.raises(KeyFileError, match=r"b=0.6 disagrees with the key, which records b = 0.5"):
        meshmark.embed(small_bunny, key, b=0.6)
    (tmp_path / "plain.txt").write_text("  a-plain-key-0123456789  \n\n")
    plain = Key.load(tmp_path / "plain.txt")
    assert plain.secret == "a-plain-key-0123456789" and plain.settings is None
    (tmp_path / "two.txt").write_text("a-plain-key-0123456789\nsecond line\n")
    with pytest.raises(KeyFileError, match="two.txt: not a key file: .* this file has 2 lines"):
        Key.load(tmp_path / "two.txt")
