"""The ``meshmark`` command line: keygen, embed, detect, info, attack, schemes, attacks, drift,
operators, run, plot, config-schema.

Exit status: 0 when the command ran (whether or not a watermark was detected), 2 for
bad input or usage (one line on stderr naming the file and the problem), 1 for an
internal error (set ``MESHMARK_DEBUG=1`` to see its traceback), 130 when interrupted.

Keys can come from ``--key`` (visible in shell history and process lists),
``--key-file PATH`` (a key file made by ``meshmark keygen``, which also gives the scheme and
its parameters, or a file whose first line is the key) or the ``MESHMARK_KEY`` environment
variable, in that order of precedence.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from meshmark.errors import MeshmarkError

from .serialise import jsonable

KEY_HELP = (
    "watermark key. Prefer --key-file PATH or the MESHMARK_KEY environment variable: "
    "--key is visible in shell history and process lists"
)
KEY_FILE_HELP = (
    "a key file made by meshmark keygen (it gives the scheme and its parameters too), or a file whose "
    "first line is the key"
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


def _load_mesh(path: str, args: argparse.Namespace | None = None):
    from meshmark import data
    from meshmark.io import load

    limits = _limits(args) if args is not None else None
    if not Path(path).exists() and path in data.names():
        return data.load(path, limits=limits)
    return load(path, limits=limits)


def _check_output(inp: str, out: str) -> None:
    src, dst = Path(inp), Path(out)
    if dst.exists() and src.exists() and os.path.samefile(src, dst):
        raise UsageError(f"{out}: the output would overwrite the input; choose another path")
    if dst.resolve() == src.resolve():
        raise UsageError(f"{out}: the output would overwrite the input; choose another path")


def _scheme(args: argparse.Namespace, key, *, detecting: bool = False):
    """The scheme of ``--scheme`` and ``--param``, or of the key file (a disagreeing flag is an error)."""
    from meshmark.keys import resolve_scheme

    return resolve_scheme(key, args.scheme, _parse_params(args.param), detecting=detecting,
                          given_text=_flag_text)


def _emit(args: argparse.Namespace, payload: dict, lines: list[str]) -> None:
    if getattr(args, "json", False):
        print(json.dumps(payload, default=jsonable))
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
        verify(load(temporary))
        os.replace(temporary, target)
    finally:
        temporary.unlink(missing_ok=True)
    return [w.replace(str(temporary), path) for w in warnings]


def cmd_embed(args: argparse.Namespace) -> int:
    from meshmark.errors import EmbedVerificationError
    from meshmark.io import check_target
    from meshmark.keys import canonical_key, key_fingerprint, weak_key_warning
    from meshmark.schemes import DEFAULT_P_FA

    _check_output(args.input, args.output)
    key = _read_key(args)
    scheme = _scheme(args, key)
    weak = weak_key_warning(key)
    check_target(args.output, allow_lossy=args.allow_lossy)  # before any work
    mesh = _load_mesh(args.input, args)
    secret = canonical_key(key)
    marked, report = scheme.embed(mesh, secret)

    def verify(stored) -> None:
        try:
            scheme.verify(stored, secret, report)
        except EmbedVerificationError as exc:
            message = f"{args.output} was not written: {exc}"
            raise EmbedVerificationError(message, exc.report, exc.result) from None

    written: dict = {}
    warnings = _save_verified(marked, args.output, verify, args.allow_lossy, details=written,
                              normals="keep" if args.keep_normals else "recompute")
    if weak:
        warnings.insert(0, weak)
    info = report.to_dict()
    details = info.pop("details")
    details.pop("interval_ratios", None)
    details.pop("moved_per_pass", None)
    payload = {"output": args.output, "key_fingerprint": key_fingerprint(key), **info,
               "details": details, "warnings": warnings, "written": written}
    stored = "float32" if _lossy(args.output) else "float64"
    lines = [
        f"wrote {args.output} ({marked.n_vertices} vertices, {marked.n_faces} faces, {stored})",
        f"verified: {_verdict_text(report.score, report.threshold, True)}, detected with the same key and "
        f"settings at the default p_fa {DEFAULT_P_FA:g}",
        f"{_key_text(key)}, scheme {report.scheme}",
        f"SNR {report.snr_db:.2f} dB (eq 30)  centred SNR {report.centred_snr_db:.2f} dB",
        f"displacement rms {report.rms_displacement:.3g}  max {report.max_displacement:.3g} "
        f"(of the bbox diagonal), {report.moved_vertices} vertices moved",
        f"passes {report.iterations}  converged {report.converged}  ratio reached D_w = {report.ratio:.4f}",
        *[f"{k}: {v}" for k, v in details.items()],
        *_written_lines(args.input, written),
        *[f"warning: {w}" for w in warnings],
    ]
    _emit(args, payload, lines)
    return 0


def _written_lines(source: str, written: dict) -> list[str]:
    """What passed through from the input file, and what became of its normals."""
    lines = [f"kept from {source}: {'; '.join(written['kept'])}"] if written.get("kept") else []
    if written.get("normals") == "turned":
        lines.append(f"normals: {written['normals_turned']} turned with the surface where it moved, the "
                     "others as read (--keep-normals writes all as read)")
    elif written.get("normals") == "kept":
        lines.append("normals: written as read (--keep-normals)")
    return lines


def _verdict_text(z: float, threshold: float, detected: bool) -> str:
    """``z = 21.4 > 4.75``, with as many decimals as the comparison shown needs to be right."""
    for digits in range(1, 7):
        shown_z, shown_t = f"{z:.{digits}f}", f"{threshold:.{max(2, digits)}f}"
        if (float(shown_z) > float(shown_t)) if detected else (float(shown_z) < float(shown_t)):
            break
    return f"z = {shown_z} {'>' if detected else '≤'} {shown_t}"


def verdict(result) -> str:
    """The first line of ``meshmark detect``: ``marked: z = 21.4 > 4.75 (p ≈ 3e-101)`` or
    ``not marked: z = 0.6 ≤ 4.75``.

    Examples
    --------
    >>> from types import SimpleNamespace as R
    >>> verdict(R(score=21.43, threshold=4.7534, detected=True, p_value=3.2e-101))
    'marked: z = 21.4 > 4.75 (p ≈ 3e-101)'
    >>> verdict(R(score=0.55, threshold=4.7534, detected=False, p_value=0.29))
    'not marked: z = 0.6 ≤ 4.75'
    >>> verdict(R(score=4.751, threshold=4.7534, detected=False, p_value=1e-6))
    'not marked: z = 4.751 ≤ 4.753'
    """
    text = _verdict_text(result.score, result.threshold, result.detected)
    if not result.detected:
        return f"not marked: {text}"
    p = f"p ≈ {result.p_value:.0e}" if result.p_value > 0 else "p < 1e-300"
    return f"marked: {text} ({p})"


def _statistic_text(scheme) -> str:
    """What a detection's ratio is, in words."""
    statistic = scheme.params.get("statistic", "tail")
    if statistic == "tail":
        return "the paper's D_w" if scheme.name in ("poa", "spoa", "spoa-robust") else "the scheme's score"
    return f"statistic {statistic}: D_w less the opposite tails' share" if statistic == "tail-contrast" else \
        f"statistic {statistic}"


