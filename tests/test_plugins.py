"""Bring your own scheme: the worked example plugin runs through ``meshmark run`` beside spoa and
cho-1 (``examples/compare-plugin.yaml``, ``examples/qim_scheme.py``)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from experiments.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_example_plugin_scheme_is_benchmarked_beside_meshmarks(tmp_path, capsys):
    status = main(["run", str(EXAMPLES / "compare-plugin.yaml"), "--keys", "4", "--out", str(tmp_path),
                   "--no-figures"])
    assert status == 0, capsys.readouterr().err
    trials = pd.read_parquet(tmp_path / "trials.parquet")
    assert set(trials["scheme"]) == {"spoa", "cho-1", "qim"}
    plain = trials[(trials["scheme"] == "qim") & (trials["attack"] == "none")]
    correct = plain.loc[plain["key_kind"] == "correct", "raw_score"]
    wrong = plain.loc[plain["key_kind"] != "correct", "raw_score"]
    assert correct.min() > 0.9 > 0.3 > wrong.abs().max()  # the plugin's own statistic, as it defines it
    table = (tmp_path / "table.md").read_text()
    assert "qim step=0.0001" in table and "cho-1 alpha=0.05" in table
    assert not (tmp_path / "figures").exists()
