"""The ``meshmark`` command line: keygen, embed, detect, info, attack, schemes, attacks, drift,
operators, run, plot, config-schema.

Exit status: 0 when the command ran (whether or not a watermark was detected), 2 for
bad input or usage (one line on stderr naming the file and the problem), 1 for an
internal error (set ``MESHMARK_DEBUG=1`` to see its traceback), 130 when interrupted.

Keys can come from ``--key`` (visible in shell history and process lists),
``--key-file PATH`` (a key file made by ``meshmark keygen``, which also gives the scheme and
its parameters, or a file whose one line is the key), one of the two, or else the
``MESHMARK_KEY`` environment variable.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap

from meshmark.errors import MeshmarkError

from .cli_common import (
    EMBED_DESCRIPTION,
    KEY_FILE_HELP,
    KEY_HELP,
    KEYGEN_DESCRIPTION,
    _check_output,
    _emit,
    _key_text,
    _limits,
    _load_mesh,
    _lossy,
    _parse_params,
    _read_key,
    _save_verified,
    _scheme,
    _setting_flags,
    _written_lines,
)
from .cli_tools import (
    cmd_attack,
    cmd_attacks,
    cmd_config_schema,
    cmd_drift,
    cmd_info,
    cmd_operators,
    cmd_plot,
    cmd_run,
    cmd_schemes,
)


def cmd_embed(args: argparse.Namespace) -> int:
    from meshmark.errors import DegenerateFrameError, EmbedVerificationError, InsufficientVerticesError
    from meshmark.io import check_target
    from meshmark.keys import Key, canonical_key, key_fingerprint, weak_key_warning
    from meshmark.schemes import DEFAULT_P_FA
    from meshmark.search import plain_key_note

    _check_output(args.input, args.output)
    key = _read_key(args)
    scheme = _scheme(args, key)
    weak = weak_key_warning(key)
    check_target(args.output, allow_lossy=args.allow_lossy)  # before any work
    mesh = _load_mesh(args.input, args)
    secret = canonical_key(key)
    # a key file fixes the parameters that the advice of these errors names
    hint = (f" (the key file sets the parameters: give new ones to meshmark keygen NEWKEY --scheme "
            f"{scheme.name} --param NAME=VALUE)") if isinstance(key, Key) and key.settings else ""
    try:
        marked, report = scheme.embed(mesh, secret)
    except (DegenerateFrameError, InsufficientVerticesError) as exc:
        if not hint:
            raise
        raise type(exc)(f"{exc}{hint}") from None

    def verify(stored) -> None:
        try:
            scheme.verify(stored, secret, report, allow_weak=args.allow_weak)
        except EmbedVerificationError as exc:
            message = f"{args.output} was not written: {exc}{hint}"
            raise EmbedVerificationError(message, exc.report, exc.result) from None

    written: dict = {}
    warnings = _save_verified(marked, args.output, verify, args.allow_lossy, details=written,
                              normals="keep" if args.keep_normals else "recompute")
    if weak:
        warnings.insert(0, weak)

    def given(name, value):  # as flags the command line reads back
        return " ".join(_setting_flags(name, value))

    note = plain_key_note(key, scheme, given, separator=" ", keeping=(
        "a key file that records them: meshmark keygen KEYFILE {given}, then embed with --key-file KEYFILE"))
    info = report.to_dict()
    details = info.pop("details")
    details.pop("interval_ratios", None)
    details.pop("moved_per_pass", None)
    payload = {"output": args.output, "key_fingerprint": key_fingerprint(key), **info,
               "details": details, "warnings": warnings, "written": written, "note": note}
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
        *([f"note: {note}"] if note else []),
    ]
    _emit(args, payload, lines)
    return 0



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
    from meshmark.search import SEARCHED_SCHEMES, detect_any, reads_every_scheme

    key = _read_key(args)
    search = reads_every_scheme(key, args.scheme, args.param)  # a plain key, no --scheme or --param
    scheme = None if search else _scheme(args, key, detecting=True)
    limits = _limits(args)
    mesh = _load_mesh(args.input, args)
    with limits.time_limit(f"detection of {args.input}"):
        if search:
            from meshmark import get_scheme

            result = detect_any(mesh, canonical_key(key), n_reference=args.n_reference, p_fa=args.p_fa)
            scheme = get_scheme(result.scheme)
        else:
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
    if search:
        lines.append(f"the key records no scheme: {', '.join(SEARCHED_SCHEMES)} are tried in turn at their "
                     f"defaults, each at p_fa/{len(SEARCHED_SCHEMES)}, so that p_fa {result.p_fa:g} bounds "
                     f"the whole search; read: {', '.join(result.details['searched'])}")
    if not result.detected and not (isinstance(key, Key) and key.settings):
        what = ("a mesh marked with other parameters than a scheme's defaults" if search else
                "this key records no scheme or settings; a mesh marked with others")
        lines.append(f"note: {what} reads as not marked: give the embedding's --scheme and --param, or use a "
                     "key file from meshmark keygen")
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



class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose epilog may be a callable, called only when the help is shown (it
    reads the scheme and attack registries)."""

    def format_help(self) -> str:
        if callable(self.epilog):
            self.epilog = self.epilog()
        return super().format_help()

    def error(self, message: str):
        """One line on stderr (not argparse's usage block), with the nearest valid name, and exit 2."""
        command = self.prog.removeprefix("meshmark").strip()
        where = f"{command}: " if command else ""
        self.exit(2, f"meshmark: error: {where}{_with_suggestion(self, message)}; see {self.prog} --help\n")