def cmd_detect(args: argparse.Namespace) -> int:
    from meshmark.keys import Key, canonical_key, key_fingerprint

    key = _read_key(args)
    scheme = _scheme(args, key, detecting=True)
    limits = _limits(args)
    mesh = _load_mesh(args.input, args)
    with limits.time_limit(f"detection of {args.input}"):
        result = scheme.detect(mesh, canonical_key(key), n_reference=args.n_reference, p_fa=args.p_fa)
    payload = {"input": args.input, "key_fingerprint": key_fingerprint(key), "verdict": verdict(result),
               **result.to_dict(), "scheme_params": scheme.params}
    sign = 1.0 if scheme.higher_is_marked else -1.0
    direction = "higher" if scheme.higher_is_marked else "lower"
    lines = [
        verdict(result),
        f"{args.input}: scheme {result.scheme}, {_key_text(key)}",
        f"z is the key's score against {result.n_reference} reference keys scored on this mesh; above "
        f"{result.threshold:.2f} the chance that an unmarked mesh reads so high is below p_fa "
        f"{result.p_fa:g}",
        f"ratio {result.ratio:.4f} for the key ({_statistic_text(scheme)}), "
        f"{sign * result.null_mean:.4f} ± {result.null_std:.4f} for the reference keys ({direction} is more "
        "marked)",
    ]
    if not result.detected and not (isinstance(key, Key) and key.settings):
        lines.append("note: this key records no scheme or settings; a mesh marked with others reads as not "
                     "marked: give the embedding's --scheme and --param, or use a key file from meshmark "
                     "keygen")
    _emit(args, payload, lines)
    return 0


