"""Exceptions raised by meshmark.

Every error meant for a user is a :class:`MeshmarkError` (a ``ValueError``) whose
message is one line: what was wrong, where, and what to do.  The command line
prints that line and exits with status 2.
"""

from __future__ import annotations


class MeshmarkError(ValueError):
    """Base class of all user-facing meshmark errors."""


class MeshFormatError(MeshmarkError):
    """A mesh file cannot be read or written (bad syntax, unknown format, ...)."""


class InvalidMeshError(MeshmarkError):
    """Mesh arrays are invalid (NaN coordinates, indices out of range, ...)."""


class DegenerateFrameError(MeshmarkError):
    """The canonical frame (centre and principal axis) is not well defined."""


class InsufficientVerticesError(MeshmarkError):
    """The mesh has too few usable vertices for the requested watermark."""


class ConfigError(MeshmarkError):
    """A parameter, scheme, operator or attack name is unknown or out of range."""


class EmbedVerificationError(MeshmarkError):
    """An embedding whose own detection (same key, same settings, default p_fa) does not find the
    mark; nothing is written.  ``report`` is the embedding's report, ``result`` the detection's
    (None if the mark could not be read at all)."""

    def __init__(self, message: str, report=None, result=None) -> None:
        super().__init__(message)
        self.report = report
        self.result = result


class KeyFileError(MeshmarkError):
    """A key file cannot be read or written, or disagrees with the settings given beside it."""


class MissingExtraError(MeshmarkError, ImportError):
    """A feature needs a package of an optional extra that is not installed."""


#: the optional packages and the extra (``pip install 'meshmark[<extra>]'``) that brings each
EXTRAS = {
    "pymeshlab": "attacks", "fast_simplification": "attacks",
    "pandas": "experiments", "pyarrow": "experiments", "matplotlib": "experiments",
    "yaml": "experiments", "pydantic": "experiments", "tqdm": "experiments",
    "numba": "fast", "dask": "dask", "distributed": "dask",
    "pygltflib": "gltf", "trimesh": "trimesh",
}


def missing_extra(module: str, feature: str) -> MissingExtraError:
    """The one-line error for ``feature`` needing the missing ``module``.

    Examples
    --------
    >>> print(missing_extra("pandas", "meshmark run"))
    meshmark run needs pandas, which is not installed: pip install 'meshmark[experiments]'
    """
    top = module.split(".")[0]
    extra = EXTRAS.get(top)
    how = f"pip install 'meshmark[{extra}]'" if extra else f"pip install {top}"
    return MissingExtraError(f"{feature} needs {top}, which is not installed: {how}")


def require(module: str, feature: str):
    """``import module``, or raise :func:`missing_extra`'s error for ``feature``."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise missing_extra(module, feature) from None


def file_path(path, what: str, error: type[MeshmarkError]):
    """``path`` as a :class:`pathlib.Path`, or ``error`` naming ``what`` needed it if it is not a
    ``str`` or path-like.

    Examples
    --------
    >>> file_path(None, "load", MeshFormatError)
    Traceback (most recent call last):
    ...
    meshmark.errors.MeshFormatError: load needs a file path (str or Path), got NoneType
    """
    import os
    from pathlib import Path

    if not isinstance(path, (str, os.PathLike)):
        raise error(f"{what} needs a file path (str or Path), got {type(path).__name__}")
    return Path(path)
