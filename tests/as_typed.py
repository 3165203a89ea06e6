"""Helpers of the command-line tests: run ``meshmark ...`` as a user types it in a shell."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

#: the console script installed beside the interpreter that runs the tests
MESHMARK = Path(sys.executable).with_name("meshmark")


def meshmark_cli(
    command: str, cwd: Path, env: dict | None = None, timeout: float = 300
) -> subprocess.CompletedProcess:
    """Run ``command`` (a line as typed, starting with ``meshmark``) in ``cwd``, without the caller's
    ``MESHMARK_*`` variables (``env`` adds some)."""
    argv = shlex.split(command)
    assert argv[0] == "meshmark"
    environment = {k: v for k, v in os.environ.items() if not k.startswith("MESHMARK_")}
    environment.update(env or {})
    return subprocess.run([str(MESHMARK), *argv[1:]], cwd=cwd, env=environment, capture_output=True,
                          text=True, timeout=timeout)


def one_line_error(out: subprocess.CompletedProcess) -> str:
    """The error line of a command that failed as bad input does: exit 2, one line on stderr, nothing on
    stdout."""
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert out.stderr.startswith("meshmark: error: ") and out.stderr.count("\n") == 1, out.stderr
    assert "Traceback" not in out.stderr and not out.stdout
    return out.stderr.strip()
