"""What the ``meshmark`` commands share: key, mesh and parameter reading, output, usage errors."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from meshmark.errors import MeshmarkError

from .serialise import strict_json

KEY_HELP = (
    "watermark key. Prefer --key-file PATH or the MESHMARK_KEY environment variable: "
    "--key is visible in shell history and process lists"
)
KEY_FILE_HELP = (
    "a key file made by meshmark keygen (it gives the scheme and its parameters too), or a file whose "
    "one line is the key"
)


KEYGEN_DESCRIPTION = (
    "Write a new key file OUTPUT (JSON, mode 0600, never overwritten): a 256-bit secret from the secrets "
    "module, the scheme and every parameter resolved to its value, the meshmark version and the key's "
    "fingerprint."
)
EMBED_DESCRIPTION = (
    "Watermark INPUT into OUTPUT (float64). The mark is detected in the mesh to be written, with the same "
    "key and settings at the default p_fa, before anything is written: if it is not found, nothing is "
    "written and the command exits 2. Written in the input's format, OUTPUT is the input file with only "
    "the positions changed (texture coordinates, materials, colours, properties, polygons as given)."
)


class UsageError(MeshmarkError):
    """Bad command-line usage."""


def _parse_params(items: list[str] | None) -> dict[str, Any]:
    """``--param NAME=VALUE`` items (:func:`meshmark.params.parse_assignments`)."""
    from meshmark.params import parse_assignments

    return parse_assignments(items)


def _read_key(args: argparse.Namespace):
    """The key: ``--key`` text, a :class:`meshmark.Key` read from ``--key-file``, or ``MESHMARK_KEY``."""
    if getattr(args, "key", None) and getattr(args, "key_file", None):
        raise UsageError(f"--key and --key-file {args.key_file} both give a key; give one of them")
    if getattr(args, "key", None):
        return args.key
    if getattr(args, "key_file", None):
        from meshmark.keys import Key

        return Key.load(args.key_file)
    env = os.environ.get("MESHMARK_KEY")
    if env:
        return env
    raise UsageError("no key given: use --key-file PATH (make one with meshmark keygen), the MESHMARK_KEY "
                     "variable, or --key KEY")


def _flag_text(name: str, value: Any) -> str:
    """A setting as the command line gives it, for messages."""
    from meshmark.params import show

    if name == "scheme":
        return f"--scheme {value}"
    text = show(value)
    return f"--param {name}={text.strip(chr(39))}"


def _setting_flags(name: str, value: Any) -> list[str]:
    """The flags that give a setting on the command line, each ready for a shell: a nested value
    as one dotted ``--param`` per entry (``--param operator_params.projection=central``)."""
    import shlex

    if name == "scheme":
        return [f"--scheme {shlex.quote(str(value))}"]
    if isinstance(value, dict):
        return [flag for key, inner in value.items() for flag in _setting_flags(f"{name}.{key}", inner)]
    return [f"--param {shlex.quote(_flag_text(name, value).removeprefix('--param '))}"]


def _key_text(key) -> str:
    """The key as reports name it: its fingerprint (never the secret) and where it came from."""
    from meshmark.keys import Key, key_fingerprint

    if isinstance(key, Key):
        where = f" (key file {key.path})" if key.path else ""
        return f"key {key.fingerprint}{where}"
    return f"key {key_fingerprint(key)}"


def _limits(args: argparse.Namespace):
    from meshmark.limits import Limits

    overrides = {
        name: getattr(args, name)
        for name in ("max_vertices", "max_faces", "max_bytes", "detect_seconds")
        if getattr(args, name, None) is not None
    }
    return Limits.from_env(**overrides)


def _input_path(path: str) -> Path:
    """The file an input names: itself, or the shipped mesh of that name where no such file exists."""
    from meshmark import data

    if not Path(path).exists() and path in data.names():
        return data.path(path)
    return Path(path)


def _load_mesh(path: str, args: argparse.Namespace | None = None):
    from meshmark.io import load

    limits = _limits(args) if args is not None else None
    return load(_input_path(path), limits=limits)


def _same_file(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _check_output(inp: str, out: str) -> None:
    """Refuse an output that would overwrite the input, or a mesh shipped with meshmark."""
    from meshmark import data

    dst = Path(out)
    if _same_file(_input_path(inp), dst):
        raise UsageError(f"{out}: the output would overwrite the input; choose another path")
    shipped = next((name for name in data.names() if _same_file(data.path(name), dst)), None)
    if shipped is not None:
        raise UsageError(f"{out}: the output would overwrite the shipped mesh {shipped!r}; choose another "
                         "path")


def _scheme(args: argparse.Namespace, key, *, detecting: bool = False):
    """The scheme of ``--scheme`` and ``--param``, or of the key file (a disagreeing flag is an error)."""
    from meshmark.keys import resolve_scheme

    return resolve_scheme(key, args.scheme, _parse_params(args.param), detecting=detecting,
                          given_text=_flag_text)


def _emit(args: argparse.Namespace, payload: dict, lines: list[str]) -> None:
    if getattr(args, "json", False):
        print(strict_json(payload))
    else:
        print("\n".join(lines))


def _lossy(path: str) -> bool:
    """Whether a mesh written to ``path`` loses the float64 coordinates (STL, glTF/GLB)."""
    return Path(path).name.lower().endswith((".stl", ".glb", ".gltf"))


def _save_verified(marked, path: str, verify: Callable[[Any], None], allow_lossy: bool,
                   **options: Any) -> list[str]:
    """Save ``marked`` to ``path`` once ``verify`` has accepted the mesh as the file will hold it.

    A lossless file holds the mesh bit for bit, so the mesh itself is verified, then written. A
    lossy one (``--allow-lossy``) is written to a hidden name beside ``path``, read back, verified,
    and only then renamed into place; if verification fails, nothing is left.
    """
    from meshmark.io import load, save

    if not (allow_lossy and _lossy(path)):
        verify(marked)
        return save(marked, path, allow_lossy=allow_lossy, **options)
    import secrets

    target = Path(path)
    temporary = target.with_name(f".meshmark-{secrets.token_hex(6)}-{target.name}")
    try:
        warnings = save(marked, temporary, allow_lossy=True, **options)
        try:
            verify(load(temporary))
        except MeshmarkError as exc:  # the file's own name, and what float32 did to this mesh
            import numpy as np

            rounding = float(np.abs(marked.vertices).max()) * 2.0**-24
            message = str(exc).replace(str(temporary), path).replace(temporary.name, target.name)
            raise type(exc)(f"{message} (float32 rounds this mesh's coordinates by up to {rounding:.2g}, "
                            "their size times 6e-8: write a float64 format, or move the mesh near the "
                            "origin first)") from None
        os.replace(temporary, target)
    finally:
        temporary.unlink(missing_ok=True)
    return [w.replace(str(temporary), path) for w in warnings]

def _written_lines(source: str, written: dict) -> list[str]:
    """What passed through from the input file, and what became of its normals."""
    lines = [f"kept from {source}: {'; '.join(written['kept'])}"] if written.get("kept") else []
    if written.get("unreferenced"):
        count = written["unreferenced"]
        lines.append(f"also written as read: {count:,} {'vertex' if count == 1 else 'vertices'} of {source} "
                     "that no face uses (not part of the mesh)")
    if written.get("normals") == "turned":
        lines.append(f"normals: {written['normals_turned']} turned with the surface where it moved, the "
                     "others as read (--keep-normals writes all as read)")
    elif written.get("normals") == "kept":
        lines.append("normals: written as read (--keep-normals)")
    return lines