def cmd_keygen(args: argparse.Namespace) -> int:
    from meshmark.keys import Key

    key = Key.generate(args.scheme or "spoa", **_parse_params(args.param))
    key.save(args.output)
    payload = {"output": args.output, "fingerprint": key.fingerprint, "scheme": key.scheme,
               "params": key.params, "meshmark_version": key.version, "mode": "0600"}
    lines = [
        f"wrote {args.output}: {key.describe()}",
        "mode 0600; keep it secret, and keep a copy: without it the mark cannot be checked "
        f"(meshmark embed IN OUT --key-file {args.output})",
    ]
    _emit(args, payload, lines)
    return 0


def cmd_schemes(args: argparse.Namespace) -> int:
    from meshmark.schemes import describe_scheme, scheme_names
    from meshmark.schemes.base import scheme_class

    if args.name:
        cls = scheme_class(args.name)
        payload = {"name": args.name, "summary": cls.summary(), "survives": cls.SURVIVES, "costs": cls.COSTS,
                   "parameters": [p.row() for p in cls.parameter_specs().values()]}
        _emit(args, payload, [describe_scheme(args.name)])
        return 0
    rows = []
    for name in scheme_names():
        cls = scheme_class(name)
        rows.append({"name": name, "summary": cls.summary(), "survives": cls.SURVIVES, "costs": cls.COSTS})
    width = max(len(r["name"]) for r in rows)
    lines = [f"{r['name']:<{width}}  survives {r['survives'] or '(not stated)'}; "
             f"costs {r['costs'] or '(not stated)'}" for r in rows]
    lines.append("meshmark schemes NAME lists a scheme's parameters")
    _emit(args, {"schemes": rows}, lines)
    return 0


def cmd_attacks(args: argparse.Namespace) -> int:
    import attacks

    if args.name:
        info = attacks.attack_info(args.name)
        payload = {"name": info.name, "summary": info.summary, "level": info.valid_levels_text(),
                   "levels": list(info.levels), "randomised": info.randomised,
                   "keeps_vertex_order": info.keeps_vertex_order,
                   "parameters": [p.row() for p in info.specs.values()]}
        _emit(args, payload, [info.describe()])
        return 0
    infos = [attacks.attack_info(name) for name in attacks.attack_names()]
    rows = [{"name": i.name, "summary": i.summary, "level": i.valid_levels_text()} for i in infos]
    width = max(len(r["name"]) for r in rows)
    lines = [f"{r['name']:<{width}}  {r['summary']} Level: {r['level']}." for r in rows]
    lines.append("meshmark attacks NAME lists an attack's level and parameters; chain them with "
                 "meshmark attack IN OUT --attack NAME:LEVEL --attack ...")
    _emit(args, {"attacks": rows}, lines)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from scipy.sparse.csgraph import connected_components

    from meshmark.frame import canonical_frame
    from meshmark.geometry import edge_face_counts, vertex_adjacency

    mesh = _load_mesh(args.input, args)
    V, F = mesh.vertices, mesh.faces
    counts = edge_face_counts(F, mesh.n_vertices)
    adjacency = vertex_adjacency(F, mesh.n_vertices)
    n_comp, _ = connected_components(adjacency, directed=False)
    isolated = int(np.sum(np.diff(adjacency.indptr) == 0))
    payload: dict[str, Any] = {
        "input": args.input,
        "vertices": mesh.n_vertices,
        "faces": mesh.n_faces,
        "bbox_min": V.min(axis=0).tolist(),
        "bbox_max": V.max(axis=0).tolist(),
        "bbox_diagonal": float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))),
        "boundary_edges": int(np.sum(counts == 1)),
        "nonmanifold_edges": int(np.sum(counts > 2)),
        "watertight": bool(counts.size and np.all(counts == 2)),
        "components": int(n_comp - isolated),
        "isolated_vertices": isolated,
        "notes": list(mesh.notes),
    }
    for kind in ("vertex", "area"):
        try:
            frame = canonical_frame(V, F, kind=kind, min_eigengap=0.0, name=mesh.name)
            payload[f"frame_{kind}"] = {
                "centre": frame.centre.tolist(),
                "eigenvalues": frame.eigenvalues.tolist(),
                "eigengap": frame.eigengap,
                "principal_axis": frame.principal_axis.tolist(),
            }
        except MeshmarkError as exc:
            payload[f"frame_{kind}"] = {"error": str(exc)}
    lines = [f"{k}: {v}" for k, v in payload.items()]
    _emit(args, payload, lines)
    return 0


