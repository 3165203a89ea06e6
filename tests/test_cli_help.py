"""A command line that explains itself: the help texts, ``meshmark schemes`` and ``meshmark attacks``,
the ``--param`` syntax, and parameter errors that read the same from the API, a config and the
command line (each names the parameter and the value, says what is valid and points to
``meshmark schemes NAME``)."""

from __future__ import annotations

import json
import re

import pytest
import yaml
from as_typed import meshmark_cli, one_line_error

import attacks
from experiments.config import resolve_config
from meshmark.errors import ConfigError
from meshmark.schemes import get_scheme, scheme_names
from meshmark.schemes.base import scheme_class

KEY = "p7Zq-Lm2x-9Rwe-Tk4b-Vc8n"
#: what the command line knows: meshmark's own schemes and attacks (a test run in the same process may
#: have registered more)
SCHEMES = [name for name in scheme_names() if scheme_class(name).__module__.startswith("meshmark.")]
ATTACKS = [name for name in attacks.attack_names()
           if attacks.attack_info(name).function.__module__.startswith("attacks.")]


# ---- help texts -----------------------------------------------------------------------------------
def test_the_help_texts_list_every_scheme_parameter_and_attack(tmp_path):
    top = meshmark_cli("meshmark --help", tmp_path).stdout
    assert all(name in top for name in SCHEMES + ATTACKS)
    assert "keygen" in top and "schemes" in top and "attacks" in top
    for command in ("embed", "detect", "keygen", "schemes"):
        text = meshmark_cli(f"meshmark {command} --help", tmp_path).stdout
        for name in SCHEMES:
            # the scheme, then every one of its parameters (the line may wrap, indented further)
            listed = re.split(r"\n  (?=\S)", text.split(f"\n  {name}: ", 1)[1])[0]
            for spec in scheme_class(name).parameter_specs().values():
                assert f"{spec.name}=" in listed or f"{spec.name} (" in listed, (command, name, spec.name)
        words = " ".join(text.split())
        assert "operator_params.scale=0.02" in words and "comma-separated" in words  # the --param syntax
    for command in ("attack", "attacks"):
        text = meshmark_cli(f"meshmark {command} --help", tmp_path).stdout
        for name in ATTACKS:
            info = attacks.attack_info(name)
            listed = re.split(r"\n  (?=\S)", text.split(f"\n  {name}: level ", 1)[1])[0]
            assert all(f"{p}=" in " ".join(listed.split()) for p in info.params), (name, listed)


def test_schemes_lists_every_scheme_with_what_it_survives_and_what_it_costs(tmp_path):
    out = meshmark_cli("meshmark schemes", tmp_path)
    assert out.returncode == 0
    lines = out.stdout.splitlines()
    for name in SCHEMES:
        (line,) = [line for line in lines if line.split()[0] == name]
        cls = scheme_class(name)
        assert f"survives {cls.SURVIVES}; costs {cls.COSTS}" in line and cls.SURVIVES and cls.COSTS
    rows = json.loads(meshmark_cli("meshmark schemes --json", tmp_path).stdout)["schemes"]
    assert [r["name"] for r in rows] == SCHEMES


@pytest.mark.parametrize("name", ["spoa", "poa", "spoa-robust", "cho-1", "cho-2"])
def test_schemes_name_gives_each_parameters_type_unit_valid_range_default_and_meaning(tmp_path, name):
    out = meshmark_cli(f"meshmark schemes {name}", tmp_path)
    assert out.returncode == 0 and out.stdout.startswith(f"{name}: ")
    lines = out.stdout.splitlines()
    for spec in scheme_class(name).parameter_specs().values():
        row = spec.row()
        (head,) = [i for i, line in enumerate(lines) if line.startswith(f"  {spec.name}: {row['type']}")]
        assert f"; default {row['default']}" in lines[head]
        assert not row["unit"] or f", {row['unit']}" in lines[head]
        assert row["valid"].startswith("any") or row["valid"].split(" | ")[0] in lines[head]
        assert lines[head + 1].strip() == row["meaning"] and row["meaning"]
    if "operator" in scheme_class(name).parameter_specs():
        assert "  knn:\n    k: int ≥ 1; default 8\n" in out.stdout  # the operators' own parameters
    payload = json.loads(meshmark_cli(f"meshmark schemes {name} --json", tmp_path).stdout)
    assert [p["name"] for p in payload["parameters"]] == list(scheme_class(name).parameter_specs())


def test_attacks_lists_every_attack_and_attacks_name_its_level_and_parameters(tmp_path):
    out = meshmark_cli("meshmark attacks", tmp_path)
    for name in ATTACKS:
        info = attacks.attack_info(name)
        (line,) = [line for line in out.stdout.splitlines() if line.split()[0] == name]
        assert info.summary in line and info.valid_levels_text() in line
    out = meshmark_cli("meshmark attacks simplify", tmp_path)
    text = out.stdout
    assert "level: numbers 0..0.9 (share of vertices removed); default levels 0.1, 0.2, 0.3, 0.4, 0.5" in text
    assert "  backend: text, one of fast-simplification | pymeshlab; default 'fast-simplification'" in text
    assert "  tolerance: float in (0, 0.5]; default 0.01" in text
    for name in ATTACKS:
        payload = json.loads(meshmark_cli(f"meshmark attacks {name} --json", tmp_path).stdout)
        assert [p["name"] for p in payload["parameters"]] == list(attacks.attack_info(name).params)
        assert all(p["meaning"] and "(see the attack" not in p["meaning"] for p in payload["parameters"])


