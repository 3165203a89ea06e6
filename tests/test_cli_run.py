"""``meshmark run`` as a user types it: Ctrl-C stops it within about a second, keeps every finished
task and says how to resume; a bad mesh in a config fails before any work starts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import yaml
from as_typed import MESHMARK, meshmark_cli, one_line_error

from experiments.runner import compare_trials

#: a plugin of the kind a user writes beside a config: a scheme whose every embedding takes a while,
#: each worker noting its pid (so that the test can see the workers stop)
SLOW_PLUGIN = '''
import os
import time
import zlib

import numpy as np

from meshmark.keys import canonical_key
from meshmark.schemes import Scheme, register_scheme
from meshmark.schemes.common import make_report


@register_scheme("slow-test")
class Slow(Scheme):
    """Marks nothing, slowly; scores a key by a hash (a stand-in for a real scheme)."""

    def __init__(self, seconds: float = 1.0) -> None:
        self._params = {"seconds": seconds}

    def embed(self, mesh, key):
        open(os.path.join(os.path.dirname(__file__), f"worker-{os.getpid()}"), "w").close()
        time.sleep(self._params["seconds"])
        marked = mesh.with_vertices(mesh.vertices * (1 + 1e-9))
        return marked, make_report(self, mesh, marked, iterations=1, ratio=0.0, converged=True,
                                   centre=np.zeros(3), details={})

    def prepare(self, mesh):
        return mesh.n_vertices

    def ratios_by_orientation(self, prepared, keys):
        values = [zlib.crc32(f"{canonical_key(k)}-{prepared}".encode()) % 1000 / 1000 for k in keys]
        return np.column_stack([values, values])
'''


def _config(folder: Path, name: str, **overrides) -> Path:
    (folder / "slow_plugin.py").write_text(textwrap.dedent(SLOW_PLUGIN))
    config = {"name": name, "meshes": ["sphere"], "scheme": {"name": "slow-test"},
              "keys": {"correct": 10, "wrong": 4, "per_task": 1}, "attacks": [{"name": "none"}],
              "detector": {"n_reference": 16}, "plugins": ["slow_plugin.py"], **overrides}
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def _alive(pid: int) -> bool:
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False


def test_ctrl_c_stops_a_run_within_a_second_keeps_the_finished_tasks_and_the_same_command_resumes(tmp_path):
    _config(tmp_path, "sweep")
    command = "meshmark run sweep.yaml --workers 2 --no-figures"
    environment = {k: v for k, v in os.environ.items() if not k.startswith("MESHMARK_")}
    # a session of its own, as a terminal's: Ctrl-C sends SIGINT to the whole process group
    run = subprocess.Popen([str(MESHMARK), *command.split()[1:]], cwd=tmp_path, env=environment,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    shards = tmp_path / "results" / "sweep" / "shards"
    try:
        deadline = time.monotonic() + 120
        while len(list(shards.glob("*.parquet"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        os.killpg(run.pid, signal.SIGINT)
        pressed = time.monotonic()
        _, err = run.communicate(timeout=60)
        stopped = time.monotonic() - pressed
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    saved = len(list(shards.glob("*.parquet")))
    assert run.returncode == 130 and stopped < 3.0, (run.returncode, stopped, err[-500:])
    last = err.strip().splitlines()[-1]
    assert last == (f"meshmark: interrupted: {saved} of 11 tasks are saved in results/sweep/shards; the same "
                    f"command resumes where this run stopped: {command}")
    assert 2 <= saved < 11 and not list(shards.glob(".*.tmp"))
    assert not (tmp_path / "results" / "sweep" / ".lock").exists()
    deadline = time.monotonic() + 10  # the workers stop with the run
    workers = [int(p.name.split("-")[1]) for p in tmp_path.glob("worker-*")]
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert workers and not any(_alive(pid) for pid in workers)

    resumed = meshmark_cli(command, tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resumed: {saved} of 11 tasks were already done" in resumed.stdout
    _config(tmp_path, "clean")
    assert meshmark_cli("meshmark run clean.yaml --workers 2 --no-figures", tmp_path).returncode == 0
    trials = [pd.read_parquet(tmp_path / "results" / run / "trials.parquet") for run in ("sweep", "clean")]
    assert compare_trials(*trials)


def test_ctrl_c_while_the_command_line_is_still_imported_ends_in_one_line(monkeypatch, capsys):
    """The console script imports the CLI inside its own guard: a Ctrl-C during that import (the
    first ~0.15 s of every command) is one line and exit 130, as later."""
    import types

    from experiments import console

    class Interrupted(types.ModuleType):
        def __getattr__(self, name):
            raise KeyboardInterrupt

    monkeypatch.setitem(sys.modules, "experiments.cli", Interrupted("experiments.cli"))
    assert console.main() == 130
    assert capsys.readouterr().err == "meshmark: interrupted\n"


def test_a_corrupt_mesh_listed_in_a_config_fails_validation_before_any_work(tmp_path):
    (tmp_path / "broken.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\nnan 1 0\n3 0 1 2\n")
    _config(tmp_path, "bad", meshes=["sphere", "broken.off"])
    error = one_line_error(meshmark_cli("meshmark run bad.yaml --workers 2", tmp_path))
    assert error.startswith("meshmark: error: bad.yaml: meshes[1]: ")
    assert "broken.off" in error and "NaN" in error
    assert not (tmp_path / "results").exists()  # no progress bar, no results directory: nothing started