def _levels(text: str) -> list[float]:
    try:
        levels = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--levels {text!r}: give comma-separated numbers, e.g. 0.1,0.3,0.5") from None
    if not levels or not all(0.0 <= x < 1.0 for x in levels):
        raise UsageError(f"--levels {text!r}: decimation levels are shares of vertices removed, in [0, 1)")
    return levels


def cmd_drift(args: argparse.Namespace) -> int:
    from experiments.drift import drift_markdown, frame_drift

    levels = _levels(args.levels)
    kinds = [k.strip() for k in args.frames.split(",") if k.strip()]
    tables = []
    for name in args.meshes:
        mesh = _load_mesh(name, args)
        tables.append(frame_drift(mesh, levels, kinds, seed=args.seed, label=name))
    import pandas as pd

    table = pd.concat(tables, ignore_index=True)
    if args.csv:
        from experiments.runner import write_atomic

        write_atomic(table, Path(args.csv), csv=True)
    payload = {"rows": table.to_dict(orient="records")}
    _emit(args, payload, [drift_markdown(table)])
    return 0


def _attack_steps(args: argparse.Namespace, params: dict[str, Any]) -> list[Any]:
    """The chain of ``--attack NAME[:LEVEL]`` (``--level`` for a single attack given without one)."""
    import attacks

    if args.level is not None and len(args.attack) != 1:
        raise UsageError("--level applies to a single --attack; give each attack of a chain its level as "
                         "--attack NAME:LEVEL")
    steps: list[Any] = []
    for spec in args.attack:
        name, level = attacks.parse_attack_spec(spec)
        if args.level is not None:
            _, given = attacks.parse_attack_spec(f"{name}:{args.level}")
            if ":" in spec and given != level:
                raise UsageError(f"--attack {spec} gives level {level} and --level gives {args.level}; give "
                                 f"the level once (--attack {name}:{args.level}, or --attack {name} --level "
                                 f"{args.level})")
            level = given
        steps.append((name, level))
    if params:
        if len(steps) != 1:
            raise UsageError("--param applies to a single --attack; give one attack or no params")
        steps = [(steps[0][0], steps[0][1], params)]
    return steps


def cmd_attack(args: argparse.Namespace) -> int:
    import attacks
    from meshmark.io import check_target, save

    _check_output(args.input, args.output)
    steps = _attack_steps(args, _parse_params(args.param))
    check_target(args.output, allow_lossy=args.allow_lossy)  # before any work
    mesh = _load_mesh(args.input, args)
    out, facts = attacks.apply_chain(mesh, steps, seed=args.seed)
    written: dict = {}
    warnings = save(out, args.output, allow_lossy=args.allow_lossy, details=written)
    payload = {"output": args.output, "facts": facts, "warnings": warnings, "written": written}
    lines = [f"wrote {args.output} ({out.n_vertices} vertices, {out.n_faces} faces)",
             *_written_lines(args.input, written)]
    for f in facts:
        lines.append("  " + ", ".join(f"{k}={v}" for k, v in f.items() if not isinstance(v, dict)))
    lines += [f"warning: {w}" for w in warnings]
    _emit(args, payload, lines)
    return 0