@pytest.mark.parametrize(
    ("command", "suggestion"),
    [
        ("meshmark schemes spoa-robus", "unknown scheme 'spoa-robus' (did you mean spoa-robust?)"),
        ("meshmark attacks simplfy", "unknown attack 'simplfy' (did you mean simplify?)"),
        ("meshmark attack bunny-small out.ply --attack smoth:5", "did you mean smooth?"),
        ("meshmark embed bunny-small out.ply --scheme sopa", "did you mean spoa?"),
    ],
)
def test_unknown_names_suggest_the_nearest_valid_one(tmp_path, command, suggestion):
    typed = f"{command} --key {KEY}" if "embed" in command else command
    error = one_line_error(meshmark_cli(typed, tmp_path))
    assert suggestion in error and not (tmp_path / "out.ply").exists()


# ---- one check for the API, a config and the command line -----------------------------------------
CASES = [
    # scheme, the parameter as the API gives it, as --param gives it, the message (after "<scheme>: ")
    ("spoa", {"t_deg": "abc"}, "t_deg=abc",
     "t_deg = 'abc' is text, not a number; valid: a number in (0, 90) (degrees); see meshmark schemes spoa"),
    ("spoa", {"tdeg": 1.4}, "tdeg=1.4",
     "unknown parameter tdeg = 1.4 (did you mean t_deg?); valid parameters: t_deg, b, eps_deg, operator, "
     "operator_params, max_iterations, deposit, min_interval_vertices, frame, min_eigengap; see meshmark "
     "schemes spoa"),
    ("spoa", {"t_deg": 95}, "t_deg=95",
     "t_deg = 95 is out of range; valid: a number in (0, 90) (degrees); see meshmark schemes spoa"),
    ("poa", {"n_marks": 1.5}, "n_marks=1.5",
     "n_marks = 1.5 is not a whole number; valid: an integer ≥ 1 (vertices); see meshmark schemes poa"),
    ("spoa", {"frame": 3}, "frame=3",
     "frame = 3 is an integer, not text; valid: one of vertex, area, volume; see meshmark schemes spoa"),
    ("spoa-robust", {"statistic": "tail-men"}, "statistic=tail-men",
     "statistic = 'tail-men' is not a valid choice (did you mean tail-mean?); valid: one of tail, tail-mean, "
     "tail-contrast; see meshmark schemes spoa-robust"),
    ("cho-1", {"alpha": 0.7}, "alpha=0.7",
     "alpha = 0.7 is out of range; valid: a number in (0, 0.5); see meshmark schemes cho-1"),
    ("spoa", {"operator": "heat", "operator_params": {"scle": 0.01}},
     "operator=heat --param operator_params.scle=0.01",
     "operator heat has no parameter scle (operator_params.scle = 0.01) (did you mean "
     "operator_params.scale?); its parameters: scale=0.015; see meshmark schemes spoa"),
    ("spoa", {"operator": "knn", "operator_params": {"k": 0}}, "operator=knn --param operator_params.k=0",
     "operator_params.k = 0 is out of range; valid: an integer ≥ 1; see meshmark schemes spoa"),
    ("spoa", {"operator_params": {"scale": 0.002}}, "operator_params.scale=0.002",
     "operator mean has no parameter scale (operator_params.scale = 0.002) (scale is a parameter of operator "
     "cotan, heat); its parameters: none; see meshmark schemes spoa"),
]


@pytest.mark.parametrize(("scheme", "params", "flags", "message"), CASES)
def test_every_parameter_error_reads_the_same_from_the_api_a_config_and_the_command_line(
        tmp_path, scheme, params, flags, message):
    expected = f"{scheme}: {message}"
    with pytest.raises(ConfigError) as api:
        get_scheme(scheme, **params)
    assert str(api.value) == expected
    config = tmp_path / "c.yaml"
    fields = {"name": "c", "meshes": ["bunny-small"], "scheme": {"name": scheme, **params}}
    config.write_text(yaml.safe_dump(fields))
    with pytest.raises(ConfigError) as configured:
        resolve_config(config)
    assert str(configured.value) == f"{config}: scheme: {expected}"
    error = one_line_error(meshmark_cli(f"meshmark embed bunny-small out.ply --key {KEY} --scheme {scheme} "
                                        f"--param {flags}", tmp_path))
    assert error == f"meshmark: error: {expected}" and not (tmp_path / "out.ply").exists()


def test_param_takes_nested_values_and_lists_in_one_syntax_and_rejects_others_showing_it(tmp_path):
    out = meshmark_cli(f"meshmark embed bunny-small m.ply --key {KEY} --param operator=knn "
                       "--param operator_params.k=6 --json", tmp_path)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["params"]["operator_params"] == {"k": 6}
    out = meshmark_cli("meshmark keygen k.key --scheme spoa-robust --param statistic=tail-mean "
                       "--param thresholds=0.2,0.35 --param min_eigengap=1e-4", tmp_path)
    assert out.returncode == 0, out.stderr
    params = json.loads((tmp_path / "k.key").read_text())["params"]
    assert params["thresholds"] == [0.2, 0.35] and params["min_eigengap"] == 1e-4
    syntax = "a list as comma-separated values (e.g. thresholds=0.2,0.3) and a nested value with a dot " \
             "(e.g. operator_params.scale=0.02)"
    for flags in ("--param 'operator_params={scale: 0.002}'", "--param 'operator_params={scale:0.002}'",
                  "--param thresholds=[0.2,0.3]", "--param t_deg", "--param =3", "--param thresholds=0.2,"):
        error = one_line_error(meshmark_cli(f"meshmark keygen x.key {flags}", tmp_path))
        assert syntax in error, flags
    error = one_line_error(meshmark_cli("meshmark keygen x.key --param t_deg=1 --param t_deg=2", tmp_path))
    assert "--param t_deg is given twice (1 and 2); give it once" in error
    assert not (tmp_path / "x.key").exists()
