"""Resource limits for hostile input and a time limit per detection.

meshmark is meant to be pointed at meshes found in the wild, i.e. files an adversary
controls.  :class:`Limits` gathers the bounds :func:`meshmark.io.load` enforces before
it allocates anything (vertex and face counts, file and line sizes, gzip expansion)
and the time a detection may take; :func:`time_limit` enforces the latter.  Every
limit can be set by keyword, or through the environment (:meth:`Limits.from_env`)::

    MESHMARK_MAX_VERTICES  MESHMARK_MAX_FACES  MESHMARK_MAX_BYTES
    MESHMARK_MAX_LINE_BYTES  MESHMARK_MAX_GZIP_RATIO  MESHMARK_DETECT_SECONDS

Exceeding a limit raises a :class:`LimitExceededError` (a
:class:`~meshmark.errors.MeshmarkError`) with a one-line message that names the limit
and how to raise it.

Examples
--------
>>> limits = Limits(max_vertices=1000)
>>> limits.max_vertices, limits.max_faces == Limits().max_faces
(1000, True)
"""

from __future__ import annotations

import math
import operator
import os
import re
import signal
import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace

from .errors import MeshFormatError, MeshmarkError

__all__ = [
    "DEFAULT_LIMITS",
    "LimitExceededError",
    "Limits",
    "MeshLimitError",
    "time_limit",
]


class LimitExceededError(MeshmarkError):
    """A resource limit (size, count, time) was exceeded."""


class MeshLimitError(MeshFormatError, LimitExceededError):
    """A mesh file exceeds a size or count limit (both a format and a limit error)."""


#: environment variable read by :meth:`Limits.from_env` for each field
ENV_VARIABLES: dict[str, str] = {
    "max_vertices": "MESHMARK_MAX_VERTICES",
    "max_faces": "MESHMARK_MAX_FACES",
    "max_bytes": "MESHMARK_MAX_BYTES",
    "max_line_bytes": "MESHMARK_MAX_LINE_BYTES",
    "max_gzip_ratio": "MESHMARK_MAX_GZIP_RATIO",
    "detect_seconds": "MESHMARK_DETECT_SECONDS",
}


#: the ``meshmark`` option for each field that has one
CLI_OPTIONS: dict[str, str] = {
    "max_vertices": "--max-vertices",
    "max_faces": "--max-faces",
    "max_bytes": "--max-bytes",
    "detect_seconds": "--detect-seconds",
}


def raise_advice(field: str) -> str:
    """How to raise one limit, for a message: the command-line option (if any), the environment
    variable and the :class:`Limits` field.

    Examples
    --------
    >>> raise_advice("max_faces")
    'raise it with --max-faces, MESHMARK_MAX_FACES or Limits(max_faces=...)'
    >>> raise_advice("max_gzip_ratio")
    'raise it with MESHMARK_MAX_GZIP_RATIO or Limits(max_gzip_ratio=...)'
    """
    ways = [way for way in (CLI_OPTIONS.get(field), ENV_VARIABLES[field]) if way]
    return f"raise it with {', '.join(ways)} or Limits({field}=...)"


@dataclass(frozen=True)
class Limits:
    """Bounds on what a mesh file and a detection may cost.

    Parameters
    ----------
    max_vertices, max_faces : int
        Largest vertex / triangle count a file may declare or hold (50 M / 100 M:
        above the largest scanned models, still within a workstation's memory).
    max_bytes : int
        Largest file, or decompressed ``.gz`` payload, in bytes (4 GiB).
    max_line_bytes : int
        Longest line of a text format (OFF, OBJ, ASCII PLY/STL) in bytes (16 MiB,
        far beyond any polygon); a longer "line" is refused after reading that much.
    max_gzip_ratio : float
        Largest ratio of decompressed to compressed size of a ``.gz`` file or an
        ``.npz`` member (mesh text compresses 3-10x; 200 stops decompression bombs
        early without refusing real files).
    detect_seconds : float or None
        Wall-clock seconds one detection may take (:func:`time_limit`); ``None`` or
        0 for no limit.

    Examples
    --------
    >>> Limits(max_bytes=2**20).max_bytes
    1048576
    """

    max_vertices: int = 50_000_000
    max_faces: int = 100_000_000
    max_bytes: int = 4 * 2**30
    max_line_bytes: int = 16 * 2**20
    max_gzip_ratio: float = 200.0
    detect_seconds: float | None = 600.0

    def __post_init__(self) -> None:
        for name in ("max_vertices", "max_faces", "max_bytes", "max_line_bytes"):
            value = getattr(self, name)
            try:
                number = operator.index(value)  # int, numpy integers; not 1.5 or "10"
            except TypeError:
                number = -1
            if isinstance(value, bool) or number < 0:
                raise LimitExceededError(
                    f"limit {name} must be a non-negative integer, got {value!r}"
                )
            object.__setattr__(self, name, int(number))
        ratio = self.max_gzip_ratio
        if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not ratio >= 1:
            raise LimitExceededError(f"limit max_gzip_ratio must be a number >= 1, got {ratio!r}")
        seconds = self.detect_seconds
        if seconds is not None and (
            isinstance(seconds, bool) or not isinstance(seconds, (int, float))
            or not math.isfinite(seconds) or seconds < 0
        ):
            raise LimitExceededError(
                f"limit detect_seconds must be a non-negative number or None, got {seconds!r}"
            )

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None, **overrides: object) -> Limits:
        """Defaults, replaced by the ``MESHMARK_*`` variables that are set, then by ``overrides``.

        Sizes accept an integer with an optional binary suffix (``512M``, ``2G``);
        ``MESHMARK_DETECT_SECONDS=0`` (or ``none``) disables the time limit.

        Raises
        ------
        LimitExceededError
            A variable is not a valid number (the message names the variable).

        Examples
        --------
        >>> Limits.from_env({"MESHMARK_MAX_BYTES": "1G"}).max_bytes
        1073741824
        >>> Limits.from_env({"MESHMARK_DETECT_SECONDS": "0"}).detect_seconds is None
        True
        """
        environ = os.environ if environ is None else environ
        values: dict[str, object] = {}
        for name, variable in ENV_VARIABLES.items():
            text = environ.get(variable)
            if text is None or not text.strip():
                continue
            values[name] = _parse_env_value(name, variable, text.strip())
        values.update({k: v for k, v in overrides.items() if v is not None})
        unknown = set(values) - {f.name for f in fields(cls)}
        if unknown:
            raise LimitExceededError(f"unknown limit(s) {', '.join(sorted(unknown))}")
        return replace(cls(), **values)

    def time_limit(self, what: str = "detection"):
        """:func:`time_limit` with ``detect_seconds`` (a no-op when it is None or 0)."""
        return time_limit(self.detect_seconds, what=what)