def cmd_operators(args: argparse.Namespace) -> int:
    from experiments.operators import operator_table, to_markdown
    from experiments.runner import _write_text_atomic, write_atomic

    table = operator_table(args.meshes, args.operators.split(","), keys=args.keys)
    markdown = to_markdown(table)
    if args.linearisation:
        from experiments.operators import linearisation_markdown, linearisation_table

        markdown += "\n" + linearisation_markdown(linearisation_table(args.meshes, keys=args.keys))
    if args.survivors:
        from experiments.operators import survivor_markdown, survivor_table

        markdown += "\n" + survivor_markdown(survivor_table(args.meshes))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(table, out / "table.csv", csv=True)
        _write_text_atomic(markdown, out / "table.md")
    _emit(args, {"rows": table.to_dict(orient="records")}, [markdown.rstrip()])
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from experiments.runner import RunInterrupted, run

    try:
        run(
            args.config, keys=args.keys, workers=args.workers, executor=args.executor,
            address=args.address, out_dir=args.out, figures=not args.no_figures,
        )
    except RunInterrupted as exc:  # Ctrl-C: every finished task is saved
        command = shlex.join(["meshmark", *args.argv])
        print(f"meshmark: interrupted: {exc}; the same command resumes where this run stopped: {command}",
              file=sys.stderr)
        return 130
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from experiments.plots import parse_formats, redraw

    formats = parse_formats(args.format)
    for path in redraw(args.results_dir, formats=formats, composite=args.composite):
        print(f"wrote {path}")
    return 0


