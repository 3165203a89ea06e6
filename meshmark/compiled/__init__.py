"""When meshmark runs its compiled (numba) kernels instead of numpy.

Every kernel repeats its numpy twin's arithmetic in the same order, so the results are the
same bit for bit; only the time differs (the exception, the Bezier fit's search order, is
documented in :mod:`meshmark.compiled.bezier`).  Loading numba and a cached kernel costs about
:data:`LOAD_SECONDS` per process, which one SPOA embedding repays only on large meshes, and
which, once paid, makes the kernels faster from :data:`LOADED_MIN_VERTICES` vertices.  The
kernels are in :mod:`.ring` (eq 11), :mod:`.bezier` (eq 12–14), :mod:`.cut` (SPOA's cut
passes), :mod:`.tails` (the tail counts of eq 26) and :mod:`.cotan` (the cotangent operator's
edges and weights); numba comes with the ``fast`` extra.

The environment variable ``MESHMARK_COMPILED`` chooses:

* ``auto`` (the default): an embedding loads numba for meshes of :data:`MIN_VERTICES` or
  more, and for meshes of :data:`LOADED_MIN_VERTICES` or more once this process has spent
  :data:`LOAD_SECONDS` in numpy embeddings that the kernels would have run (the ski-rental
  rule: a one-off embedding never pays for the load, a sweep or a loop pays it once, after
  no more time than the load itself costs).  While numba is loaded, the kernels run for
  meshes of :data:`LOADED_MIN_VERTICES` or more (or from a kernel's own minimum, where it
  starts to pay).  Nothing else loads numba, so a detection in a new process never pays for it.
* ``always`` / ``never``: as they say (``always`` at any size).

Examples
--------
>>> mode() in MODES
True
>>> MIN_VERTICES, LOADED_MIN_VERTICES, LOAD_SECONDS
(500000, 20000, 1.0)
"""

from __future__ import annotations

import functools
import os
import sys

from ..errors import ConfigError, missing_extra

MODES = ("auto", "always", "never")
#: an embedding on a mesh this large loads numba (``auto``)
MIN_VERTICES = 500_000
#: with numba loaded, kernels run on meshes this large (``auto``)
LOADED_MIN_VERTICES = 20_000
#: about what loading numba and the cached kernels costs a process, in seconds
LOAD_SECONDS = 1.0
#: seconds this process has spent in numpy embeddings that the kernels would have run
_numpy_seconds = 0.0


def mode() -> str:
    """``MESHMARK_COMPILED`` (``auto`` if unset); a value that is not a mode is a ConfigError."""
    value = os.environ.get("MESHMARK_COMPILED", "auto").strip().lower() or "auto"
    if value not in MODES:
        raise ConfigError(f"MESHMARK_COMPILED={value!r} is not a mode: use one of {', '.join(MODES)}")
    return value


def wanted(n_vertices: int, min_vertices: int = LOADED_MIN_VERTICES, by_size: bool = True) -> bool:
    """Whether work on ``n_vertices`` runs compiled; loads numba if it decides so.

    ``min_vertices``: the size from which the kernel pays once numba is loaded.  ``by_size``
    False: a large mesh alone does not load numba (a detection, cheap in numpy at any size,
    loads it only by the time rule).
    """
    chosen = mode()
    if chosen == "never":
        return False
    if chosen == "always" or (by_size and n_vertices >= MIN_VERTICES):
        return available()
    if n_vertices >= min_vertices and _numpy_seconds >= LOAD_SECONDS:
        return available()  # the process has spent the load's cost in numpy: load it now
    return active(n_vertices, min_vertices)


def record_numpy(n_vertices: int, seconds: float, min_vertices: int = LOADED_MIN_VERTICES) -> None:
    """Work on ``n_vertices`` ran numpy where a kernel could have run: count its time towards
    :data:`LOAD_SECONDS` (meshes below the kernel's ``min_vertices`` do not count)."""
    global _numpy_seconds
    if n_vertices >= min_vertices:
        _numpy_seconds += float(seconds)


def active(n_vertices: int, min_vertices: int = LOADED_MIN_VERTICES) -> bool:
    """Whether a kernel runs on ``n_vertices`` now, without loading numba for it (``auto``:
    only while numba is loaded, and from ``min_vertices``, where the kernel starts to pay)."""
    chosen = mode()
    if chosen == "never":
        return False
    if chosen == "auto" and (n_vertices < min_vertices or "numba" not in sys.modules):
        return False
    return available()


@functools.cache
def available() -> bool:
    """Whether numba can be imported (imports it).  Without it (the ``fast`` extra not installed)
    the numpy code runs, with the same results; ``MESHMARK_COMPILED=always`` is then an error."""
    try:
        import numba  # noqa: F401
    except ImportError:
        if mode() == "always":
            raise missing_extra("numba", "MESHMARK_COMPILED=always") from None
        return False
    return True


def installed() -> bool:
    """Whether numba is installed, without importing it."""
    import importlib.util

    return importlib.util.find_spec("numba") is not None


def preload() -> bool:
    """Load numba now, unless ``MESHMARK_COMPILED=never``: a process that knows it will run many
    embeddings and detections (a sweep's worker) pays the load at its start instead of after
    :data:`LOAD_SECONDS` of numpy work.  From then on ``auto`` runs the kernels as while numba
    is loaded.  Returns whether numba is loaded."""
    if mode() == "never":
        return False
    return available()

