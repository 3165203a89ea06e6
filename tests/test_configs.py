"""Every shipped config validates (names, parameters, levels) before any work starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments.config import load_config
from meshmark.schemes import get_scheme

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_shipped_config_validates(path):
    config = load_config(path)
    assert config is not None


def test_compare_config_names_every_scheme():
    text = (Path(__file__).resolve().parents[1] / "configs" / "compare.yaml").read_text()
    for name in ("spoa", "spoa-robust", "cho-1", "cho-2"):
        assert f"name: {name}" in text
        get_scheme(name)


def test_results_dir_cannot_escape_through_a_symlink(tmp_path, monkeypatch):
    from experiments.runner import _default_out_dir
    from meshmark.errors import ConfigError

    monkeypatch.chdir(tmp_path)
    (tmp_path / "results").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "results" / "evil").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ConfigError, match="outside results"):
        _default_out_dir("evil")
    assert _default_out_dir("fine") == Path("results") / "fine"


@pytest.mark.parametrize("name", ["../up", "/abs", "a/b", "..", ".hidden"])
def test_config_name_cannot_name_a_path(tmp_path, name):
    import yaml

    from meshmark.errors import ConfigError

    text = (Path(__file__).resolve().parents[1] / "configs" / "smoke.yaml").read_text()
    config = yaml.safe_load(text)
    config["name"] = name
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(config))
    with pytest.raises(ConfigError, match="name"):
        load_config(path)


def test_the_paper_size_dino_is_rebuilt_by_the_projects_own_decimator():
    """``dino-5497`` is the shipped Dino decimated to the paper's 5,497 vertices; with the
    fast-simplification release that made it, the build gives the shipped mesh bit for bit."""
    from importlib import metadata

    import numpy as np

    from experiments import paper
    from meshmark import data

    shipped = data.load("dino-5497")
    assert (shipped.n_vertices, shipped.n_faces) == (paper.PAPER_DINO_VERTICES, 10994)
    rebuilt = paper.build_paper_dino()
    assert (rebuilt.n_vertices, rebuilt.n_faces) == (shipped.n_vertices, shipped.n_faces)
    if metadata.version("fast-simplification") == paper.PAPER_DINO_BUILT_WITH:
        np.testing.assert_array_equal(rebuilt.vertices, shipped.vertices)
        np.testing.assert_array_equal(rebuilt.faces, shipped.faces)
