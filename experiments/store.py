"""The result store of a run: its directory's lock, its shards (one parquet file per finished
task, written through a temporary file and a rename) and the trial table made from them.

Example
-------
>>> import tempfile
>>> from pathlib import Path
>>> import pandas as pd
>>> shards = Path(tempfile.mkdtemp())
>>> write_atomic(pd.DataFrame({"key_index": [1, 0]}), shard_path(shards, "task-a"))
>>> read_shard(shard_path(shards, "task-a"))["key_index"].tolist()
[1, 0]
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Iterable
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from meshmark.errors import ConfigError

from .trials import KINDS, TIME_COLUMNS

if TYPE_CHECKING:
    import pandas as pd

LOCK_NAME = ".lock"


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


# ---- lock ------------------------------------------------------------------------------------
def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class RunLock:
    """An exclusive lock on a results directory: a ``.lock`` file holding pid and host.

    A lock left by a dead process on this host is taken over; a live one (or one from
    another host, which cannot be checked) is refused with :class:`ConfigError`.
    """

    def __init__(self, directory: Path) -> None:
        self.path = Path(directory) / LOCK_NAME
        self.held = False

    def acquire(self) -> None:
        if self.path.parent.exists() and not self.path.parent.is_dir():
            raise ConfigError(f"{self.path.parent}: is a file, not a results directory; give another --out")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": _now()}
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self._owner()
                if owner is None:  # unreadable or half-written: wait for the writer once
                    time.sleep(0.2)
                    owner = self._owner()
                if owner is not None and self._alive(owner):
                    raise ConfigError(
                        f"{self.path.parent}: another run (pid {owner.get('pid')} on "
                        f"{owner.get('host')}, started {owner.get('started')}) is writing these "
                        f"results; wait for it, or choose another out_dir"
                    ) from None
                self.path.unlink(missing_ok=True)  # stale: its process is gone
                continue
            with os.fdopen(fd, "w") as handle:
                json.dump(me, handle)
            self.held = True
            return
        raise ConfigError(f"{self.path}: could not take the results lock; remove the file")

    def _owner(self) -> dict | None:
        try:
            owner = json.loads(self.path.read_text())
            return owner if isinstance(owner, dict) else None
        except (OSError, ValueError):
            return None

    @staticmethod
    def _alive(owner: dict) -> bool:
        pid = owner.get("pid")
        if not isinstance(pid, int):
            return False
        if owner.get("host") != socket.gethostname():
            return True  # cannot check another machine's processes
        return _pid_alive(pid)

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


# ---- shards ----------------------------------------------------------------------------------
def shard_path(shards_dir: Path, task_id: str) -> Path:
    return shards_dir / f"{task_id}.parquet"


def import_shard_writer() -> None:
    import pandas  # noqa: F401
    import pyarrow.parquet  # noqa: F401


def read_shard(path: Path) -> pd.DataFrame:
    """A shard as :func:`pandas.read_parquet` reads it (through ``pyarrow.parquet.ParquetFile``:
    measured, 2 ms a shard against 6 ms)."""
    import pyarrow.parquet as pq

    return pq.ParquetFile(path).read().to_pandas()


def _check_writable(path: Path) -> None:
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory; give a file name to write")
    if not path.parent.is_dir():
        raise ConfigError(f"{path}: the directory {str(path.parent)!r} does not exist; create it first")


def write_atomic(frame: pd.DataFrame, path: Path, *, csv: bool = False) -> None:
    """Write a DataFrame to ``path`` through a temp file and ``os.replace``."""
    path = Path(path)
    _check_writable(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    if csv:
        frame.to_csv(tmp, index=False)
    else:
        frame.to_parquet(tmp, index=False)
    os.replace(tmp, path)


def write_text_atomic(text: str, path: Path) -> None:
    path = Path(path)
    _check_writable(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def sorted_trials(frames: Iterable[pd.DataFrame]) -> pd.DataFrame:
    import pandas as pd

    trials = pd.concat(list(frames), ignore_index=True)
    order = {kind: i for i, kind in enumerate(KINDS)}
    trials["_kind_order"] = trials["key_kind"].map(order)
    trials = trials.sort_values(
        ["mesh_index", "setting_index", "attack_index", "level_index", "_kind_order", "key_index"],
        kind="stable",
    ).drop(columns="_kind_order")
    return trials.reset_index(drop=True)


def compare_trials(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    """Whether two trial tables hold the same trials (times excluded)."""
    drop = [c for c in TIME_COLUMNS if c in a.columns]
    left = a.drop(columns=drop).reset_index(drop=True)
    right = b.drop(columns=[c for c in TIME_COLUMNS if c in b.columns]).reset_index(drop=True)
    if list(left.columns) != list(right.columns) or len(left) != len(right):
        return False
    return bool(left.equals(right))


__all__ = ["RunLock", "compare_trials", "import_shard_writer", "read_shard", "shard_path", "sorted_trials",
           "write_atomic", "write_text_atomic"]
