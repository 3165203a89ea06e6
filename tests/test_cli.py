"""The command line: embed / detect / info / attack, exit codes and one-line errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from experiments.cli import main
from meshmark import data
from meshmark.io import load


def run_cli(capsys, *argv: str):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def small_off(tmp_path):
    path = tmp_path / "small.off"
    shutil.copy(data.path("bunny-small"), path)
    return path


def test_embed_detect_round_trip(capsys, tmp_path, small_off):
    out = tmp_path / "marked.ply"
    code, text, err = run_cli(capsys, "embed", str(small_off), str(out), "--key", "k1",
                              "--param", "t_deg=1.4", "--param", "b=0.6")
    assert code == 0, err
    assert "SNR" in text and out.exists()
    marked = load(out)
    assert marked.vertices.dtype == np.float64
    assert np.array_equal(marked.faces, load(small_off).faces)
    code, text, err = run_cli(capsys, "detect", str(out), "--key", "k1", "--json",
                              "--n-reference", "64")
    assert code == 0, err
    payload = json.loads(text)
    assert {"score", "detected", "threshold", "scheme"} <= payload.keys()
    assert payload["detected"] is True and payload["scheme"] == "spoa"
    code, text, _ = run_cli(capsys, "detect", str(small_off), "--key", "k1", "--json",
                            "--n-reference", "64")
    assert code == 0 and json.loads(text)["detected"] is False  # ran, nothing detected: still 0


def test_key_from_file_and_environment(capsys, tmp_path, small_off, monkeypatch):
    out = tmp_path / "m.npz"
    key_file = tmp_path / "key.txt"
    key_file.write_text("secret-key\n")
    assert run_cli(capsys, "embed", str(small_off), str(out), "--key-file", str(key_file))[0] == 0
    monkeypatch.setenv("MESHMARK_KEY", "secret-key")
    code, text, _ = run_cli(capsys, "detect", str(out), "--json", "--n-reference", "32")
    assert code == 0 and json.loads(text)["detected"] is True
    monkeypatch.delenv("MESHMARK_KEY")
    code, _, err = run_cli(capsys, "detect", str(out))
    assert code == 2 and "no key given" in err


def test_info(capsys, small_off):
    code, text, _ = run_cli(capsys, "info", str(small_off), "--json")
    info = json.loads(text)
    assert code == 0
    assert info["vertices"] == 3485 and info["faces"] == 6966 and info["watertight"] is True
    assert len(info["frame_vertex"]["eigenvalues"]) == 3


def test_attack_chain(capsys, tmp_path, small_off):
    out = tmp_path / "att.ply"
    code, text, err = run_cli(capsys, "attack", str(small_off), str(out), "--attack", "noise:60",
                              "--attack", "quantize:10", "--seed", "3", "--json")
    assert code == 0, err
    facts = json.loads(text)["facts"]
    assert [f["attack"] for f in facts] == ["noise", "quantize"]
    code, _, err = run_cli(capsys, "attack", str(small_off), str(tmp_path / "x.ply"),
                           "--attack", "simplify", "--level", "2.0")
    assert code == 2 and err.count("\n") == 1 and "simplify" in err


@pytest.mark.parametrize(
    "content, match",
    [
        (b"", "empty"),
        (b"this is not a mesh at all\n", "small.off"),
        (b"OFF\n3 1 0\n0 0 0\n1 0 0\nnan 1 0\n3 0 1 2\n", "NaN"),
        (b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "vertex 7"),
    ],
)
def test_bad_input_one_line_error(capsys, tmp_path, content, match):
    bad = tmp_path / "small.off"
    bad.write_bytes(content)
    out = tmp_path / "out.ply"
    code, _, err = run_cli(capsys, "embed", str(bad), str(out), "--key", "k")
    assert code == 2
    assert err.startswith("meshmark: error:") and err.count("\n") == 1
    assert match.lower() in err.lower()
    assert not out.exists()


def test_unknown_extension_and_output_equals_input(capsys, tmp_path, small_off):
    weird = tmp_path / "mesh.xyz"
    weird.write_text("1 2 3\n")
    code, _, err = run_cli(capsys, "info", str(weird))
    assert code == 2 and "mesh.xyz" in err
    before = small_off.read_bytes()
    code, _, err = run_cli(capsys, "embed", str(small_off), str(small_off), "--key", "k")
    assert code == 2 and "overwrite the input" in err
    assert small_off.read_bytes() == before


def test_degenerate_frame_error(capsys, tmp_path):
    out = tmp_path / "s.ply"
    code, _, err = run_cli(capsys, "embed", str(data.path("sphere")), str(out), "--key", "k")
    assert code == 2 and "principal axis is ill-defined" in err and not out.exists()


def test_usage_error_exit_code():
    result = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "embed"], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr


def test_drift_measures_each_frame_and_writes_csv(capsys, tmp_path, small_off):
    csv = tmp_path / "drift.csv"
    code, text, err = run_cli(capsys, "drift", str(small_off), "bunny-small", "--levels", "0,0.6",
                              "--frames", "vertex,area", "--csv", str(csv), "--json")
    assert code == 0, err
    rows = json.loads(text)["rows"]
    assert [(r["level"], r["kind"]) for r in rows[:4]] == [(0.0, "vertex"), (0.0, "area"), (0.6, "vertex"),
                                                           (0.6, "area")]
    assert all(r["axis_drift_deg"] == 0.0 and r["centre_shift"] == 0.0 for r in rows if r["level"] == 0.0)
    removed = {r["kind"]: r for r in rows[:4] if r["level"] == 0.6}
    assert removed["vertex"]["vertices"] < 0.5 * load(small_off).n_vertices
    # the surface moments hold where the vertex mean moves with the sampling density
    assert 0 < removed["area"]["axis_drift_deg"] < removed["vertex"]["axis_drift_deg"]
    assert csv.read_text().startswith("mesh,level,vertices,kind,axis_drift_deg,centre_shift,note")
    code, text, err = run_cli(capsys, "drift", str(small_off), "--levels", "0.5")
    assert code == 0 and "| volume |" in text.splitlines()[0]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--levels", "0.5,1.5"], "0 to 0.9"),
        (["--levels", "half"], "comma-separated numbers"),
        (["--frames", "vertex,solid"], "frame kinds must be some of"),
    ],
)
def test_drift_bad_options_are_one_line_errors(capsys, small_off, argv, message):
    code, text, err = run_cli(capsys, "drift", str(small_off), *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1 and not text
