"""The key-sweep harness: config validation, protocol, outputs, resumption, determinism.

Most tests use a tiny fake scheme registered here (``fake-exp``): its score of a key is
a hash-seeded number plus a bump when the mesh carries that key's mark, so runs take
milliseconds and the expected separation is known.  Worker processes import this
module through the config's ``plugins`` field.  The executor-determinism test uses the
real SPOA on the small bunny.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments import trials as trials_module
from experiments.config import resolve_config
from experiments.paper import TABLE1_DINO, TABLE2_FOOT_EER, paper_values
from experiments.plots import redraw
from experiments.runner import RunLock, compare_trials, granularity, plan_tasks, run
from experiments.trials import correct_key
from meshmark.errors import ConfigError
from meshmark.keys import canonical_key, derive_seed, key_fingerprint
from meshmark.metrics import centred_snr_db, snr_db
from meshmark.schemes.base import EmbedReport, Scheme, get_scheme, register_scheme

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
PLUGIN = Path(__file__).stem  # importable by workers: pytest puts tests/ on sys.path


# ---- a fake scheme ----------------------------------------------------------------------------
def _unit_hash(*parts) -> float:
    digest = hashlib.sha256("\x1f".join(map(str, parts)).encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


@register_scheme("fake-exp")
class FakeScheme(Scheme):
    """Score = 0.5 + spread·(u − ½) + bump·[mesh carries the key's mark]; u hashed from
    (key, vertex count), so attacks that change the mesh change the scores."""

    higher_is_marked = True

    def __init__(self, bump: float = 0.5, spread: float = 0.2, delay: float = 0.0,
                 crash_file: str = "") -> None:
        self._params = {"bump": bump, "spread": spread, "delay": delay, "crash_file": crash_file}

    @property
    def params(self) -> dict:
        return dict(self._params)

    def embed(self, mesh, key):
        time.sleep(self._params["delay"])
        crash = self._params["crash_file"]
        if crash and os.path.exists(crash) and canonical_key(key) == Path(crash).read_text().strip():
            raise RuntimeError(f"simulated crash at key {key}")
        marked = mesh.with_vertices(mesh.vertices * (1 + 1e-7), note=f"fake-mark:{canonical_key(key)}")
        report = EmbedReport(
            scheme=self.name, params=self.params, snr_db=snr_db(mesh, marked),
            centred_snr_db=centred_snr_db(mesh, marked), rms_displacement=0.0,
            max_displacement=0.0, moved_vertices=mesh.n_vertices, iterations=1, ratio=1.0,
            converged=True, centre=[0.0, 0.0, 0.0],
        )
        return marked, report

    def prepare(self, mesh):
        marks = {n.split(":", 1)[1] for n in mesh.notes if n.startswith("fake-mark:")}
        return {"marks": marks, "n": mesh.n_vertices}

    def ratios_by_orientation(self, prepared, keys):
        p = self._params
        out = np.empty((len(keys), 2))
        for i, key in enumerate(keys):
            key = canonical_key(key)
            u = _unit_hash(key, prepared["n"])
            out[i, 0] = 0.5 + p["spread"] * (u - 0.5) + p["bump"] * (key in prepared["marks"])
            out[i, 1] = out[i, 0] - 1.0  # the other axis sign is never more watermark-like
        return out


# ---- helpers ----------------------------------------------------------------------------------
def write_config(tmp_path: Path, name: str = "t", **overrides) -> Path:
    config = {
        "name": name,
        "meshes": ["sphere"],
        "scheme": {"name": "fake-exp"},
        "keys": {"correct": 6, "wrong": 8, "seed": 3, "per_task": 4},
        "attacks": [{"name": "none", "levels": [0]}, {"name": "simplify", "levels": [0.0, 0.3]}],
        "executor": {"kind": "serial"},
        "detector": {"n_reference": 16},
        "plugins": [PLUGIN],
    }
    config.update(overrides)
    path = tmp_path / f"{name}.yaml"
    import yaml

    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def quiet_run(path: Path, out: Path, **kwargs):
    kwargs.setdefault("figures", False)
    return run(path, out_dir=out, progress=False, verbose=False, **kwargs)


def read_trials(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "trials.parquet")


# ---- config validation ------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"colour": "red"}, r"colour: unknown field"),
        ({"keys": {"correct": 5, "corect": 3}}, r"keys\.corect: unknown field"),
        ({"keys": {"correct": "many"}}, r"keys\.correct: .*integer.*'many'"),
        ({"meshes": ["no/such/mesh.off"]}, r"mesh 'no/such/mesh\.off' is neither a shipped mesh"),
        ({"attacks": [{"name": "shake", "levels": [1]}]}, r"attacks\[0\]: unknown attack 'shake'"),
        ({"attacks": [{"name": "simplify", "levels": [1.5]}]},
         r"attacks\[0\].*simplify.*outside the valid range"),
        ({"attacks": [{"name": "noise", "levels": [40], "params": {"colour": 1}}]},
         r"attacks\[0\].*unknown parameter colour = 1; valid parameters: distribution, mode; see "
         "meshmark attacks noise"),
        ({"scheme": {"name": "nope"}}, r"scheme: unknown scheme 'nope'"),
        ({"scheme": {"name": "fake-exp", "bumpp": 1}},
         r"scheme: fake-exp: unknown parameter bumpp = 1 \(did you mean bump\?\)"),
        ({"schemes": [{"name": "fake-exp"}]}, r"exactly one of 'scheme'"),
        ({"detector": {"n_reference": 5}}, r"detector\.n_reference: must be 0 .* or at least 16"),
        ({"executor": {"kind": "threads"}}, r"executor\.kind"),
        ({"name": "../escape"}, r"name: must be letters"),
        ({"scheme": {"name": "spoa-robust", "readings": [{"t_deg": 0.5}]}},
         r"scheme\.readings\[0\]: t_deg would change the embedding.*only b, statistic, thresholds"),
        ({"scheme": {"name": "spoa", "readings": [{"b": 0.5}]}},
         r"scheme\.readings\[0\]: b would change the embedding.*none in this setting"),
        ({"scheme": {"name": "spoa-robust", "embedding": "cut", "readings": [{"b": 0.5}]}},
         r"b would change the embedding"),
        ({"scheme": {"name": "spoa-robust", "readings": [{}]}}, r"scheme\.readings\[0\]: empty"),
        ({"scheme": {"name": "spoa-robust", "readings": [{"statistic": "tail-mean"}, {"b": 0.3}]}},
         r"scheme\.readings\[1\]: reads the watermark as the setting"),
        ({"scheme": {"name": "spoa-robust", "readings": [{"statistic": "nope"}]}},
         r"scheme\.readings\[0\]: spoa-robust: statistic = 'nope' is not a valid choice"),
        ({"scheme": {"name": "spoa-robust", "readings": "tail"}}, r"scheme\.readings"),
        ({"scheme": {"name": "fake-exp", "label": ""}}, r"scheme\.label: .*at least 1 character"),
        ({"scheme": {"name": "fake-exp", "label": 3}}, r"scheme\.label: .*string"),
        ({"scheme": None, "schemes": [{"name": "fake-exp", "label": "a"},
                                      {"name": "fake-exp", "bump": 0.5, "label": "a"}]},
         r"schemes: two settings are both labelled 'a'"),
        ({"scheme": None, "schemes": [{"name": "fake-exp", "bump": 0.5},
                                      {"name": "fake-exp", "label": "fake-exp bump=0.5"}]},
         r"schemes: two settings are both labelled 'fake-exp bump=0.5'"),
    ],
)
def test_invalid_configs_fail_before_any_work_with_one_line_naming_the_file(tmp_path, overrides, message):
    path = write_config(tmp_path, **overrides)
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=message) as info:
        quiet_run(path, out)
    text = str(info.value)
    assert text.startswith(str(path)) and "\n" not in text
    assert not out.exists()  # nothing was started


def test_invalid_yaml_and_missing_config_are_reported(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: invalid YAML at line"):
        resolve_config(bad)
    with pytest.raises(ConfigError, match="config file not found"):
        resolve_config(tmp_path / "absent.yaml")


def test_shipped_configs_are_valid():
    shipped = sorted((REPO / "configs").glob("*.yaml"))
    assert {"smoke", "table1", "table2", "catalogue", "compare"} <= {p.stem for p in shipped}
    for path in shipped:
        resolved = resolve_config(path)
        assert resolved.name == path.stem
        for spec in resolved.schemes:  # every scheme setting can be built
            params = dict(spec)
            get_scheme(params.pop("name"), **params)
    table1 = resolve_config(REPO / "configs" / "table1.yaml")
    assert [s["n_marks"] for s in table1.schemes] == [300, 400, 500, 600]
    table2 = resolve_config(REPO / "configs" / "table2.yaml")
    assert table2.attacks[0].levels == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    assert table2.config.keys.correct == table2.config.keys.wrong == 1000


# ---- protocol and outputs ---------------------------------------------------------------------
def test_run_writes_every_output_with_the_protocol_row_counts(tmp_path):
    path = write_config(tmp_path)
    out = tmp_path / "out"
    summary = quiet_run(path, out, figures=True)
    for name in ("trials.parquet", "trials.csv", "table.csv", "table.md", "run.json"):
        assert (out / name).is_file(), name
    trials = read_trials(out)
    assert len(pd.read_csv(out / "trials.csv")) == len(trials)
    n_levels = 3  # none:0, simplify:0.0, simplify:0.3
    counts = trials.groupby(["attack", "level", "key_kind"]).size()
    assert len(counts) == n_levels * 3
    for (_, _, kind), n in counts.items():
        assert n == {"correct": 6, "wrong-marked": 8, "wrong-original": 8}[kind]
    assert summary["n_rows"] == len(trials) == n_levels * (6 + 8 + 8)
    # keys: correct and wrong disjoint, named from the seed
    correct_ids = set(trials.loc[trials.key_kind == "correct", "key_id"])
    wrong_ids = set(trials.loc[trials.key_kind != "correct", "key_id"])
    assert correct_ids == {key_fingerprint(f"correct-3-{i}") for i in range(6)}
    assert wrong_ids == {key_fingerprint(f"wrong-3-{j}") for j in range(8)}
    assert not correct_ids & wrong_ids
    # wrong key j is tried on the watermarked mesh of correct key j mod n_correct
    marked = trials[trials.key_kind == "wrong-marked"]
    expected = [key_fingerprint(f"correct-3-{j % 6}") for j in marked["key_index"]]
    assert (marked["embedded_key"] == expected).all()
    # SNR of the embedding on correct and wrong-marked rows only
    assert np.isfinite(trials.loc[trials.key_kind != "wrong-original", "snr_db"]).all()
    assert trials.loc[trials.key_kind == "wrong-original", "snr_db"].isna().all()
    # attack facts: the none pseudo-attack keeps the mesh, simplify 0.3 removes ~30 %
    sphere = trials.loc[trials.attack == "none", "n_vertices"]
    assert (sphere == 642).all()
    decimated = trials[(trials.attack == "simplify") & (trials.level == "0.3")]
    assert np.allclose(decimated["reached"], 0.3, atol=0.011)
    assert (decimated["n_vertices"] < 642).all()
    # the fake scheme separates: correct keys carry the bump
    assert (trials.loc[trials.key_kind == "correct", "ratio"] > 0.9).all()
    assert (trials.loc[trials.key_kind != "correct", "ratio"] < 0.65).all()
    # table: one row per mesh x setting x attack x level, the two wrong-key kinds apart
    table = pd.read_csv(out / "table.csv")
    assert len(table) == n_levels and len(summary["table"]) == n_levels
    for short in ("wm", "wo"):
        for score in ("ratio", "z"):
            assert (table[f"eer_emp_{score}_{short}"] == 0).all()
            assert (table[f"eer_gauss_{score}_{short}"] > 0).all()  # a fit, never in the emp column
        assert (table[f"n_{short}"] == 8).all()
    assert (table["snr_db_x2_paper_scale"] == 2 * table["snr_db"]).all()
    markdown = (out / "table.md").read_text()
    assert "## H0 = wrong-marked" in markdown and "## H0 = wrong-original" in markdown
    assert "0 (n=6)" in markdown
    run_info = json.loads((out / "run.json").read_text())
    assert run_info["config"]["keys"]["seed"] == 3 and "numpy" in run_info["versions"]
    assert run_info["machine"]["cpu_count"] >= 1 and run_info["timing"]["wall"] > 0
    figures = summary["files"]["figures"]
    assert any(f.endswith("wrong-marked-ratio.pdf") for f in figures)
    assert any(f.endswith("wrong-original-z.png") for f in figures)
    assert all(Path(f).is_file() for f in figures)
    redrawn = redraw(out)
    assert sorted(redrawn) == sorted(figures)


def test_attack_seeds_deterministic_attacks_share_one_original_randomised_do_not(tmp_path):
    path = write_config(
        tmp_path,
        attacks=[{"name": "simplify", "levels": [0.2]},
                 {"name": "noise", "levels": [0.5], "params": {"mode": "amplitude"}}],
    )
    out = tmp_path / "out"
    quiet_run(path, out)
    trials = read_trials(out)
    original = trials[trials.key_kind == "wrong-original"]
    assert original.loc[original.attack == "simplify", "seed"].nunique() == 1
    assert original.loc[original.attack == "noise", "seed"].nunique() == 8
    correct = trials[trials.key_kind == "correct"]
    assert correct.loc[correct.attack == "noise", "seed"].nunique() == 6
    # the seed is the documented function of config seed, key, attack and level
    row = correct[correct.attack == "noise"].iloc[0]
    key = trials_module.correct_key(3, row["key_index"])
    assert row["seed"] == derive_seed(3, "marked", key, "noise", "0.5")


def test_keys_override_and_zscores_can_be_skipped(tmp_path):
    path = write_config(tmp_path, detector={"n_reference": 0})
    out = tmp_path / "out"
    summary = quiet_run(path, out, keys=3)
    trials = read_trials(out)
    assert summary["rows_by_kind"] == {"correct": 9, "wrong-marked": 9, "wrong-original": 9}
    assert trials["zscore"].isna().all() and np.isfinite(trials["ratio"]).all()
    table = pd.read_csv(out / "table.csv")
    assert table["eer_emp_z_wo"].isna().all() and table["eer_emp_ratio_wo"].notna().all()


def test_batched_zscores_equal_scheme_detect(tmp_path):
    path = write_config(tmp_path, attacks=[{"name": "simplify", "levels": [0.3]}])
    out = tmp_path / "out"
    quiet_run(path, out)
    trials = read_trials(out)
    scheme = get_scheme("fake-exp")
    from meshmark import data

    original = trials_module.load_mesh(str(data.path("sphere")))
    attacked, _ = trials_module.apply_attack(original, "simplify", 0.3, 0, {})
    for _, row in trials[trials.key_kind == "wrong-original"].iterrows():
        result = scheme.detect(attacked, trials_module.wrong_key(3, row["key_index"]), n_reference=16)
        assert row["zscore"] == pytest.approx(result.score, rel=1e-12)
        assert row["ratio"] == result.ratio


def test_table_puts_the_papers_numbers_beside_matching_rows(tmp_path):
    path = write_config(tmp_path, attacks=[{"name": "simplify", "levels": [0.1, 0.2]}], paper="table2")
    out = tmp_path / "out"
    quiet_run(path, out)
    table = pd.read_csv(out / "table.csv")
    by_level = dict(zip(table["level"].astype(str), table["paper_eer"], strict=True))
    assert math.isnan(by_level["0.1"]) and by_level["0.2"] == TABLE2_FOOT_EER[0.2]
    assert "paper EER" in (out / "table.md").read_text()


def test_paper_values():
    assert paper_values("table1", attack="none", level=0, scheme_params={"n_marks": 600}) == {
        "paper_eer": TABLE1_DINO[600][0], "paper_snr_db": 109.2, "paper_row": "Dino, 600 marks"}
    assert paper_values("table1", attack="none", level=0, scheme_params={"n_marks": 350}) is None
    assert paper_values("table2", attack="simplify", level=0.5, scheme_params={})["paper_eer"] == 1.3e-2
    assert paper_values("table2", attack="smooth", level=5, scheme_params={}) is None


# ---- resumption, locking ----------------------------------------------------------------------
def test_task_ids_change_with_anything_that_changes_the_rows(tmp_path):
    base = plan_tasks(resolve_config(write_config(tmp_path, name="a")))
    same = plan_tasks(resolve_config(write_config(tmp_path, name="b")))
    other = plan_tasks(resolve_config(write_config(tmp_path, name="c", detector={"n_reference": 32})))
    assert [t["id"] for t in base] == [t["id"] for t in same]
    assert not {t["id"] for t in base} & {t["id"] for t in other}
    assert len({t["id"] for t in base}) == len(base)


def test_task_ids_change_when_a_scheme_default_changes(tmp_path, monkeypatch):
    from meshmark.schemes import spoa_robust

    path = write_config(tmp_path, scheme={"name": "spoa-robust"})
    before = plan_tasks(resolve_config(path))
    # the config still says only {name: spoa-robust}; its default b is what changed
    monkeypatch.setitem(spoa_robust.DEFAULTS, "scale", {**spoa_robust.DEFAULTS["scale"], "b": 0.31})
    after = plan_tasks(resolve_config(path))
    assert not {t["id"] for t in before} & {t["id"] for t in after}


def test_task_ids_change_when_an_operator_default_changes(tmp_path, monkeypatch):
    from meshmark.operators import bezier

    path = write_config(tmp_path, scheme={"name": "spoa", "operator": "bezier"})
    before = plan_tasks(resolve_config(path))
    # the config says operator: bezier and nothing of its parameters; its default ridge changed
    defaults = list(bezier.BezierOperator.__init__.__defaults__)
    assert bezier.BezierOperator.__init__.__code__.co_varnames[6] == "ridge"  # after depth, fit, projection
    defaults[3] = 0.5
    monkeypatch.setattr(bezier.BezierOperator.__init__, "__defaults__", tuple(defaults))
    after = plan_tasks(resolve_config(path))
    assert not {t["id"] for t in before} & {t["id"] for t in after}
    monkeypatch.undo()
    assert [t["id"] for t in plan_tasks(resolve_config(path))] == [t["id"] for t in before]


def test_rerun_after_losing_shards_gives_exactly_the_uninterrupted_rows(tmp_path):
    path = write_config(tmp_path)
    out = tmp_path / "out"
    first = quiet_run(path, out)
    reference = read_trials(out)
    shards = sorted((out / "shards").glob("*.parquet"))
    assert len(shards) == first["n_tasks"] >= 4
    for shard in shards[::2]:
        shard.unlink()
    (out / "shards" / ".half-written.parquet.123.tmp").write_bytes(b"partial")
    second = quiet_run(path, out)
    assert second["n_tasks_run"] == len(shards[::2])
    assert second["n_tasks_skipped"] == len(shards) - len(shards[::2])
    assert compare_trials(reference, read_trials(out))
    assert not list((out / "shards").glob("*.tmp"))
    third = quiet_run(path, out)
    assert third["n_tasks_run"] == 0 and compare_trials(reference, read_trials(out))


def test_a_crashed_run_resumes_to_the_uninterrupted_rows(tmp_path):
    crash = tmp_path / "crash.txt"
    path = write_config(tmp_path, scheme={"name": "fake-exp", "crash_file": str(crash)})
    clean = tmp_path / "clean"
    quiet_run(path, clean)
    crash.write_text("correct-3-5")  # the second correct task fails
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="simulated crash"):
        quiet_run(path, out)
    assert len(list((out / "shards").glob("*.parquet"))) == 1
    assert not (out / ".lock").exists()  # released on the way out
    crash.unlink()
    resumed = quiet_run(path, out)
    assert resumed["n_tasks_skipped"] == 1
    assert compare_trials(read_trials(clean), read_trials(out))


def test_a_killed_run_leaves_a_stale_lock_that_the_next_run_takes_over(tmp_path):
    path = write_config(tmp_path, scheme={"name": "fake-exp", "delay": 0.25},
                        keys={"correct": 6, "wrong": 8, "seed": 3, "per_task": 2})
    out = tmp_path / "out"
    script = textwrap.dedent(f"""
        from experiments.runner import run
        run({str(path)!r}, out_dir={str(out)!r}, progress=False, verbose=False, figures=False)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    child = subprocess.Popen([sys.executable, "-c", script], env=env, cwd=str(REPO))
    try:
        deadline = time.time() + 30
        while time.time() < deadline and not list((out / "shards").glob("*.parquet")):
            time.sleep(0.05)
        assert list((out / "shards").glob("*.parquet")), "the child wrote no shard"
        # a live run holds the lock: a second run is refused
        with pytest.raises(ConfigError, match=f"another run \\(pid {child.pid}"):
            quiet_run(path, out)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert (out / ".lock").exists()  # the killed run could not clean up
    done_before = len(list((out / "shards").glob("*.parquet")))
    resumed = quiet_run(path, out)
    assert resumed["n_tasks_skipped"] == done_before < resumed["n_tasks"]
    clean = tmp_path / "clean"
    quiet_run(path, clean)
    assert compare_trials(read_trials(clean), read_trials(out))


def test_tasks_are_sized_to_the_run_and_the_workers(tmp_path):
    from experiments.runner import TASKS_PER_WORKER, WORK_PER_TASK

    keys = {"correct": 200, "wrong": 200, "seed": 3}
    attacks = [{"name": "none", "levels": [0]}, {"name": "simplify", "levels": [0.0, 0.3]},
               {"name": "noise", "levels": [0.1, 0.2]}]
    resolved = resolve_config(write_config(tmp_path, keys=keys, attacks=attacks))
    for workers in (1, 2, 4):
        sizes = granularity(resolved, workers)
        tasks = plan_tasks(resolved, sizes)
        correct = [t for t in tasks if t["kind"] == "correct"]
        assert len(correct) >= TASKS_PER_WORKER * workers  # a SIGKILL loses about 1/24 of the run
        assert all(len(t["keys"]) * 5 <= WORK_PER_TASK for t in correct)
        randomised = [t for t in tasks if t["kind"] == "original" and t["attack"]["name"] == "noise"]
        assert len(randomised) >= TASKS_PER_WORKER * workers
    assert granularity(resolved, 1)["correct"] > granularity(resolved, 4)["correct"]
    many = resolve_config(write_config(tmp_path, name="many", keys={**keys, "correct": 5000},
                                       attacks=attacks))
    assert granularity(many, 2)["correct"] * 5 <= WORK_PER_TASK  # large runs: more tasks, not longer ones
    fixed = resolve_config(write_config(tmp_path, name="fixed", keys={**keys, "per_task": 7},
                                        attacks=attacks))
    assert granularity(fixed, 4) == {"correct": 7, "stochastic": 7}


def test_a_run_resumed_with_another_worker_count_keeps_its_finished_tasks(tmp_path):
    keys = {"correct": 48, "wrong": 8, "seed": 3}
    path = write_config(tmp_path, keys=keys, executor={"kind": "local", "workers": 1})
    out = tmp_path / "out"
    first = quiet_run(path, out, executor="serial")
    shards = sorted((out / "shards").glob("*.parquet"))
    for shard in shards[::3]:
        shard.unlink()
    resumed = quiet_run(path, out, executor="local", workers=2)  # would cut the keys finer
    assert resumed["n_tasks"] == first["n_tasks"] and resumed["n_tasks_run"] == len(shards[::3])
    clean = tmp_path / "clean"
    quiet_run(path, clean, executor="local", workers=2)
    assert compare_trials(read_trials(clean), read_trials(out))


def test_a_run_killed_half_way_resumes_the_other_half_to_the_same_rows(tmp_path):
    path = write_config(tmp_path, scheme={"name": "fake-exp", "delay": 0.02},
                        keys={"correct": 60, "wrong": 20, "seed": 3},
                        executor={"kind": "local", "workers": 2})
    out = tmp_path / "out"
    script = textwrap.dedent(f"""
        from experiments.runner import run
        run({str(path)!r}, out_dir={str(out)!r}, progress=False, verbose=False, figures=False)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    resolved = resolve_config(path)
    n_tasks = len(plan_tasks(resolved, granularity(resolved, 2)))
    child = subprocess.Popen([sys.executable, "-c", script], env=env, cwd=str(REPO))
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(list((out / "shards").glob("*.parquet"))) < 0.5 * n_tasks:
            time.sleep(0.01)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    done = len(list((out / "shards").glob("*.parquet")))
    assert 0.5 * n_tasks <= done < n_tasks, "killed too late to test anything"
    resumed = quiet_run(path, out, workers=2)
    assert resumed["n_tasks_skipped"] == done and resumed["n_tasks_run"] <= 0.6 * resumed["n_tasks"]
    clean = tmp_path / "clean"
    quiet_run(path, clean, workers=2)
    assert compare_trials(read_trials(clean), read_trials(out))


def test_lock_is_exclusive_and_released(tmp_path):
    with RunLock(tmp_path) as lock:
        assert lock.path.exists()
        with pytest.raises(ConfigError, match="is writing these results"):
            RunLock(tmp_path).acquire()
    assert not (tmp_path / ".lock").exists()
    (tmp_path / ".lock").write_text(json.dumps({"pid": 2**22 + 12345, "host": os.uname().nodename}))
    with RunLock(tmp_path):  # a dead pid: taken over
        assert json.loads((tmp_path / ".lock").read_text())["pid"] == os.getpid()


# ---- determinism across executors (real SPOA) -------------------------------------------------
def test_same_rows_for_serial_local_processes_and_dask(tmp_path):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    path = write_config(
        tmp_path,
        meshes=["bunny-small"],
        scheme={"name": "spoa", "t_deg": 1.4, "b": 0.6, "operator": "mean"},
        keys={"correct": 4, "wrong": 4, "seed": 1, "per_task": 2},
        attacks=[{"name": "simplify", "levels": [0.2]},
                 {"name": "noise", "levels": [0.1], "params": {"mode": "amplitude"}}],
        plugins=[],
    )
    serial = quiet_run(path, tmp_path / "serial", executor="serial")
    local = quiet_run(path, tmp_path / "local", executor="local", workers=2)
    loopback = "127.0.0.1:0"  # a free local port: 8787 may be taken by another cluster
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                      dashboard_address=loopback) as cluster:
        dask = quiet_run(path, tmp_path / "dask", executor="dask", address=cluster.scheduler_address)
    assert serial["n_rows"] == local["n_rows"] == dask["n_rows"] == 2 * 12
    reference = read_trials(tmp_path / "serial")
    assert compare_trials(reference, read_trials(tmp_path / "local"))
    assert compare_trials(reference, read_trials(tmp_path / "dask"))
    # and the real scheme finds its watermark under mild noise (decimation defeats the
    # ring-1 mean operator on this small mesh: z ~ 1-2 at 20 %)
    noisy = reference[(reference.key_kind == "correct") & (reference.attack == "noise")]
    assert (noisy["zscore"] > 3).all()


def _blas_thread_setting(_task: int) -> str | None:
    return os.environ.get("OPENBLAS_NUM_THREADS")


def test_local_workers_start_single_threaded(monkeypatch):
    # the pool spawns lazily: the one-thread environment must outlive its constructor
    from experiments.executors import run_tasks

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    seen = [result for _, result in run_tasks(_blas_thread_setting, [0, 1, 2], kind="local", workers=2)]
    assert seen == ["1", "1", "1"]
    assert "OPENBLAS_NUM_THREADS" not in os.environ  # and the parent's is restored


def _warm_up_marker() -> None:
    import xml.dom.minidom  # noqa: F401  (a module no task imports)


def _has_module(name: str) -> bool:
    return name in sys.modules


def test_a_local_pool_starts_its_workers_at_once_and_warms_them():
    from experiments.executors import local_pool, run_tasks

    with local_pool(2, _warm_up_marker) as pool:
        assert len(pool._processes) == 2  # spawned before any task was given
        seen = [r for _, r in run_tasks(_has_module, ["xml.dom.minidom"] * 4, kind="local", workers=2,
                                         pool=pool)]
    assert seen == [True] * 4


def _report_sigint(queue) -> None:
    import signal

    queue.put(signal.getsignal(signal.SIGINT) == signal.SIG_IGN)


def test_workers_start_with_ctrl_c_ignored_and_the_parent_keeps_its_handler():
    """A Ctrl-C while a worker is still starting (before any initializer) must not print its
    interpreter's traceback: the workers are spawned with SIGINT ignored, which exec keeps."""
    import multiprocessing
    import signal

    from experiments.executors import _children_ignore_ctrl_c

    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    before = signal.getsignal(signal.SIGINT)
    with _children_ignore_ctrl_c():
        child = context.Process(target=_report_sigint, args=(queue,))
        child.start()
    assert signal.getsignal(signal.SIGINT) is before
    assert queue.get(timeout=60) is True
    child.join(60)
    outside = context.Process(target=_report_sigint, args=(queue,))  # and without the block: not ignored
    outside.start()
    assert queue.get(timeout=60) is False
    outside.join(60)


def test_sweep_workers_load_numba_at_their_start_only_for_long_sweeps(monkeypatch):
    from experiments.runner import PRELOAD_KEYS_PER_WORKER, _preload_kernels
    from meshmark import compiled

    monkeypatch.setenv("MESHMARK_COMPILED", "auto")
    long_enough = PRELOAD_KEYS_PER_WORKER * 2
    assert _preload_kernels(long_enough, 2) is compiled.installed()
    assert _preload_kernels(long_enough - 1, 2) is False
    monkeypatch.setenv("MESHMARK_COMPILED", "never")
    assert _preload_kernels(10 * long_enough, 2) is False
    assert compiled.preload() is False
    monkeypatch.setenv("MESHMARK_COMPILED", "sometimes")
    assert _preload_kernels(long_enough, 2) is False  # the first task reports the bad setting


def test_a_run_sends_its_tasks_before_importing_pandas_or_sparse_matrices():
    """The parent's path to its first task: the config checked (shipped meshes are known good and
    are not read), the tasks planned, with neither pandas nor scipy.sparse imported."""
    script = textwrap.dedent("""
        import sys
        import meshmark.io
        meshmark.io.load = None  # reading a mesh would fail
        from experiments.config import resolve_config
        from experiments.runner import plan_tasks
        tasks = plan_tasks(resolve_config("configs/smoke.yaml"))
        print(len(tasks), "pandas" in sys.modules, "scipy.sparse" in sys.modules)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    n_tasks, pandas, sparse = out.stdout.split()
    assert int(n_tasks) > 0 and (pandas, sparse) == ("False", "False")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "State:\tZ" not in state  # a zombie has exited


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc")
def test_local_workers_exit_when_the_run_is_killed(tmp_path):
    (tmp_path / "slow_tasks.py").write_text(textwrap.dedent(f"""
        import os, time
        def sleep_long(task):
            open(os.path.join({str(tmp_path)!r}, f"worker-{{os.getpid()}}"), "w").close()
            time.sleep(120)
    """))
    script = "from experiments.executors import run_tasks; import slow_tasks; " \
             "list(run_tasks(slow_tasks.sleep_long, [0, 1], kind='local', workers=2))"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    run = subprocess.Popen([sys.executable, "-c", script], env=env)
    try:
        deadline = time.monotonic() + 60
        while len(list(tmp_path.glob("worker-*"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        workers = [int(p.name.split("-")[1]) for p in tmp_path.glob("worker-*")]
        assert len(workers) == 2
        run.send_signal(signal.SIGKILL)  # no cleanup at all in the parent
        run.wait(10)
        deadline = time.monotonic() + 15
        while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(pid) for pid in workers)
    finally:
        run.kill()
        for pid in [int(p.name.split("-")[1]) for p in tmp_path.glob("worker-*")]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def _schemes_config(tmp_path: Path, name: str, schemes: list, **overrides) -> Path:
    import yaml

    path = write_config(tmp_path, name=name, **overrides)
    config = yaml.safe_load(path.read_text())
    del config["scheme"]
    config["schemes"] = schemes
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def test_readings_give_the_rows_of_separate_settings_without_embedding_again(tmp_path, monkeypatch):
    common = {"meshes": ["bunny-small"], "keys": {"correct": 4, "wrong": 4, "seed": 1},
              "attacks": [{"name": "simplify", "levels": [0.0, 0.3]}]}
    base = {"name": "spoa-robust", "statistic": "tail-mean"}
    readings = [{"statistic": "tail-contrast"}, {"statistic": "tail", "b": 0.5}]
    read = write_config(tmp_path, name="read", scheme={**base, "readings": readings}, **common)
    separate = _schemes_config(tmp_path, "separate", [base, *({**base, **r} for r in readings)], **common)
    resolved = resolve_config(read)
    assert resolved.embedded_by == [0, 0, 0] and len(resolved.schemes) == 3
    alone = plan_tasks(resolve_config(write_config(tmp_path, name="alone", scheme=base, **common)))
    assert [t["id"] for t in alone] == [t["id"] for t in plan_tasks(resolve_config(  # no readings: same ids
        write_config(tmp_path, name="alone2", scheme=base, **common)))]
    assert len(plan_tasks(resolved)) == len(alone)  # readings add no tasks
    assert not {t["id"] for t in plan_tasks(resolved)} & {t["id"] for t in alone}

    from meshmark.schemes.spoa_robust import SpoaRobust

    embeds = []
    original_embed = SpoaRobust.embed
    monkeypatch.setattr(SpoaRobust, "embed", lambda self, mesh, key: embeds.append(key) or
                        original_embed(self, mesh, key))
    quiet_run(read, tmp_path / "out-read")
    n_read = len(embeds)
    quiet_run(separate, tmp_path / "out-separate")
    assert n_read > 0 and len(embeds) - n_read == 3 * n_read  # each setting embeds its own
    a, b = read_trials(tmp_path / "out-read"), read_trials(tmp_path / "out-separate")
    assert sorted(a["setting"].unique()) == sorted(b["setting"].unique())
    assert a["setting_index"].nunique() == 3
    # the embed report reads with the setting's own b: only that column tells the b reading apart
    assert compare_trials(a.drop(columns="embed_ratio"), b.drop(columns="embed_ratio"))
    same_b = a["setting_index"] < 2
    assert a.loc[same_b, "embed_ratio"].equals(b.loc[same_b, "embed_ratio"])
    assert not np.allclose(a.loc[~same_b, "embed_ratio"], b.loc[~same_b, "embed_ratio"])


def test_a_reading_that_prepares_apart_gives_the_rows_of_a_separate_setting(tmp_path):
    common = {"meshes": ["bunny-small"], "keys": {"correct": 3, "wrong": 3, "seed": 2},
              "attacks": [{"name": "simplify", "levels": [0.0, 0.3]}]}
    base = {"name": "spoa-robust"}
    read = write_config(tmp_path, name="read", scheme={**base, "readings": [{"whiten": 1.0}]}, **common)
    separate = _schemes_config(tmp_path, "separate", [base, {**base, "whiten": 1.0}], **common)
    assert resolve_config(read).embedded_by == [0, 0]
    quiet_run(read, tmp_path / "out-read")
    quiet_run(separate, tmp_path / "out-separate")
    a, b = read_trials(tmp_path / "out-read"), read_trials(tmp_path / "out-separate")
    assert compare_trials(a, b)
    whitened = a["setting_index"] == 1
    plain = a.loc[~whitened].sort_values(["attack_index", "level_index", "key_kind", "key_index"])
    other = a.loc[whitened].sort_values(["attack_index", "level_index", "key_kind", "key_index"])
    assert not np.allclose(plain["raw_score"].to_numpy(), other["raw_score"].to_numpy())


def test_a_label_names_the_setting_and_its_readings_without_changing_the_rows(tmp_path):
    common = {"meshes": ["bunny-small"], "keys": {"correct": 3, "wrong": 3, "seed": 1},
              "attacks": [{"name": "simplify", "levels": [0.0, 0.3]}]}
    base = {"name": "spoa-robust", "statistic": "tail-mean", "readings": [{"statistic": "tail"}]}
    plain = write_config(tmp_path, name="plain", scheme=base, **common)
    named = write_config(tmp_path, name="named", scheme={**base, "label": "robust"}, **common)
    assert resolve_config(plain).labels == ["spoa-robust statistic=tail-mean", "spoa-robust statistic=tail"]
    assert resolve_config(named).labels == ["robust", "robust statistic=tail"]
    assert "label" not in resolve_config(named).schemes[0]  # not a scheme parameter
    quiet_run(plain, tmp_path / "out-plain")
    quiet_run(named, tmp_path / "out-named")
    a, b = read_trials(tmp_path / "out-plain"), read_trials(tmp_path / "out-named")
    assert list(dict.fromkeys(b["setting"])) == ["robust", "robust statistic=tail"]
    assert compare_trials(a.drop(columns="setting"), b.drop(columns="setting"))
    table = (tmp_path / "out-named" / "table.md").read_text()
    assert "| robust statistic=tail |" in table


def test_several_settings_give_a_comparison_table_and_figure(tmp_path):
    path = write_config(
        tmp_path,
        scheme=None,
        schemes=[{"name": "fake-exp", "bump": 0.05}, {"name": "fake-exp", "bump": 0.5}],
        keys={"correct": 12, "wrong": 12, "seed": 3},
        attacks=[{"name": "simplify", "levels": [0.0, 0.3]}],
    )
    import yaml

    config = yaml.safe_load(path.read_text())
    del config["scheme"]
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    out = tmp_path / "out"
    quiet_run(path, out, figures=True)
    text = (out / "compare.md").read_text()
    assert text.count("| simplify |") == 2
    assert (out / "figures" / "eer-by-level.png").stat().st_size > 0
    from experiments.tables import compare_settings, summarise

    eer, distortion = compare_settings(summarise(read_trials(out)))
    weak, strong = [c for c in eer.columns if c.endswith(" wo")]
    assert (eer[strong] < eer[weak]).all()  # a bump of 0.5 separates better than 0.05
    assert len(distortion) == 2 and np.isfinite(distortion["snr_db"]).all()


def test_schemes_that_carry_bits_give_their_bit_error_rate_per_trial_and_in_the_tables(tmp_path):
    path = _schemes_config(
        tmp_path, "bits", [{"name": "cho-1"}, {"name": "spoa"}], meshes=["bunny-small"],
        keys={"correct": 4, "wrong": 6, "seed": 2},
        attacks=[{"name": "none", "levels": [0]},
                 {"name": "noise", "levels": [0.3], "params": {"mode": "amplitude"}}],
    )
    out = tmp_path / "out"
    quiet_run(path, out)
    trials = read_trials(out)
    cho, spoa = trials[trials["scheme"] == "cho-1"], trials[trials["scheme"] == "spoa"]
    assert spoa["bit_error_rate"].isna().all() and cho["bit_error_rate"].notna().all()
    from meshmark import data
    from meshmark.schemes import get_scheme

    scheme, mesh = get_scheme("cho-1"), data.load("bunny-small")
    correct = cho[(cho["key_kind"] == "correct") & (cho["attack"] == "none")].sort_values("key_index")
    for i, row in zip(range(4), correct.itertuples(), strict=True):  # what the scheme reads, key by key
        marked, _ = scheme.embed(mesh, correct_key(2, i))
        assert row.bit_error_rate == scheme.bit_error_rate(scheme.prepare(marked), correct_key(2, i))
    assert correct["bit_error_rate"].max() < 0.1
    wrong = cho[cho["key_kind"] != "correct"]["bit_error_rate"]
    assert 0.3 < wrong.mean() < 0.7  # a wrong key's bits match by chance
    # score = (matching − other bits)/N with an abstaining bin 0, BER = (other + abstaining)/N: so
    # score ≥ 1 − 2·BER, equal where every bin is read (without attack; noise makes some abstain)
    assert (cho["ratio"] >= 1 - 2 * cho["bit_error_rate"] - 1e-12).all()
    clean = cho["attack"] == "none"
    assert np.allclose(cho.loc[clean, "ratio"], 1 - 2 * cho.loc[clean, "bit_error_rate"])
    table = pd.read_csv(out / "table.csv")
    assert table.loc[table["setting"] == "spoa", "ber_mean_c"].isna().all()
    noisy = table[(table["setting"] == "cho-1") & (table["attack"] == "noise")].iloc[0]
    noisy_correct = cho[(cho["attack"] == "noise") & (cho["key_kind"] == "correct")]
    assert noisy["ber_mean_c"] == pytest.approx(noisy_correct["bit_error_rate"].mean())
    assert "BER H1 / H0" in (out / "table.md").read_text()
    assert "Bit error rate of the correct key" in (out / "compare.md").read_text()