#: the defaults, for signatures and documentation
DEFAULT_LIMITS = Limits()

_SIZE_SUFFIXES = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
_SIZE = re.compile(r"(\d+)\s*([KMGT]?)(?:I?B)?", re.IGNORECASE)


def _parse_env_value(name: str, variable: str, text: str) -> object:
    if name == "detect_seconds":
        if text.lower() in ("none", "off", "inf", "0"):
            return None
        try:
            seconds = float(text)
        except ValueError:
            seconds = -1.0
        if not math.isfinite(seconds) or seconds < 0:
            raise LimitExceededError(
                f"{variable}={text[:40]!r} is not a number of seconds (use e.g. 120, or 0 for none)"
            )
        return seconds or None
    if name == "max_gzip_ratio":
        try:
            return float(text)
        except ValueError:
            raise LimitExceededError(f"{variable}={text[:40]!r} is not a number") from None
    match = _SIZE.fullmatch(text)
    if match is None:
        raise LimitExceededError(
            f"{variable}={text[:40]!r} is not a non-negative integer (suffixes K, M, G, T allowed)"
        )
    return int(match.group(1)) * _SIZE_SUFFIXES[match.group(2).upper()]


# ------------------------------------------------------------------------- time limit


@contextmanager
def time_limit(seconds: float | None, what: str = "detection") -> Iterator[None]:
    """Raise :class:`LimitExceededError` if the ``with`` block runs longer than ``seconds``.

    Uses ``signal.setitimer`` and ``SIGALRM``, so it only works in the main thread of
    a POSIX process; elsewhere (worker threads, Windows) and for ``seconds`` None or 0
    it does nothing.  An enclosing limit keeps running: the shorter one fires, and on
    exit the enclosing timer is re-armed with what is left of it.  The signal
    interrupts Python code and blocking system calls, not a single long C call (the
    error is raised as soon as that call returns).

    Examples
    --------
    >>> with time_limit(5.0):
    ...     total = sum(range(1000))
    >>> try:
    ...     with time_limit(0.05, what="the busy loop"):
    ...         while True:
    ...             pass
    ... except LimitExceededError as exc:
    ...     print(str(exc).split(";")[0])
    the busy loop took longer than the time limit of 0.05 s
    """
    usable = (
        seconds is not None and seconds > 0 and hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
    )
    if not usable:
        yield
        return
    seconds = float(seconds)

    def on_alarm(signum, frame):  # noqa: ARG001 - signal handler signature
        raise LimitExceededError(
            f"{what} took longer than the time limit of {seconds:g} s; "
            f"{raise_advice('detect_seconds')} (0 for none)"
        )

    started = time.monotonic()
    previous_handler = signal.signal(signal.SIGALRM, on_alarm)
    outer_delay, outer_interval = signal.setitimer(signal.ITIMER_REAL, seconds)
    if 0 < outer_delay < seconds:  # an enclosing limit fires first: keep it
        signal.signal(signal.SIGALRM, previous_handler)
        signal.setitimer(signal.ITIMER_REAL, outer_delay, outer_interval)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous_handler)
        if outer_delay > 0:
            left = outer_delay - (time.monotonic() - started)
            # An outer limit that ran out meanwhile fires right away.
            signal.setitimer(signal.ITIMER_REAL, max(left, 1e-6), outer_interval)
