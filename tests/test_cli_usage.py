"""The command line as a new user meets it: options given the wrong way, keys given twice, files
that are not keys, outputs over shipped meshes, and JSON that strict parsers read."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from as_typed import meshmark_cli, one_line_error

import meshmark
from meshmark import data


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("cli-usage")
    meshmark.save(data.load("bunny-small"), folder / "bunny.off")
    (folder / "plain.key").write_text("a-plain-key-0123456789\n")
    return folder


@pytest.mark.parametrize(("command", "expected"), [
    ("meshmark detect bunny.off --keyfile plain.key",
     "unrecognized arguments: --keyfile (did you mean --key-file?)"),
    ("meshmark detect bunny.off --pfa 0.01", "(did you mean --p-fa?)"),
    ("meshmark detect bunny.off plain.key", "plain.key (did you mean --key-file plain.key?)"),
    ("meshmark detec bunny.off", "unknown command 'detec' (did you mean 'detect'?)"),
    ("meshmark embed bunny.off", "embed: the following arguments are required: output"),
])
def test_usage_mistakes_get_one_line_with_the_nearest_option(work, command, expected):
    line = one_line_error(meshmark_cli(command, work))
    assert expected in line and "see meshmark" in line


def test_attack_level_given_apart(work):
    apart = meshmark_cli("meshmark attack bunny.off apart.ply --attack noise --level 50 --seed 1", work)
    joined = meshmark_cli("meshmark attack bunny.off joined.ply --attack noise:50 --seed 1", work)
    assert apart.returncode == 0 and joined.returncode == 0, apart.stderr
    assert (work / "apart.ply").read_bytes() == (work / "joined.ply").read_bytes()
    line = one_line_error(meshmark_cli("meshmark attack bunny.off x.ply --attack noise:40 --level 50", work))
    assert "give the level once" in line


def test_attack_json_is_strict(work):
    out = meshmark_cli("meshmark attack bunny.off s.ply --attack simplify:0.2 --json", work)
    assert out.returncode == 0, out.stderr

    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    facts = json.loads(out.stdout, parse_constant=refuse)["facts"]
    assert facts[0]["snr_db"] is None  # a decimated mesh has no vertex-wise SNR


def test_key_and_key_file_together_is_an_error(work):
    line = one_line_error(meshmark_cli("meshmark detect bunny.off --key abc --key-file plain.key", work))
    assert "--key and --key-file plain.key both give a key" in line


@pytest.mark.parametrize("name", ["bunny.off", "notes.md"])
def test_a_file_of_several_lines_is_not_a_key(work, name):
    if name == "notes.md":
        (work / name).write_text("# meshmark\n\nnotes\n")
    line = one_line_error(meshmark_cli(f"meshmark embed bunny.off out.ply --key-file {name}", work))
    assert f"{name}: not a key file" in line and not (work / "out.ply").exists()


def test_no_output_over_a_shipped_mesh(work):
    shipped = data.path("bunny-small")
    before = shipped.read_bytes()
    for command in (f"meshmark embed bunny-small {shipped} --key-file plain.key",
                    f"meshmark embed bunny.off {shipped} --key-file plain.key",
                    f"meshmark attack bunny-small {shipped} --attack noise:50"):
        line = one_line_error(meshmark_cli(command, work))
        assert "would overwrite" in line, command
    assert shipped.read_bytes() == before


def test_the_api_names_a_path_given_for_a_mesh():
    with pytest.raises(meshmark.InvalidMeshError, match=r"meshmark.load\('model.ply'\)"):
        meshmark.embed("model.ply", "a-plain-key-0123456789")
    with pytest.raises(meshmark.InvalidMeshError, match="needs a meshmark Mesh, got NoneType"):
        meshmark.detect(None, "a-plain-key-0123456789")


def test_another_statistic_at_detection_takes_its_own_thresholds():
    from meshmark.keys import resolve_scheme
    from meshmark.schemes.spoa_robust import STATISTIC_THRESHOLDS

    key = meshmark.Key.generate(scheme="spoa-robust")
    assert resolve_scheme(key, detecting=True).params["thresholds"] == STATISTIC_THRESHOLDS["tail-contrast"]
    tail = resolve_scheme(key, params={"statistic": "tail"}, detecting=True)
    assert tail.params["statistic"] == "tail" and "thresholds" not in tail.params
    mean = resolve_scheme(key, params={"statistic": "tail-mean"}, detecting=True)
    assert mean.params["thresholds"] == STATISTIC_THRESHOLDS["tail-mean"]
    chosen = resolve_scheme(key, params={"statistic": "tail-mean", "thresholds": [0.3]}, detecting=True)
    assert chosen.params["thresholds"] == (0.3,)
    with pytest.raises(meshmark.KeyFileError, match="statistic='tail' disagrees with the key"):
        resolve_scheme(key, params={"statistic": "tail"})  # embedding: the key decides


def test_a_parameter_the_setting_does_not_read_is_an_error():
    from meshmark.keys import resolve_scheme

    key = meshmark.Key.generate(scheme="spoa-robust")
    for given in (key, "a-plain-key-0123456789"):
        with pytest.raises(meshmark.ConfigError, match="b=5 has no effect: statistic 'tail-contrast' reads "
                                                       "thresholds, not b"):
            resolve_scheme(given, "spoa-robust", {"b": 5}, detecting=True)
    assert resolve_scheme(key, params={"statistic": "tail", "b": 0.5}, detecting=True).params["b"] == 0.5


def test_limit_messages_name_the_option_and_a_text_file_is_no_stl(work):
    line = one_line_error(meshmark_cli("meshmark info bunny.off --max-faces 100", work))
    assert "above max_faces=100" in line and "raise it with --max-faces, MESHMARK_MAX_FACES" in line
    (work / "notes.stl").write_text("x" * 2000)  # its first 84 bytes read as a huge triangle count
    line = one_line_error(meshmark_cli("meshmark info notes.stl", work))
    assert "truncated or not an STL file" in line and "max_faces" not in line


def test_embed_counts_the_unreferenced_vertices_it_writes_back(work):
    mesh = data.load("bunny-small")
    lines = ["OFF", f"{mesh.n_vertices + 1} {mesh.n_faces} 0"]
    lines += [" ".join(repr(float(c)) for c in v) for v in mesh.vertices] + ["9 9 9"]
    lines += [f"3 {a} {b} {c}" for a, b, c in mesh.faces]
    (work / "spare.off").write_text("\n".join(lines) + "\n")
    out = meshmark_cli("meshmark embed spare.off spare-marked.off --key-file plain.key", work)
    assert out.returncode == 0, out.stderr
    assert f"({mesh.n_vertices} vertices" in out.stdout
    assert "also written as read: 1 vertex of spare.off that no face uses" in out.stdout
    assert meshmark.load(work / "spare-marked.off").source.positions.shape[0] == mesh.n_vertices + 1


def test_advice_on_a_key_files_parameters_points_to_keygen(work):
    assert meshmark_cli("meshmark keygen spoa.key --scheme spoa", work).returncode == 0
    line = one_line_error(meshmark_cli("meshmark embed sphere s.ply --key-file spoa.key", work))
    assert "lower min_eigengap" in line and "give new ones to meshmark keygen NEWKEY --scheme spoa" in line
    line = one_line_error(meshmark_cli("meshmark embed sphere s.ply --key-file plain.key", work))
    assert "lower min_eigengap" in line and "keygen" not in line


@pytest.fixture(scope="module")
def triangle(work) -> str:
    (work / "tri.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    return "tri.off"


def test_attack_messages_blame_the_attack_not_the_input(work, triangle):
    line = one_line_error(meshmark_cli(f"meshmark attack {triangle} o.off --attack crop:0.5", work))
    assert "attack crop:0.5 on tri.off (3 vertices) leaves no vertices; use a smaller level" in line
    line = one_line_error(meshmark_cli(f"meshmark attack {triangle} o.off --attack simplify:0.9", work))
    assert "try the other backend" in line and "preserve_boundary=False" not in line  # already its default
    line = one_line_error(meshmark_cli(
        f"meshmark attack {triangle} o.off --attack simplify:0.9 --param preserve_boundary=true", work))
    assert "or preserve_boundary=False" in line


def test_a_point_cloud_is_named_as_such(work):
    mesh = data.load("spot")
    meshmark.save(meshmark.Mesh(mesh.vertices, np.zeros((0, 3), np.int64)), work / "cloud.ply")
    line = one_line_error(meshmark_cli("meshmark embed cloud.ply c.ply --key-file plain.key", work))
    assert "has no faces (a point cloud); use operator=knn" in line
    out = meshmark_cli("meshmark embed cloud.ply c.ply --key-file plain.key --param operator=knn", work)
    assert out.returncode == 0, out.stderr


def test_an_attacked_file_keeps_what_the_attack_leaves_alone(work):
    out = meshmark_cli("meshmark attack spot noisy.obj --attack noise:50", work)
    assert out.returncode == 0, out.stderr
    assert "kept from spot: texture coordinates" in out.stdout
    source = data.path("spot").read_text().count("\nvt ")
    assert source > 0 and (work / "noisy.obj").read_text().count("\nvt ") == source
    out = meshmark_cli("meshmark attack spot fewer.obj --attack simplify:0.3", work)
    assert out.returncode == 0, out.stderr
    assert ("warning: the attack changed the vertices or faces, so only positions and triangles are "
            "written, not: texture coordinates") in out.stdout


@pytest.mark.parametrize(("config", "out_dir", "expected"), [
    ("configs", None, "is a directory, not a config file"),
    ("empty.yaml", None, "the config file is empty"),
    ("typo.yaml", None, "unknown attack 'simplfy' (did you mean simplify?)"),
    ("ok.yaml", "plain.key", "plain.key: is a file, not a results directory"),
])
def test_run_refuses_what_is_not_a_config_or_a_directory(work, config, out_dir, expected):
    (work / "configs").mkdir(exist_ok=True)
    (work / "empty.yaml").write_text("")
    body = ("name: x\nmeshes: [bunny-small]\nscheme: {name: spoa}\nkeys: {correct: 2, wrong: 2}\n"
            "attacks:\n  - {name: %s, levels: [0.1]}\n")
    (work / "typo.yaml").write_text(body % "simplfy")
    (work / "ok.yaml").write_text(body % "simplify")
    before = (work / "plain.key").read_bytes()
    command = f"meshmark run {config}" + (f" --out {out_dir}" if out_dir else "")
    line = one_line_error(meshmark_cli(command, work))
    assert expected in line
    assert (work / "plain.key").read_bytes() == before


@pytest.mark.parametrize(("plugin", "expected"), [
    ("raise RuntimeError('boom')\n", "plugins: importing '{path}' raised RuntimeError: boom"),
    ("def f(:\n", "plugins: '{path}' has a syntax error at line 1"),
])
def test_a_plugin_that_fails_to_import_is_one_line(work, plugin, expected):
    path = work / "bad_plugin.py"
    path.write_text(plugin)
    (work / "plugin.yaml").write_text(
        "name: p\nmeshes: [bunny-small]\nscheme: {name: spoa}\nkeys: {correct: 2, wrong: 2}\n"
        f"attacks:\n  - {{name: none}}\nplugins: [{path}]\n")
    line = one_line_error(meshmark_cli("meshmark run plugin.yaml --no-figures", work))
    assert expected.format(path=path) in line


def test_config_numbers_read_as_yaml_1_2_and_a_repeated_key_is_refused(work):
    from experiments.config import read_yaml, resolve_config

    (work / "numbers.yaml").write_text(
        "name: n\nmeshes: [bunny-small]\nscheme: {name: spoa, b: 6e-1}\nkeys: {correct: 2, wrong: 2}\n"
        "attacks:\n  - {name: noise, levels: [4e1]}\ndetector: {p_fa: 1e-6}\n")
    assert resolve_config(work / "numbers.yaml").config.scheme.model_dump()["b"] == 0.6
    assert read_yaml(work / "numbers.yaml")["attacks"][0]["levels"] == [40.0]
    (work / "twice.yaml").write_text("name: a\nkeys: {correct: 2}\nname: b\n")
    with pytest.raises(meshmark.ConfigError, match=r"the key 'name' is given twice \(lines 1 and 3\)"):
        read_yaml(work / "twice.yaml")
    (work / "pfa.yaml").write_text((work / "numbers.yaml").read_text().replace("1e-6", "0.7"))
    with pytest.raises(meshmark.ConfigError, match="p_fa"):
        resolve_config(work / "pfa.yaml")


def _tiny_config(work: Path, name: str, extra: str = "") -> str:
    (work / name).write_text("name: tiny\nmeshes: [bunny-small]\nscheme: {name: spoa}\n"
                             "keys: {correct: 2, wrong: 2}\nattacks:\n  - {name: none}\n"
                             "executor: {kind: serial}\ndetector: {n_reference: 16}\n" + extra)
    return name


def test_a_mesh_file_is_found_beside_its_config_first(work, tmp_path, monkeypatch):
    config_dir, elsewhere = tmp_path / "sub", tmp_path / "cwd"
    config_dir.mkdir()
    elsewhere.mkdir()
    meshmark.save(data.load("bunny-small"), config_dir / "m.off")
    meshmark.save(data.load("spot"), elsewhere / "m.off")
    (config_dir / "c.yaml").write_text((work / _tiny_config(work, "tiny.yaml")).read_text().replace(
        "[bunny-small]", "[m.off]"))
    from experiments.config import resolve_config

    monkeypatch.chdir(elsewhere)  # where another m.off is
    assert resolve_config(Path("../sub/c.yaml")).mesh_paths == [str((config_dir / "m.off").resolve())]


def test_run_out_and_executor_mistakes(work):
    config = _tiny_config(work, "tiny.yaml")
    (work / "notes").mkdir(exist_ok=True)
    (work / "notes" / "table.md").write_text("mine\n")
    line = one_line_error(meshmark_cli(f"meshmark run {config} --out notes", work))
    assert "notes: holds files and is not a meshmark results directory" in line
    assert (work / "notes" / "table.md").read_text() == "mine\n"
    line = one_line_error(meshmark_cli(f"meshmark run {config} --executor serial --workers 5", work))
    assert "--workers 5 with the serial executor" in line
    line = one_line_error(meshmark_cli(f"meshmark run {config} --executor local --address tcp://h:1", work))
    assert "--address applies to the dask executor, not local" in line


def test_no_reference_keys_decide_nothing(work):
    import pandas as pd

    config = _tiny_config(work, "noref.yaml")
    (work / config).write_text((work / config).read_text().replace("n_reference: 16", "n_reference: 0"))
    out = meshmark_cli(f"meshmark run {config} --out noref --no-figures", work)
    assert out.returncode == 0, out.stderr
    table = pd.read_csv(work / "noref" / "table.csv")
    assert table["pfr"].isna().all()


def test_plot_and_drift_mistakes(work):
    (work / "broken").mkdir(exist_ok=True)
    (work / "broken" / "trials.parquet").write_bytes(b"not parquet")
    line = one_line_error(meshmark_cli("meshmark plot broken", work))
    assert "broken/trials.parquet: cannot read it" in line
    out = meshmark_cli("meshmark drift bunny.off --levels 0.1,0.1 --frames vertex,vertex", work)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("| bunny.off | 10%") == 1
    line = one_line_error(meshmark_cli("meshmark drift bunny.off --levels 0.1 --csv broken", work))
    assert "broken: is a directory; give a file name to write" in line


def test_a_lossy_file_that_loses_the_mark_names_the_file_and_the_rounding(work):
    mesh = data.load("bunny-small")
    meshmark.save(mesh.with_vertices(mesh.vertices + 1e6), work / "far.ply")
    line = one_line_error(meshmark_cli("meshmark embed far.ply far.stl --key-file plain.key --allow-lossy",
                                       work))
    assert "far.stl was not written" in line and ".meshmark-" not in line
    assert "float32 rounds this mesh's coordinates by up to 0.06" in line and not (work / "far.stl").exists()


def test_operators_mistakes(work):
    line = one_line_error(meshmark_cli("meshmark operators spot --keys 0", work))
    assert "--keys 0: give at least 1 key" in line
    line = one_line_error(meshmark_cli("meshmark operators spot --keys 1 --out plain.key", work))
    assert "--out plain.key: is a file; give a directory" in line


@pytest.mark.parametrize(("attack", "expected"), [
    ("{name: noise, levels: [150], params: {mode: amplitude}}", "level 150.0 is outside the valid range for "
                                                                  "mode='amplitude'"),
    ("{name: file, params: {format: stl}}", "level 'ply32' and format='stl' disagree"),
])
def test_a_level_that_its_parameters_rule_out_fails_before_any_work(work, attack, expected):
    (work / "levels.yaml").write_text("name: lv\nmeshes: [bunny-small]\nscheme: {name: spoa}\n"
                                      f"keys: {{correct: 2, wrong: 2}}\nattacks:\n  - {attack}\n")
    line = one_line_error(meshmark_cli("meshmark run levels.yaml --out levels-out", work))
    assert "levels.yaml: attacks[0]: attack" in line and expected in line
    assert not (work / "levels-out").exists()


def test_info_reads_as_text(work):
    out = meshmark_cli("meshmark info bunny.off", work)
    assert out.returncode == 0, out.stderr
    assert "watertight: yes" in out.stdout and "{" not in out.stdout and "True" not in out.stdout
    assert "frame area: centre (" in out.stdout and "bbox diagonal: " in out.stdout
    assert "duplicate faces: 0" in out.stdout
    (work / "twice.off").write_text("OFF\n4 3 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 2 1 0\n3 0 1 3\n")
    out = meshmark_cli("meshmark info twice.off --json", work)
    assert json.loads(out.stdout)["duplicate_faces"] == 1


def test_a_report_cut_short_leaves_no_run_json_of_an_earlier_run(work, monkeypatch):
    from experiments import tables
    from experiments.runner import RunInterrupted, run

    config = work / _tiny_config(work, "report.yaml")
    out = work / "report-out"
    run(config, out_dir=out, progress=False, verbose=False, figures=False)
    assert (out / "run.json").is_file()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tables, "to_latex", interrupted)
    with pytest.raises(RunInterrupted, match="tasks are saved"):
        run(config, out_dir=out, progress=False, verbose=False, figures=False)
    assert not (out / "run.json").exists()
    monkeypatch.undo()
    run(config, out_dir=out, progress=False, verbose=False, figures=False)
    assert (out / "run.json").is_file()


def test_many_curves_get_colours_of_their_own():
    from matplotlib.colors import to_rgba

    from experiments.plots import _colours

    for n in (5, 15, 30):
        assert len({to_rgba(colour) for colour in _colours(n)[:n]}) == n

