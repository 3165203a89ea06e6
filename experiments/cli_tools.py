"""The ``meshmark`` commands that inspect and experiment: schemes, attacks, info, drift, attack,
operators, run, plot, config-schema."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from meshmark.errors import MeshmarkError

from .cli_common import UsageError, _check_output, _emit, _load_mesh, _parse_params, _written_lines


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
        "nonmanifold_edges": int(np.sum(counts > 2)),  # duplicate faces count here too: see below
        "duplicate_faces": int(F.shape[0] - np.unique(np.sort(F, axis=1), axis=0).shape[0]) if F.size else 0,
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
    _emit(args, payload, _info_lines(payload))
    return 0


def _info_lines(payload: dict[str, Any]) -> list[str]:
    """``meshmark info`` for a reader: numbers to 6 significant digits, yes/no, one frame a line."""
    def text(value: Any) -> str:
        if isinstance(value, bool):
            return "yes" if value else "no"
        if isinstance(value, float):
            return f"{value:.6g}"
        if isinstance(value, list):
            return "(" + ", ".join(text(v) for v in value) + ")" if value else "none"
        return str(value)

    lines = []
    for name, value in payload.items():
        if name.startswith("frame_"):
            if "error" in value:
                lines.append(f"{name.replace('_', ' ')}: {value['error']}")
            else:
                lines.append(f"{name.replace('_', ' ')}: centre {text(value['centre'])}, principal axis "
                             f"{text(value['principal_axis'])}, eigenvalues {text(value['eigenvalues'])}, "
                             f"eigengap {text(value['eigengap'])}")
        elif name == "notes":
            lines.append(f"notes: {'; '.join(value) if value else 'none'}")
        else:
            lines.append(f"{name.replace('_', ' ')}: {text(value)}")
    return lines


def _levels(text: str) -> list[float]:
    try:
        levels = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--levels {text!r}: give comma-separated numbers, e.g. 0.1,0.3,0.5") from None
    if not levels or not all(0.0 <= x <= 0.9 for x in levels):
        raise UsageError(f"--levels {text!r}: decimation levels are shares of vertices removed, 0 to 0.9")
    return list(dict.fromkeys(levels))  # a level given twice is measured once


def cmd_drift(args: argparse.Namespace) -> int:
    from experiments.drift import drift_markdown, frame_drift

    levels = _levels(args.levels)
    kinds = list(dict.fromkeys(k.strip() for k in args.frames.split(",") if k.strip()))
    tables = []
    for name in args.meshes:
        mesh = _load_mesh(name, args)
        tables.append(frame_drift(mesh, levels, kinds, seed=args.seed, label=name))
    import pandas as pd

    table = pd.concat(tables, ignore_index=True)
    if args.csv:
        from experiments.store import write_atomic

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
        if args.level is not None and ":" not in spec:
            spec = f"{spec}:{args.level}"  # --attack NAME --level L is NAME:L
        name, level = attacks.parse_attack_spec(spec)
        if args.level is not None:
            _, given = attacks.parse_attack_spec(f"{name}:{args.level}")
            if given != level:
                raise UsageError(f"--attack {spec} gives level {level} and --level gives {args.level}; give "
                                 f"the level once (--attack {name}:{args.level}, or --attack {name} --level "
                                 f"{args.level})")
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
    if mesh.source is not None and mesh.source.kept and out.source is None:
        warnings.append(f"the attack changed the vertices or faces, so only positions and triangles are "
                        f"written, not: {'; '.join(mesh.source.kept)}")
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
    from experiments.store import write_atomic, write_text_atomic

    if args.keys < 1:
        raise UsageError(f"--keys {args.keys}: give at least 1 key per mesh and operator")
    operators = list(dict.fromkeys(o.strip() for o in args.operators.split(",") if o.strip()))
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise UsageError(f"--out {args.out}: is a file; give a directory")
    table = operator_table(args.meshes, operators, keys=args.keys)
    markdown = to_markdown(table)
    more = {}  # the other tables, each to its own CSV
    if args.linearisation:
        from experiments.operators import linearisation_markdown, linearisation_table

        more["linearisation"] = linearisation_table(args.meshes, keys=args.keys)
        markdown += "\n" + linearisation_markdown(more["linearisation"])
    if args.survivors:
        from experiments.operators import survivor_markdown, survivor_table

        more["survivors"] = survivor_table(args.meshes)
        markdown += "\n" + survivor_markdown(more["survivors"])
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(table, out / "table.csv", csv=True)
        for name, extra in more.items():
            write_atomic(extra, out / f"{name}.csv", csv=True)
        write_text_atomic(markdown, out / "table.md")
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


