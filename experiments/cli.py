"""The ``meshmark`` command line: embed, detect, info, attack, drift, operators, run, plot,
config-schema.

Exit status: 0 when the command ran (whether or not a watermark was detected), 2 for
bad input or usage (one line on stderr naming the file and the problem), 1 for an
internal error (set ``MESHMARK_DEBUG=1`` to see its traceback).

Keys can come from ``--key`` (visible in shell history and process lists),
``--key-file PATH`` (first line of the file) or the ``MESHMARK_KEY`` environment
variable, in that order of precedence.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from meshmark.errors import MeshmarkError

from .serialise import jsonable

KEY_HELP = (
    "watermark key. Prefer --key-file PATH or the MESHMARK_KEY environment variable: "
    "--key is visible in shell history and process lists"
)


class UsageError(MeshmarkError):
    """Bad command-line usage."""


def _parse_params(items: list[str] | None) -> dict[str, Any]:
    """``name=value`` pairs; values are read as YAML scalars (1.4, true, mean)."""
    import yaml

    params: dict[str, Any] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"--param {item!r} is not name=value (e.g. --param t_deg=1.4)")
        try:
            params[name.strip()] = yaml.safe_load(text) if text.strip() else ""
        except yaml.YAMLError:
            params[name.strip()] = text
    return params


def _read_key(args: argparse.Namespace) -> str:
    if getattr(args, "key", None):
        return args.key
    if getattr(args, "key_file", None):
        path = Path(args.key_file)
        try:
            text = path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise UsageError(f"{path}: cannot read the key file ({exc.__class__.__name__})") from None
        if not text or not text[0].strip():
            raise UsageError(f"{path}: the key file is empty; put the key on its first line")
        return text[0].strip()
    env = os.environ.get("MESHMARK_KEY")
    if env:
        return env
    raise UsageError("no key given: use --key-file PATH, the MESHMARK_KEY variable, or --key KEY")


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


def _scheme(args: argparse.Namespace):
    from meshmark.schemes import get_scheme

    return get_scheme(args.scheme, **_parse_params(args.param))


def _emit(args: argparse.Namespace, payload: dict, lines: list[str]) -> None:
    if getattr(args, "json", False):
        print(json.dumps(payload, default=jsonable))
    else:
        print("\n".join(lines))


def cmd_embed(args: argparse.Namespace) -> int:
    from meshmark.io import save

    _check_output(args.input, args.output)
    from meshmark.keys import weak_key_warning

    scheme = _scheme(args)
    key = _read_key(args)
    weak = weak_key_warning(key)
    mesh = _load_mesh(args.input, args)
    marked, report = scheme.embed(mesh, key)
    written: dict = {}
    warnings = save(marked, args.output, allow_lossy=args.allow_lossy, details=written,
                    normals="keep" if args.keep_normals else "recompute")
    if weak:
        warnings.insert(0, weak)
    info = report.to_dict()
    details = info.pop("details")
    details.pop("interval_ratios", None)
    details.pop("moved_per_pass", None)
    payload = {"output": args.output, **info, "details": details, "warnings": warnings, "written": written}
    lines = [
        f"wrote {args.output} ({marked.n_vertices} vertices, {marked.n_faces} faces, float64)",
        f"scheme {report.scheme}  SNR {report.snr_db:.2f} dB (eq 30)  "
        f"centred SNR {report.centred_snr_db:.2f} dB",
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


def cmd_detect(args: argparse.Namespace) -> int:
    scheme = _scheme(args)
    key = _read_key(args)
    limits = _limits(args)
    mesh = _load_mesh(args.input, args)
    with limits.time_limit(f"detection of {args.input}"):
        result = scheme.detect(mesh, key, n_reference=args.n_reference, p_fa=args.p_fa)
    payload = result.to_dict()
    payload["input"] = args.input
    verdict = "DETECTED" if result.detected else "not detected"
    lines = [
        f"{args.input}: watermark {verdict} ({result.scheme})",
        f"score {result.score:.3f} (z against {result.n_reference} reference keys)  "
        f"threshold {result.threshold:.3f} (p_fa {result.p_fa:g})  p-value {result.p_value:.3g}",
        f"paper ratio D_w {result.ratio:.4f}  reference keys {result.null_mean:+.4f} "
        f"± {result.null_std:.4f} (oriented)  axis {result.orientation}",
    ]
    _emit(args, payload, lines)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from scipy.sparse.csgraph import connected_components

    from meshmark.frame import canonical_frame
    from meshmark.geometry import vertex_adjacency

    mesh = _load_mesh(args.input, args)
    V, F = mesh.vertices, mesh.faces
    edges = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1) if F.size else np.zeros((0, 2))
    _, counts = np.unique(edges, axis=0, return_counts=True) if F.size else (None, np.zeros(0))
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


def cmd_attack(args: argparse.Namespace) -> int:
    import attacks
    from meshmark.io import save

    _check_output(args.input, args.output)
    params = _parse_params(args.param)
    steps: list[Any] = []
    for spec in args.attack:
        if ":" in spec:
            steps.append(attacks.parse_attack_spec(spec))
        elif args.level is not None:
            steps.append(attacks.parse_attack_spec(f"{spec}:{args.level}"))
        else:
            steps.append(attacks.parse_attack_spec(spec))
    if params:
        if len(steps) != 1:
            raise UsageError("--param applies to a single --attack; give one attack or no params")
        steps = [(steps[0][0], steps[0][1], params)]
    mesh = _load_mesh(args.input, args)
    out, facts = attacks.apply_chain(mesh, steps, seed=args.seed)
    written: dict = {}
    warnings = save(out, args.output, allow_lossy=args.allow_lossy, details=written)
    payload = {"output": args.output, "facts": facts, "warnings": warnings, "written": written}
    lines = [f"wrote {args.output} ({out.n_vertices} vertices, {out.n_faces} faces)",
             *_written_lines(args.input, written)]
    for f in facts:
        lines.append("  " + ", ".join(f"{k}={v}" for k, v in f.items() if not isinstance(v, dict)))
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
    from experiments.runner import run

    run(
        args.config, keys=args.keys, workers=args.workers, executor=args.executor,
        address=args.address, out_dir=args.out, figures=not args.no_figures,
    )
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="meshmark",
        description="Blind robust watermarking of 3D triangle meshes (POA/SPOA, Zafeiriou et al. 2005).",
        epilog="Keys: --key-file PATH or MESHMARK_KEY keep the key out of shell history.",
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

    def scheme_args(p):
        p.add_argument("--scheme", default="spoa", help="registered scheme (spoa, poa, ...)")
        p.add_argument("--key", help=KEY_HELP)
        p.add_argument("--key-file", help="read the key from the first line of this file")
        p.add_argument("--param", action="append", metavar="NAME=VALUE",
                       help="scheme parameter, repeatable (e.g. t_deg=1.4, b=0.6, operator=mean)")
        p.add_argument("--json", action="store_true", help="print one JSON object")

    def output_args(p):
        p.add_argument("--allow-lossy", action="store_true", help="allow an output format that stores "
                       "float32 positions (STL, glTF/GLB), which may lose the watermark")

    p = sub.add_parser("embed", help="watermark a mesh", description="Watermark INPUT into OUTPUT (float64). "
                       "Written in the input's format, OUTPUT is the input file with only the positions "
                       "changed (texture coordinates, materials, colours, properties, polygons as given).")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--keep-normals", action="store_true",
                   help="write the input's normals as read (default: turned with the surface where it moved)")
    output_args(p)
    scheme_args(p)
    limit_args(p)
    p.set_defaults(func=cmd_embed)

    p = sub.add_parser("detect", help="blind detection with a calibrated decision")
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

    p = sub.add_parser("attack", help="apply an attack or a chain of attacks")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--attack", action="append", required=True, metavar="NAME[:LEVEL]",
                   help="attack name, optionally with its level; repeat for a chain")
    p.add_argument("--level", help="level of a single --attack given without one")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", action="append", metavar="NAME=VALUE")
    p.add_argument("--json", action="store_true")
    output_args(p)
    limit_args(p)
    p.set_defaults(func=cmd_attack)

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
