"""The README's code blocks run as a user types them.

Every ``sh`` block runs verbatim with bash in a scratch directory that links the project's
``.venv`` and ``examples``, except the two listed in :data:`EXCLUDED` (with the reason).  The
``python`` block runs verbatim beside a ``model.ply``; the ``yaml`` block is a valid config once
the files it names exist.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BLOCKS = re.findall(r"```(\w+)\n(.*?)```", README, flags=re.S)

#: the first line of a block that is not run, and why
EXCLUDED = {
    "make reproduce-table2": "the set-up block: `make test` is this suite, and Table 2 takes twenty minutes",
    "pip install .": "installs into the current environment; `make` installs the same extras",
}


def _blocks(kind: str) -> list[str]:
    return [code for language, code in BLOCKS if language == kind]


def test_every_shell_block_is_run_or_excluded_with_a_reason():
    firsts = [code.strip().splitlines()[0].split("#")[0].strip() for code in _blocks("sh")]
    assert set(EXCLUDED) <= set(firsts)  # an exclusion names a block that exists
    assert len(_blocks("sh")) >= len(EXCLUDED) + 2


def _scratch(tmp_path: Path) -> Path:
    venv = ROOT / ".venv"
    if not (venv / "bin" / "meshmark").exists():
        pytest.fail("the README's commands use .venv/bin/meshmark: run the tests through `make test`")
    (tmp_path / ".venv").symlink_to(venv)
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    return tmp_path


@pytest.mark.parametrize("index", range(len(_blocks("sh"))))
def test_readme_shell_block_runs_verbatim(index, tmp_path):
    code = _blocks("sh")[index]
    first = code.strip().splitlines()[0].split("#")[0].strip()
    if first in EXCLUDED:
        return  # see EXCLUDED for the reason
    env = {k: v for k, v in os.environ.items() if not k.startswith("MESHMARK_")}
    out = subprocess.run(["bash", "-euo", "pipefail", "-c", code], cwd=_scratch(tmp_path), env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, f"README block {index}:\n{code}\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}"
    assert "the watermark key is" not in out.stdout + out.stderr  # the README's keys are strong


def test_readme_python_block_runs_verbatim(tmp_path):
    from meshmark import data

    # the block generates a random spoa-robust key: on the Bunny no key of 60 read below z = 22, so
    # the embedding never refuses it as weak (on the small Bunny 3 of 4 keys would be refused)
    shutil.copy(data.path("bunny"), tmp_path / "model.off")
    (code,) = _blocks("python")
    setup = "import meshmark\nmeshmark.save(meshmark.load('model.off'), 'model.ply')\n"
    out = subprocess.run([sys.executable, "-c", setup + code], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (tmp_path / "model-marked.ply").is_file() and "the watermark key is" not in out.stderr


def test_readme_config_is_valid(tmp_path):
    import meshmark
    from experiments.config import resolve_config

    (code,) = _blocks("yaml")
    (tmp_path / "scans").mkdir()
    meshmark.save(meshmark.data.load("bunny-small"), tmp_path / "scans" / "head.ply")
    (tmp_path / "my_scheme.py").write_text("# a plugin that registers nothing\n")
    path = tmp_path / "my-sweep.yaml"
    path.write_text(code)
    resolved = resolve_config(path)
    assert resolved.config.name == "my-sweep" and len(resolved.schemes) == 3  # a reading is a setting


def test_the_house_rules_of_the_tree_hold():
    """No module over 600 lines, at most 10 configs, each run by a make target or named in the
    README, and a README of at most 300 lines."""
    root = ROOT
    long = {str(p.relative_to(root)): n for package in ("meshmark", "attacks", "experiments")
            for p in (root / package).rglob("*.py") if (n := len(p.read_text().splitlines())) > 600}
    assert not long, long
    assert len((root / "README.md").read_text().splitlines()) <= 300
    configs = sorted((root / "configs").glob("*.yaml"))
    assert len(configs) <= 10
    used = (root / "Makefile").read_text() + (root / "README.md").read_text()
    assert [c.name for c in configs if c.name not in used] == []
    assert all(c.read_text().startswith("# ") for c in configs)  # a one-line header comment