def _with_suggestion(parser: argparse.ArgumentParser, message: str) -> str:
    """argparse's ``message``, with "did you mean" for an unknown command or option."""
    import difflib
    import re

    from meshmark.params import did_you_mean

    choice = re.match(r"argument command: invalid choice: '([^']*)'", message)
    if choice:
        commands = list(_subcommands(parser))
        near = difflib.get_close_matches(choice.group(1), commands, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        return f"unknown command {choice.group(1)!r}{hint}; choose one of {', '.join(commands)}"
    unknown = re.match(r"unrecognized arguments: (.*)", message)
    if unknown:
        words = unknown.group(1).split()
        options = [o for o in parser._option_string_actions if o.startswith("--")]
        hints = []
        for word in words:
            hint = did_you_mean(word.split("=")[0], options) if word.startswith("-") else ""
            if not hint and word.endswith(".key") and "--key-file" in options:
                hint = f" (did you mean --key-file {word}?)"
            hints.append(word + hint)
        noun = "argument" if len(words) == 1 else "arguments"
        return f"unrecognized {noun}: {', '.join(hints)}"
    return message


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The sub-command parsers of ``parser`` by name (empty for a sub-command's own parser)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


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

    def param_arg(p, what, examples="t_deg=1.4, operator_params.k=8, thresholds=0.2,0.3"):
        p.add_argument("--param", action="append", metavar="NAME=VALUE",
                       help=f"{what} parameter, repeatable (e.g. {examples}); see below")

    def settings_args(p, default: str):
        p.add_argument("--scheme", help=f"registered scheme (default: {default}); see below")
        param_arg(p, "scheme")
        p.add_argument("--json", action="store_true", help="print one JSON object")

    def output_args(p, verified: bool = False):
        checked = "; the mark is verified in the mesh as that file holds it" if verified else ""
        p.add_argument("--allow-lossy", action="store_true", help="allow an output format that stores "
                       f"float32 positions (STL, glTF/GLB), which may lose the watermark{checked}")

    def scheme_args(p, default: str = "the key file's, else spoa"):
        settings_args(p, default)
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
    p.add_argument("--allow-weak", action="store_true", help="write a mark that is found but weaker than "
                   "the scheme asks (spoa-robust: z below 15), which it refuses by default")
    output_args(p, verified=True)
    scheme_args(p)
    limit_args(p)
    p.set_defaults(func=cmd_embed)

    p = sub.add_parser("detect", help="blind detection with a calibrated decision",
                       description="Detect the key's mark in INPUT. The first line is the verdict; --json "
                       "prints every field.", epilog=schemes_epilog, formatter_class=raw)
    p.add_argument("input")
    scheme_args(p, "the key file's; with a plain key and no --param, spoa, spoa-robust, poa, cho-1 and "
                "cho-2 in turn, each at p_fa/5")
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
    param_arg(p, "attack", "backend=pymeshlab for simplify, mode=amplitude for noise")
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
    p.add_argument("--out", help="also write table.md and table.csv (and linearisation.csv, survivors.csv "
                   "with those options) to this directory")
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
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # told by the sub-command's parser, which knows its options
        _subcommands(parser)[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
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
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"meshmark: error: {where}{exc.strerror or exc}", file=sys.stderr)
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
