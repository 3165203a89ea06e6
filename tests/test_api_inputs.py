"""The library as its users call it: arguments of the wrong type or range get a precise error,
and what a mesh is made from cannot change it afterwards."""

from __future__ import annotations

import numpy as np
import pytest

import meshmark
from meshmark import Mesh, data
from meshmark.errors import ConfigError, InvalidMeshError

KEY = "api-inputs-0123456789"


@pytest.fixture(scope="module")
def marked():
    mesh, _ = meshmark.embed(data.load("bunny-small"), KEY, scheme="spoa")
    return mesh


def test_a_tiny_p_fa_is_a_threshold_not_a_crash(marked):
    result = meshmark.detect(marked, KEY, scheme="spoa", p_fa=1e-300)
    assert result.threshold == pytest.approx(37.047, abs=1e-3)  # -Φ⁻¹(1e-300), where 1 - 1e-300 == 1
    assert meshmark.detect(marked, KEY, scheme="spoa", n_reference=np.int64(32)).detected


@pytest.mark.parametrize(("option", "value", "expected"), [
    ("p_fa", "1e-6", "p_fa must be a number in (0, 0.5), got '1e-6'"),
    ("p_fa", 0.7, "p_fa must be a number in (0, 0.5), got 0.7"),
    ("n_reference", "64", "n_reference must be an integer from 16 to 100,000, got '64'"),
    ("n_reference", 20.5, "got 20.5"),
    ("n_reference", 10**9, "got 1000000000"),
])
def test_detection_arguments_are_checked(marked, option, value, expected):
    with pytest.raises(ConfigError, match=expected.replace("(", r"\(").replace(")", r"\)")):
        meshmark.detect(marked, KEY, scheme="spoa", **{option: value})


@pytest.mark.parametrize(("vertices", "faces", "expected"), [
    ("bunny", [[0, 1, 2]], "vertices must be real numbers, got an array of <U5"),
    ([[0, 0, 0], [1, 0], [0, 1, 0]], [[0, 1, 2]], "vertices must be an array of numbers"),
    (np.eye(3) + 0j, [[0, 1, 2]], "vertices must be real numbers, got an array of complex128"),
    (np.eye(3), np.array([[True, False, True]]), "faces must be real numbers, got an array of bool"),
    (np.eye(3), [[0, 1, 1e30]], r"got \[0, 1, 1e\+30\]"),
    (np.eye(3), np.array([[0, 1, 2**63]], np.uint64), r"got \[0, 1, 9.223372036854776e\+18\]"),
])
def test_mesh_arrays_of_the_wrong_kind_are_named(vertices, faces, expected):
    with pytest.raises(InvalidMeshError, match=expected):
        Mesh(vertices, faces)


def test_a_mesh_keeps_its_own_copy_of_the_arrays():
    original = data.load("bunny-small")
    V, F = original.vertices.copy(), original.faces.copy()
    mesh = Mesh(V, F)
    scheme = meshmark.get_scheme("spoa-robust")
    first, _ = scheme.embed(mesh, KEY)
    V[:] *= 2.0  # the caller's array, not the mesh's
    F[:] = 0
    again, _ = scheme.embed(mesh, KEY)
    assert np.array_equal(first.vertices, again.vertices)
    assert np.array_equal(mesh.vertices, original.vertices) and np.array_equal(mesh.faces, original.faces)


def test_a_registered_name_is_not_taken_over():
    from meshmark.schemes import register_scheme
    from meshmark.schemes.spoa import SPOA

    with pytest.raises(ValueError, match="'spoa' is registered already, by meshmark.schemes.spoa.SPOA"):
        @register_scheme("spoa")
        class Mine(SPOA):
            pass
    assert meshmark.get_scheme("spoa").__class__ is SPOA


def test_apply_chain_takes_one_step_alone_and_names_bad_steps():
    import attacks

    mesh = data.load("bunny-small")
    assert attacks.apply_chain(mesh, "noise:40")[1][0]["attack"] == "noise"
    assert attacks.apply_chain(mesh, ("noise", 40))[1][0]["level"] == 40
    with pytest.raises(ConfigError, match="apply_chain needs a list of steps, got NoneType"):
        attacks.apply_chain(mesh, None)
    with pytest.raises(ConfigError, match="its params must be a dict, got list"):
        attacks.apply_chain(mesh, [("noise", 40, ["mode"])])


@pytest.mark.parametrize(("params", "expected"), [
    ({"t_deg": 89}, "cuts θ into 2; use a smaller t_deg"),
    ({"operator": "bezier", "operator_params": {"depth": 50}}, "check operator_params"),
    ({"b": 100}, r"use a smaller b \(default 0.6\)"),
])
def test_spoa_advice_fits_what_went_wrong(params, expected):
    with pytest.raises(meshmark.MeshmarkError, match=expected):
        meshmark.embed(data.load("bunny-small"), KEY, scheme="spoa", **params)