def cmd_config_schema(args: argparse.Namespace) -> int:
    from experiments.config import config_schema

    print(json.dumps(config_schema(), indent=2, ensure_ascii=False))
    return 0


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose epilog may be a callable, called only when the help is shown (it
    reads the scheme and attack registries)."""

    def format_help(self) -> str:
        if callable(self.epilog):
            self.epilog = self.epilog()
        return super().format_help()


def _wrap(text: str, indent: str = "  ") -> str:
    return textwrap.fill(text, width=100, initial_indent=indent, subsequent_indent=indent + "    ",
                         break_on_hyphens=False, break_long_words=False)


def _default_text(spec) -> str:
    """``name=default`` as typed on the command line, or ``name (how the default is chosen)``."""
    from meshmark.params import show

    if spec.default_text:
        return f"{spec.name} ({spec.default_text})"
    return f"{spec.name}={show(spec.default).strip(chr(39))}"


def schemes_epilog() -> str:
    """Help text: every scheme and its parameters, and the ``--param`` syntax."""
    from meshmark.params import SYNTAX
    from meshmark.schemes import scheme_names
    from meshmark.schemes.base import scheme_class

    lines = ["schemes and their parameters (meshmark schemes NAME: type, unit, valid values, default and "
             "meaning of each):"]
    for name in scheme_names():
        specs = scheme_class(name).parameter_specs().values()
        lines.append(_wrap(f"{name}: " + ", ".join(_default_text(p) for p in specs)))
    lines += ["", _wrap(f"--param: {SYNTAX}.", ""), "",
              _wrap("keys: --key-file KEYFILE (made by meshmark keygen) gives the scheme and its parameters; "
                    "a --scheme or --param that disagrees with it is an error. --key-file with a one-line "
                    "key, MESHMARK_KEY or --key give the key alone (the scheme is then --scheme, default "
                    "spoa).", "")]
    return "\n".join(lines)


def attacks_epilog() -> str:
    """Help text: every attack, its level and its parameters."""
    import attacks
    from meshmark.params import SYNTAX

    lines = ["attacks (meshmark attacks NAME explains the level and each parameter):"]
    for name in attacks.attack_names():
        info = attacks.attack_info(name)
        params = ", ".join(_default_text(p) for p in info.specs.values()) or "no parameters"
        lines.append(_wrap(f"{name}: level {info.valid_levels_text()}; {params}"))
    lines += ["", _wrap(f"--param: {SYNTAX}.", "")]
    return "\n".join(lines)


def main_epilog() -> str:
    import attacks
    from meshmark.schemes import scheme_names

    return "\n".join([
        _wrap(f"schemes: {', '.join(scheme_names())} (meshmark schemes [NAME])", ""),
        _wrap(f"attacks: {', '.join(attacks.attack_names())} (meshmark attacks [NAME])", ""),
        _wrap("keys: meshmark keygen KEYFILE --scheme NAME makes a key file; embed and detect with "
              "--key-file KEYFILE then need no scheme flag.", ""),
    ])


def build_parser() -> argparse.ArgumentParser:
    raw = argparse.RawDescriptionHelpFormatter
    parser = _Parser(
        prog="meshmark",
        description="Blind robust watermarking of 3D triangle meshes (POA/SPOA, Zafeiriou et al. 2005).",
        epilog=main_epilog, formatter_class=raw,
    )
    from meshmark import __version__

    parser.add_argument("--version", action="version", version=f"meshmark {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def limit_args(p):
        p.add_argument("--max-vertices", type=int, help="largest vertex count accepted "
                       "(default from MESHMARK_MAX_VERTICES, else 50,000,000)")
        p.add_argument("--max-faces", type=int, help="largest face count accepted "
                       "(default from MESHMARK_MAX_FACES, else 100,000,000)")
        p.add_argument("--max-bytes", type=int, help="largest file accepted, bytes "
                       "(default from MESHMARK_MAX_BYTES, else 4 GiB)")

    def param_arg(p, what):
        p.add_argument("--param", action="append", metavar="NAME=VALUE",
                       help=f"{what} parameter, repeatable (e.g. t_deg=1.4, operator_params.k=8, "
                       "thresholds=0.2,0.3); see below")

    def settings_args(p, default: str):
        p.add_argument("--scheme", help=f"registered scheme (default: {default}); see below")
        param_arg(p, "scheme")
        p.add_argument("--json", action="store_true", help="print one JSON object")

    def output_args(p, verified: bool = False):
        checked = "; the mark is verified in the mesh as that file holds it" if verified else ""
        p.add_argument("--allow-lossy", action="store_true", help="allow an output format that stores "
                       f"float32 positions (STL, glTF/GLB), which may lose the watermark{checked}")

    def scheme_args(p):
        settings_args(p, "the key file's, else spoa")
        p.add_argument("--key", help=KEY_HELP)
        p.add_argument("--key-file", help=KEY_FILE_HELP)

    p = sub.add_parser("keygen", help="make a key file: a random secret with its scheme and parameters",
                       description=KEYGEN_DESCRIPTION, epilog=schemes_epilog, formatter_class=raw)
    p.add_argument("output")
    settings_args(p, "spoa")
    p.set_defaults(func=cmd_keygen)

    p = sub.add_parser("embed", help="watermark a mesh", description=EMBED_DESCRIPTION, epilog=schemes_epilog,
                       formatter_class=raw)
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--keep-normals", action="store_true",
                   help="write the input's normals as read (default: turned with the surface where it moved)")
    output_args(p, verified=True)
    scheme_args(p)
    limit_args(p)
    p.set_defaults(func=cmd_embed)

    p = sub.add_parser("detect", help="blind detection with a calibrated decision",
                       description="Detect the key's mark in INPUT. The first line is the verdict; --json "
                       "prints every field.", epilog=schemes_epilog, formatter_class=raw)
    p.add_argument("input")
    scheme_args(p)
    p.add_argument("--n-reference", type=int, default=256, help="reference keys for the null (default 256)")
    p.add_argument("--p-fa", type=float, default=1e-6, help="false-alarm rate of the decision (default 1e-6)")
    p.add_argument("--detect-seconds", type=float, help="time limit of the detection "
                   "(default from MESHMARK_DETECT_SECONDS, else 600; 0 = none)")
    limit_args(p)
    p.set_defaults(func=cmd_detect)

    p = sub.add_parser("info", help="counts, bounding box, manifoldness, frame eigenvalues")
    p.add_argument("input")
    p.add_argument("--json", action="store_true")
    limit_args(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("attack", help="apply an attack or a chain of attacks", epilog=attacks_epilog,
                       formatter_class=raw)
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--attack", action="append", required=True, metavar="NAME[:LEVEL]",
                   help="attack name, optionally with its level; repeat for a chain")
    p.add_argument("--level", help="level of a single --attack given without one")
    p.add_argument("--seed", type=int, default=0)
    param_arg(p, "attack")
    p.add_argument("--json", action="store_true")
    output_args(p)
    limit_args(p)
    p.set_defaults(func=cmd_attack)

    p = sub.add_parser("schemes", help="the schemes: what each survives and costs; NAME: its parameters",
                       epilog=schemes_epilog, formatter_class=raw)
    p.add_argument("name", nargs="?", help="a scheme: list its parameters (type, unit, valid values, "
                   "default, meaning)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_schemes)

    p = sub.add_parser("attacks", help="the attacks and their levels; NAME: its level and parameters",
                       epilog=attacks_epilog, formatter_class=raw)
    p.add_argument("name", nargs="?", help="an attack: its level and parameters")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_attacks)

    p = sub.add_parser("drift", help="how far each frame's principal axis and centre move under decimation",
                       description="Angle between the principal axes of each mesh and of the mesh decimated, "
                       "and the centre's shift (share of the bounding-box diagonal), per frame kind.")
    p.add_argument("meshes", nargs="*", default=["bunny", "foot", "dino", "horse"],
                   help="mesh files or shipped names (default: bunny foot dino horse)")
    p.add_argument("--levels", default="0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9",
                   help="shares of vertices removed, comma-separated (default 0.1 to 0.9)")
    p.add_argument("--frames", default="vertex,area,volume", help="frame kinds (default vertex,area,volume)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--csv", help="also write the table as CSV to this path")
    p.add_argument("--json", action="store_true")
    limit_args(p)
    p.set_defaults(func=cmd_drift)

    p = sub.add_parser("operators", help="how each neighbourhood operator reads a mesh: d_r balance, SNR",
                       description="Per mesh and operator: the share of d_r > 0, mean/rms, rms against "
                       "eq 11, excess kurtosis, fallbacks, and the SNR (eq 30) of spoa embedded with it.")
    p.add_argument("meshes", nargs="*", default=["foot", "bunny", "horse", "dino", "bunny-small", "spot"],
                   help="mesh files or shipped names (default: the shipped meshes but the sphere)")
    p.add_argument("--operators", default="mean,bezier,bezier:control-points,quadric",
                   help="operators, comma-separated; NAME:FIT picks bezier's fit (default: eq 11, 14, 15)")
    p.add_argument("--keys", type=int, default=4, help="keys embedded per mesh and operator for the SNR")
    p.add_argument("--linearisation", action="store_true",
                   help="also measure how the embedding's fixed eq 14 weights stand for the exact patch")
    p.add_argument("--survivors", action="store_true",
                   help="also measure how the d_r of surviving vertices changes under decimation")
    p.add_argument("--out", help="also write table.md and table.csv to this directory")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_operators)

    p = sub.add_parser("run", help="run a key-sweep experiment from a YAML config")
    p.add_argument("config")
    p.add_argument("--keys", type=int, help="override the number of correct and wrong keys")
    p.add_argument("--workers", type=int, help="worker processes")
    p.add_argument("--executor", choices=["serial", "local", "dask"], help="override the executor")
    p.add_argument("--address", help="dask scheduler address (with --executor dask)")
    p.add_argument("--out", help="results directory (default results/<name>/)")
    p.add_argument("--no-figures", action="store_true", help="write the tables but draw no figures "
                   "(meshmark plot draws them later)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("plot", help="redraw the figures of a finished run")
    p.add_argument("results_dir")
    p.add_argument("--format", default="pdf,png", help="file formats, comma-separated: pdf, png, svg "
                   "(default pdf,png)")
    p.add_argument("--composite", action="store_true",
                   help="also draw each ROC's D_w and z-score panels side by side in one figure")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("config-schema", help="print the JSON schema of the YAML config (for editors)")
    p.set_defaults(func=cmd_config_schema)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return int(args.func(args) or 0)
    except MeshmarkError as exc:
        print(f"meshmark: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # an optional extra is not installed
        from meshmark.errors import missing_extra

        print(f"meshmark: error: {missing_extra(exc.name or 'a package', f'meshmark {args.command}')}",
              file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of the output (e.g. head) has gone: nothing more to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        where = exc.filename or "meshmark"
        print(f"meshmark: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("meshmark: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the CLI promises no traceback
        if os.environ.get("MESHMARK_DEBUG"):
            raise
        print(
            f"meshmark: internal error: {exc.__class__.__name__}: {exc} "
            "(set MESHMARK_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
