"""The dask executor against real ``distributed.LocalCluster``s: one thread per worker or a refusal,
matching versions, files shipped by content, a failed task retried once, the dashboard printed."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from distributed import LocalCluster

from experiments import executors
from experiments.executors import run_tasks
from meshmark.errors import ConfigError

LOOPBACK = "127.0.0.1:0"  # a dashboard on a free local port: 8787 may be taken by another cluster


def _read(task: dict) -> bytes:
    return Path(task["path"]).read_bytes()


def _fail_first(task: dict) -> str:
    """Fails on its first attempt (a marker file records it), succeeds on the second."""
    marker = Path(task["marker"])
    attempts = int(marker.read_text()) if marker.exists() else 0
    marker.write_text(str(attempts + 1))
    if attempts == 0:
        raise RuntimeError("a worker fell over")
    return "done"


def _fail_always(task: dict) -> str:
    marker = Path(task["marker"])
    marker.write_text(str(int(marker.read_text()) + 1 if marker.exists() else 1))
    raise RuntimeError("broken for good")


@pytest.fixture(scope="module")
def threads_cluster():
    """In-process workers with one thread each: fast to start, enough for the checks."""
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=LOOPBACK) as cluster:
        yield cluster


def test_a_cluster_with_two_threads_per_worker_is_refused():
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                      dashboard_address=LOOPBACK) as cluster:
        with pytest.raises(ConfigError, match=r"runs 2 threads; meshmark needs one thread per worker.*"
                                              r"--nthreads 1") as caught:
            list(run_tasks(_read, [{"path": "x"}], kind="dask", address=cluster.scheduler_address, log=None))
    assert "\n" not in str(caught.value)


def test_workers_with_other_versions_are_refused(threads_cluster, monkeypatch):
    real = executors._client_versions

    def older_worker(client):
        versions = real(client)
        for worker in versions["workers"].values():
            worker["packages"]["meshmark"] = "0.0.1"
        return versions

    monkeypatch.setattr(executors, "_client_versions", older_worker)
    with pytest.raises(ConfigError, match=r"has meshmark 0\.0\.1, this client 0\.1\.0; install the same"):
        list(run_tasks(_read, [{"path": "x"}], kind="dask", address=threads_cluster.scheduler_address,
                       log=None))


def test_matching_versions_pass_and_the_check_compares_meshmark(threads_cluster):
    from distributed import Client

    with Client(threads_cluster) as client:
        assert executors.check_cluster(client, log=None) == 1
        versions = executors._client_versions(client)
    assert versions["client"]["packages"]["meshmark"] == "0.1.0"
    assert all(w["packages"]["meshmark"] == "0.1.0" for w in versions["workers"].values())


def test_a_failed_task_is_retried_once(threads_cluster, tmp_path):
    address = threads_cluster.scheduler_address
    flaky = {"marker": str(tmp_path / "flaky")}
    assert [r for _, r in run_tasks(_fail_first, [flaky], kind="dask", address=address, log=None)] == ["done"]
    assert (tmp_path / "flaky").read_text() == "2"
    broken = {"marker": str(tmp_path / "broken")}
    with pytest.raises(RuntimeError, match="broken for good"):
        list(run_tasks(_fail_always, [broken], kind="dask", address=address, log=None))
    assert (tmp_path / "broken").read_text() == "2"  # one try and one retry, no more


def test_files_reach_worker_processes_by_content_and_the_dashboard_is_printed(tmp_path):
    path = tmp_path / "scan.ply.gz"
    path.write_bytes(b"the mesh's bytes")
    files = {str(path): path.read_bytes()}
    path.unlink()  # gone from the client's disk: only its content can reach the worker
    lines: list[str] = []
    results = list(run_tasks(_read, [{"path": str(path), "other": 1}], kind="dask", workers=1, files=files,
                             log=lines.append))
    (task, content), = results
    assert content == b"the mesh's bytes" and task["path"] == str(path)  # the caller's task, unchanged
    assert len(lines) == 1 and "1 workers, one thread each" in lines[0]
    assert "dashboard: http://127.0.0.1:" in lines[0]


def test_a_run_on_dask_ships_a_file_mesh_and_gives_the_serial_rows(tmp_path):
    import yaml

    from experiments.runner import compare_trials, run
    from meshmark import data

    mesh = tmp_path / "meshes" / "scan.off"
    mesh.parent.mkdir()
    shutil.copy(data.path("bunny-small"), mesh)
    config = {"name": "ship", "meshes": [str(mesh)], "scheme": {"name": "spoa"},
              "keys": {"correct": 2, "wrong": 2, "seed": 5}, "attacks": [{"name": "none"}],
              "detector": {"n_reference": 16}}
    path = tmp_path / "ship.yaml"
    path.write_text(yaml.safe_dump(config))
    quiet = {"progress": False, "verbose": False, "figures": False}
    run(path, executor="serial", out_dir=tmp_path / "serial", **quiet)
    with LocalCluster(n_workers=1, processes=True, threads_per_worker=1,
                      dashboard_address=LOOPBACK) as cluster:
        run(path, executor="dask", address=cluster.scheduler_address, out_dir=tmp_path / "dask", **quiet)
    import pandas as pd

    serial, dask = (pd.read_parquet(tmp_path / name / "trials.parquet") for name in ("serial", "dask"))
    assert compare_trials(serial, dask) and set(dask["mesh"]) == {"scan"}
    assert dask.loc[dask["key_kind"] == "correct", "detected"].all()