def test_spoa_robust_snr_is_a_positive_number_of_db():
    with pytest.raises(ConfigError, match=r"snr_db = -5 is out of range; valid: a number in \(0, 400\]"):
        meshmark.get_scheme("spoa-robust", snr_db=-5)


def test_a_scheme_called_directly_checks_its_mesh_too():
    with pytest.raises(InvalidMeshError, match="SPOA.embed needs a meshmark Mesh, got NoneType"):
        meshmark.get_scheme("spoa").embed(None, KEY)
    with pytest.raises(InvalidMeshError, match="SPOA.prepare needs a meshmark Mesh, got ndarray"):
        meshmark.get_scheme("spoa").detect(np.eye(3), KEY)


def test_impossible_poa_marks_and_non_boolean_flags_fail_at_once():
    mesh = data.load("bunny-small")
    with pytest.raises(meshmark.InsufficientVerticesError, match="n_marks = 1,000,000 marks need as many"):
        meshmark.embed(mesh, KEY, scheme="poa", n_marks=10**6)
    with pytest.raises(ConfigError, match="verify must be True or False, got 'no'"):
        meshmark.embed(mesh, KEY, verify="no")


def test_paths_that_are_not_paths_are_named(tmp_path):
    from experiments.runner import run

    mesh = data.load("spot")
    with pytest.raises(meshmark.MeshmarkError, match="load needs a file path .str or Path., got NoneType"):
        meshmark.load(None)
    with pytest.raises(meshmark.MeshmarkError, match="save needs a file path .str or Path., got NoneType"):
        meshmark.save(mesh, None)
    with pytest.raises(meshmark.KeyFileError, match="a key file needs a file path"):
        meshmark.Key.load(None)
    with pytest.raises(ConfigError, match="run: give the config file"):
        run(None)
    with pytest.raises(ConfigError, match="run: out_dir must be a path .str or Path., got int"):
        run("configs/smoke.yaml", out_dir=5)


def test_config_counts_are_integers_and_settings_are_not_listed_twice(tmp_path):
    from experiments.config import resolve_config

    body = "name: c\nmeshes: [bunny-small]\n{schemes}\nkeys: {keys}\nattacks:\n  - {{name: none}}\n"
    (tmp_path / "types.yaml").write_text(body.format(schemes="scheme: {name: spoa}",
                                                     keys="{correct: '4', wrong: 4.0}"))
    with pytest.raises(ConfigError, match=r"keys.correct: Input should be a valid integer \(got '4'\); "
                                          r"keys.wrong: Input should be a valid integer \(got 4.0\)"):
        resolve_config(tmp_path / "types.yaml")
    (tmp_path / "twice.yaml").write_text(body.format(schemes="schemes: [{name: spoa}, {name: spoa, b: 0.6}]",
                                                     keys="{correct: 4, wrong: 4}"))
    with pytest.raises(ConfigError, match="'spoa b=0.6' is the setting 'spoa' already is"):
        resolve_config(tmp_path / "twice.yaml")
    (tmp_path / "once.yaml").write_text(body.format(schemes="scheme: {name: spoa}",
                                                    keys="{correct: 4, wrong: 4}"))
    assert resolve_config(tmp_path / "once.yaml", keys=np.int64(3)).config.keys.correct == 3


def test_parameter_messages_show_what_was_given():
    import attacks

    with pytest.raises(ConfigError, match=r"t_deg = \[1.4\] is a list, not a number"):
        meshmark.get_scheme("spoa", t_deg=[1.4])
    with pytest.raises(ConfigError, match="axis = .* holds a NaN or an infinity, not three finite numbers"):
        attacks.apply_attack(data.load("bunny-small"), "crop", 0.1, axis=[float("nan"), 0, 0])


def test_coordinates_whose_squares_overflow_are_named():
    mesh = data.load("bunny-small")
    huge = mesh.with_vertices(mesh.vertices * 1e150)
    with pytest.raises(meshmark.DegenerateFrameError, match="beyond 1e.100, where the frame.s squared"):
        meshmark.embed(huge, KEY, scheme="spoa")


def test_a_key_is_generated_for_a_named_scheme_and_a_flat_mesh_is_named_flat():
    with pytest.raises(ConfigError, match="Key.generate needs a scheme name, got None"):
        meshmark.Key.generate(scheme=None)
    grid = np.array([[x, y, 0.0] for x in range(6) for y in range(6)], dtype=float)
    faces = [[i * 6 + j, i * 6 + j + 1, (i + 1) * 6 + j] for i in range(5) for j in range(5)]
    with pytest.raises(meshmark.DegenerateFrameError, match="a flat mesh has no third axis"):
        meshmark.embed(Mesh(grid, faces), KEY, scheme="spoa")
