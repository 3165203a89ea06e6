"""Hostile use: resource limits, the detection time limit, weak keys, and keys kept out of sight.

* :mod:`meshmark.limits`: :class:`Limits` defaults and ``MESHMARK_*`` variables,
  :func:`time_limit` (SIGALRM; a no-op off the main thread), :func:`weak_key_warning`.
* No key string appears in an embed report, a detection result, a written mesh, an
  exception message, the CLI's output (``--key``, ``--key-file``, ``MESHMARK_KEY``) or
  an experiment's result files (which carry key fingerprints).  Where code outside
  these files still misses a requirement the test is a strict xfail naming the fix,
  so it turns into a failure the day the fix lands and the mark must go.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

import meshmark
from meshmark import data
from meshmark.errors import MeshmarkError
from meshmark.io import load, save
from meshmark.keys import key_fingerprint, weak_key_warning
from meshmark.limits import (
    ENV_VARIABLES,
    LimitExceededError,
    Limits,
    MeshLimitError,
    time_limit,
)
from meshmark.mesh import Mesh

REPO = Path(__file__).resolve().parents[1]
# Keys chosen so that their text cannot occur by accident in numbers or names.
KEYS = ["Hostile-Key-9f3c2a7e41", "ключ-секрет-Ω-2718281828", 91827364554637281946]


def needles(key) -> list[bytes]:
    """Byte strings whose presence means the key leaked (UTF-8 and JSON-escaped forms)."""
    text = str(key)
    forms = {text.encode(), json.dumps(text).strip('"').encode()}
    return sorted(forms)


def assert_no_key(blob: str | bytes, key, where: str) -> None:
    raw = blob.encode() if isinstance(blob, str) else blob
    for needle in needles(key):
        assert needle not in raw, f"the key leaks into {where}"


@pytest.fixture(scope="module")
def small() -> Mesh:
    return data.load("bunny-small")


# ============================================================================ Limits


def test_limit_defaults_and_environment_variables():
    assert Limits.from_env({}) == Limits()
    assert set(ENV_VARIABLES) == {"max_vertices", "max_faces", "max_bytes", "max_line_bytes",
                                  "max_gzip_ratio", "detect_seconds"}
    limits = Limits.from_env({
        "MESHMARK_MAX_VERTICES": "1000", "MESHMARK_MAX_FACES": " 2000 ",
        "MESHMARK_MAX_BYTES": "512M", "MESHMARK_MAX_LINE_BYTES": "64KiB",
        "MESHMARK_MAX_GZIP_RATIO": "50", "MESHMARK_DETECT_SECONDS": "2.5",
        "MESHMARK_UNRELATED": "x",
    })
    assert (limits.max_vertices, limits.max_faces, limits.max_bytes, limits.max_line_bytes) == (
        1000, 2000, 512 * 2**20, 64 * 2**10)
    assert (limits.max_gzip_ratio, limits.detect_seconds) == (50.0, 2.5)
    assert Limits.from_env({"MESHMARK_DETECT_SECONDS": "0"}).detect_seconds is None
    assert Limits.from_env({"MESHMARK_MAX_FACES": ""}).max_faces == Limits().max_faces  # unset
    # keyword overrides beat the environment
    assert Limits.from_env({"MESHMARK_MAX_VERTICES": "10"}, max_vertices=20).max_vertices == 20


@pytest.mark.parametrize("variable, value", [
    ("MESHMARK_MAX_VERTICES", "-5"), ("MESHMARK_MAX_FACES", "ten"), ("MESHMARK_MAX_BYTES", "1.5G"),
    ("MESHMARK_DETECT_SECONDS", "soon"), ("MESHMARK_DETECT_SECONDS", "-1"),
    ("MESHMARK_MAX_GZIP_RATIO", "big"), ("MESHMARK_MAX_GZIP_RATIO", "0.5"),
])
def test_bad_environment_values_are_one_line_errors_naming_the_variable(variable, value):
    with pytest.raises(LimitExceededError) as info:
        Limits.from_env({variable: value})
    message = str(info.value)
    assert "\n" not in message
    assert variable in message or variable.removeprefix("MESHMARK_").lower() in message
    assert isinstance(info.value, MeshmarkError)


@pytest.mark.parametrize("field, value", [("max_vertices", -1), ("max_faces", 1.5), ("max_bytes", True),
                                          ("max_gzip_ratio", 0), ("detect_seconds", float("nan"))])
def test_limits_refuse_nonsense_values(field, value):
    with pytest.raises(LimitExceededError, match=field):
        Limits(**{field: value})


def test_limits_object_drives_load(tmp_path):
    path = tmp_path / "tri.off"
    path.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n")
    assert load(path, limits=Limits(max_vertices=4, max_faces=2)).n_faces == 2
    for limits, name in ((Limits(max_vertices=3), "max_vertices=3"), (Limits(max_faces=1), "max_faces=1"),
                         (Limits(max_bytes=20), "max_bytes=20"),
                         (Limits(max_line_bytes=4), "max_line_bytes=4")):
        with pytest.raises(MeshLimitError, match=name) as info:
            load(path, limits=limits)
        assert isinstance(info.value, LimitExceededError) and isinstance(info.value, meshmark.MeshFormatError)
        assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


# ======================================================================== time limit


def _busy(seconds: float) -> int:
    end, spins = time.perf_counter() + seconds, 0
    while time.perf_counter() < end:
        spins += 1
    return spins


def test_time_limit_stops_a_long_computation_with_a_one_line_error():
    started = time.perf_counter()
    with pytest.raises(LimitExceededError) as info, time_limit(0.2, what="the test loop"):
        _busy(5.0)
    elapsed = time.perf_counter() - started
    assert 0.15 < elapsed < 1.5
    message = str(info.value)
    assert message.startswith("the test loop took longer than the time limit of 0.2 s")
    assert "\n" not in message and "MESHMARK_DETECT_SECONDS" in message
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0  # nothing left armed


def test_time_limit_lets_fast_work_finish_and_restores_the_handler():
    before = signal.getsignal(signal.SIGALRM)
    with time_limit(2.0):
        assert _busy(0.01) > 0
    assert signal.getsignal(signal.SIGALRM) is before
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0
    for no_limit in (None, 0):
        with time_limit(no_limit):
            _busy(0.05)


def test_time_limit_nested_keeps_the_shorter_and_rearms_the_outer():
    with pytest.raises(LimitExceededError, match="outer"), time_limit(0.3, what="outer"):
        with time_limit(10.0, what="inner"):  # the outer one still fires first
            _busy(5.0)
    with time_limit(10.0, what="outer"):
        with pytest.raises(LimitExceededError, match="inner"), time_limit(0.1, what="inner"):
            _busy(5.0)
        left = signal.getitimer(signal.ITIMER_REAL)[0]
        assert 8.0 < left <= 10.0  # the outer limit is armed again with what is left of it
    assert signal.getitimer(signal.ITIMER_REAL)[0] == 0


def test_time_limit_is_a_no_op_off_the_main_thread():
    outcome: list[object] = []

    def worker():
        try:
            with time_limit(0.05):
                _busy(0.3)
            outcome.append("finished")
        except BaseException as exc:  # noqa: BLE001 - reported below
            outcome.append(exc)

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join(5)
    assert outcome == ["finished"]


def test_detection_under_a_time_limit(small):
    marked, _ = meshmark.embed(small, KEYS[0])
    with pytest.raises(LimitExceededError, match="detection took longer"):
        with Limits(detect_seconds=0.002).time_limit():
            meshmark.detect(marked, KEYS[0], n_reference=4096)
    with Limits(detect_seconds=60).time_limit():
        assert meshmark.detect(marked, KEYS[0], n_reference=32).detected


# ========================================================================= weak keys

WEAK = ["test", "password", "secret", "Password123!", "mysecretkey2024", "SECRET_KEY_1234", 42, 7,
        "123456789012345", "aaaaaaaaaaaaaaaa", "abababababababab", "abc123abc123", "qwerty-2026-qwerty",
        "a1b2c3d4e5f6", "k3y!x", -12345]
STRONG = ["p7Zq-Lm2x-9Rwe-Tk4b", "correct horse battery staple", KEYS[0], KEYS[1], 2**80,
          "84720193847561029384", "alice-2026-\u00e9t\u00e9-zebra-quartz"]


@pytest.mark.parametrize("key", WEAK, ids=[repr(k) for k in WEAK])
def test_weak_keys_warn_in_one_line_without_repeating_the_key(key):
    message = weak_key_warning(key)
    assert message is not None
    assert "\n" not in message and message.startswith("the watermark key")
    if len(str(key)) >= 4:  # (the advice after ';' is fixed text: it may say "secrets")
        assert str(key) not in message.split(";")[0]


@pytest.mark.parametrize("key", STRONG, ids=[repr(k)[:20] for k in STRONG])
def test_strong_keys_do_not_warn(key):
    assert weak_key_warning(key) is None


def test_random_keys_do_not_warn():
    import secrets

    assert all(weak_key_warning(secrets.token_urlsafe(16)) is None for _ in range(200))


# ============================================================ keys in library outputs


@pytest.mark.parametrize("key", KEYS, ids=["ascii", "unicode", "int"])
def test_reports_results_and_meshes_carry_no_key(small, key, tmp_path):
    marked, report = meshmark.embed(small, key)
    assert_no_key(json.dumps(report.to_dict(), default=str, ensure_ascii=False), key, "the EmbedReport")
    assert_no_key(repr(report), key, "repr(EmbedReport)")
    assert_no_key(marked.name + " ".join(marked.notes), key, "the marked mesh's name/notes")
    result = meshmark.detect(marked, key, n_reference=32)
    assert result.detected  # the key really was used
    assert_no_key(json.dumps(result.to_dict(), default=str, ensure_ascii=False), key, "the DetectionResult")
    assert_no_key(repr(result), key, "repr(DetectionResult)")
    for filename, options in (("m.ply", {}), ("m-ascii.ply", {"binary": False}), ("m.off", {}),
                              ("m.obj", {}), ("m.npz", {}), ("m.stl", {"allow_lossy": True}),
                              ("m.obj.gz", {})):
        path = tmp_path / filename
        save(marked, path, **options)
        content = path.read_bytes()
        if filename.endswith(".gz"):
            import gzip

            content = gzip.decompress(content)
        assert_no_key(content, key, f"a written {filename}")
    fingerprint = key_fingerprint(key)
    assert len(fingerprint) == 16 and str(key) not in fingerprint


def _bad_calls(small: Mesh):
    tiny = Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
                np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]), name="tiny")
    flat = Mesh(np.c_[np.random.default_rng(0).random((50, 2)), np.zeros(50)], np.zeros((0, 3)),
                name="flat")
    return {
        "embed t_deg": lambda key: meshmark.embed(small, key, t_deg=-1),
        "embed b": lambda key: meshmark.embed(small, key, b=-1),
        "embed operator": lambda key: meshmark.embed(small, key, operator="no-such-operator"),
        "embed unknown parameter": lambda key: meshmark.embed(small, key, colour="red"),
        "embed scheme": lambda key: meshmark.embed(small, key, scheme="no-such-scheme"),
        "embed tiny mesh": lambda key: meshmark.embed(tiny, key),
        "embed flat mesh": lambda key: meshmark.embed(flat, key, scheme="poa"),
        "detect p_fa": lambda key: meshmark.detect(small, key, p_fa=0.9),
        "detect n_reference": lambda key: meshmark.detect(small, key, n_reference=3),
        "detect tiny mesh": lambda key: meshmark.detect(tiny, key),
        "embed not a mesh": lambda key: meshmark.embed("bunny.off", key),
    }


@pytest.mark.parametrize("key", KEYS, ids=["ascii", "unicode", "int"])
def test_errors_from_embed_and_detect_do_not_repeat_the_key(small, key):
    raised = 0
    for what, call in _bad_calls(small).items():
        try:
            call(key)
        except Exception as exc:  # noqa: BLE001 - every error type is checked for the key
            raised += 1
            assert_no_key(f"{exc} {exc!r} {exc.args!r}", key, f"the error of {what}")
    assert raised == len(_bad_calls(small))  # the calls really are bad


# ====================================================================== the CLI


def _cli(argv: list[str], capsys) -> tuple[int, str]:
    from experiments.cli import main

    try:
        status = main(argv)
    except SystemExit as exc:  # --help, argparse usage errors
        status = int(exc.code or 0)
    captured = capsys.readouterr()
    return status, captured.out + captured.err


@pytest.mark.parametrize("source", ["--key", "--key-file", "MESHMARK_KEY"])
@pytest.mark.parametrize("key", KEYS[:2], ids=["ascii", "unicode"])
def test_cli_outputs_carry_no_key(tmp_path, monkeypatch, capsys, source, key):
    monkeypatch.delenv("MESHMARK_KEY", raising=False)
    if source == "--key":
        key_args = ["--key", key]
    elif source == "--key-file":
        key_file = tmp_path / "owner.key"
        key_file.write_text(key + "\n", encoding="utf-8")
        key_args = ["--key-file", str(key_file)]
    else:
        monkeypatch.setenv("MESHMARK_KEY", key)
        key_args = []
    marked = tmp_path / "marked.ply"
    runs = [
        (["embed", "bunny-small", str(marked), *key_args], 0),
        (["embed", "bunny-small", str(tmp_path / "m2.off"), *key_args, "--json"], 0),
        (["detect", str(marked), *key_args, "--n-reference", "32"], 0),
        (["detect", str(marked), *key_args, "--n-reference", "32", "--json"], 0),
        (["detect", str(tmp_path / "missing.ply"), *key_args], 2),
        (["detect", str(marked), *key_args, "--p-fa", "0.9"], 2),
        (["embed", "bunny-small", str(tmp_path / "m3.ply"), *key_args, "--param", "t_deg=-1"], 2),
        (["embed", str(marked), str(marked), *key_args], 2),
    ]
    for argv, expected in runs:
        status, output = _cli(argv, capsys)
        assert status == expected, (argv, output)
        assert_no_key(output, key, f"the output of `meshmark {' '.join(argv[:1])}` with {source}")
        if argv[0] == "detect" and expected == 0 and "--json" in argv:
            assert json.loads(output)["detected"] is True  # the key really reached detection
    assert_no_key(marked.read_bytes(), key, "the mesh written by the CLI")
    assert_no_key((tmp_path / "m2.off").read_bytes(), key, "the mesh written by the CLI")


def test_cli_key_file_errors_name_the_file_not_the_key(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("MESHMARK_KEY", raising=False)
    status, output = _cli(["detect", "bunny-small", "--key-file", str(tmp_path / "absent.key")], capsys)
    assert status == 2 and "absent.key" in output and "\n" == output[-1] and output.count("\n") == 1
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    status, output = _cli(["detect", "bunny-small", "--key-file", str(empty)], capsys)
    assert status == 2 and "empty" in output
    status, output = _cli(["detect", "bunny-small"], capsys)
    assert status == 2 and "--key-file" in output and "MESHMARK_KEY" in output


def test_cli_help_points_to_key_file_and_environment(capsys):
    for command in ("embed", "detect"):
        status, output = _cli([command, "--help"], capsys)
        flat = " ".join(output.split())
        assert status == 0
        assert "--key-file" in flat and "MESHMARK_KEY" in flat and "shell history" in flat


def test_cli_embed_warns_on_a_weak_key(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("MESHMARK_KEY", raising=False)
    status, output = _cli(["embed", "bunny-small", str(tmp_path / "m.ply"), "--key", "test"], capsys)
    assert status == 0
    assert weak_key_warning("test") in " ".join(output.split())


def test_library_embed_warns_on_a_weak_key(small):
    with pytest.warns(UserWarning, match="watermark key"):
        meshmark.embed(small, "test")


# ============================================================ experiment outputs


@pytest.fixture(scope="module")
def tiny_experiment(tmp_path_factory) -> tuple[Path, list[str], str]:
    """configs/smoke.yaml with 4 + 4 keys, run serially into a temporary directory."""
    from experiments.runner import run
    from experiments.trials import correct_key, wrong_key

    folder = tmp_path_factory.mktemp("experiment")
    config = yaml.safe_load((REPO / "configs" / "smoke.yaml").read_text())
    config["keys"] = {**config["keys"], "correct": 4, "wrong": 4, "per_task": 4}
    config["executor"] = {"kind": "serial", "workers": 1}
    path = folder / "tiny.yaml"
    path.write_text(yaml.safe_dump(config))
    out = folder / "results"
    import contextlib
    import io

    printed = io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed):
        run(path, out_dir=out, progress=False, verbose=True, figures=False)
    seed = config["keys"]["seed"]
    keys = [correct_key(seed, i) for i in range(4)] + [wrong_key(seed, j) for j in range(4)]
    return out, keys, printed.getvalue()


def _parquet_text(path: Path) -> str:
    frame = pd.read_parquet(path)
    return frame.astype(str).to_csv(index=False)


def test_experiment_summary_files_and_console_carry_no_key(tiny_experiment):
    out, keys, printed = tiny_experiment
    assert (out / "run.json").is_file() and (out / "table.csv").is_file()
    for key in keys:
        for name in ("run.json", "table.csv", "table.md"):
            assert_no_key((out / name).read_bytes(), key, name)
        assert_no_key(printed, key, "the runner's console output")


def test_experiment_trials_carry_fingerprints_not_keys(tiny_experiment):
    out, keys, _ = tiny_experiment
    tables = {"trials.csv": (out / "trials.csv").read_text()}
    tables["trials.parquet"] = _parquet_text(out / "trials.parquet")
    for shard in sorted((out / "shards").glob("*.parquet")):
        tables[f"shards/{shard.name}"] = _parquet_text(shard)
    assert len(tables) >= 3
    for key in keys:
        for name, text in tables.items():
            assert_no_key(text, key, name)
    trials = pd.read_parquet(out / "trials.parquet")
    fingerprints = {key_fingerprint(key) for key in keys}
    assert set(trials["key_id"]) == fingerprints
    assert set(trials["embedded_key"]) - {""} <= fingerprints


def test_experiment_trials_tell_keys_apart(tiny_experiment):
    """Whatever replaces the key strings, rows of different keys must stay distinguishable."""
    out, keys, _ = tiny_experiment
    trials = pd.read_parquet(out / "trials.parquet")
    ids = trials.groupby(["key_kind", "key_index"])["key_id"].nunique()
    assert (ids == 1).all()
    assert trials["key_id"].nunique() == len(keys)  # 4 correct + 4 wrong keys, all distinct
