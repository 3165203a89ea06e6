"""Parameter specifications: what each parameter of a scheme or an attack is, which values it
takes, and the one check that the API, a config and the command line all go through.

A scheme lists its parameters as a tuple of :class:`Param` (``Scheme.PARAMETERS``); an attack
gives them to :func:`attacks.register_attack`.  :func:`resolve` checks given values against
such a table and fills in the defaults; every error it raises is one line that names the
parameter and the value, says what is valid and points to the command that explains the
parameters (``meshmark schemes NAME``, ``meshmark attacks NAME``).  Unknown names suggest the
nearest valid one.

On the command line a parameter is ``--param NAME=VALUE`` (:func:`parse_assignments`): VALUE is
a number, ``true``, ``false``, ``none`` or text; a list is comma-separated
(``thresholds=0.2,0.3``) and a nested value is named with a dot
(``operator_params.scale=0.02``).  Braces and brackets are refused with that syntax.

Examples
--------
>>> t_deg = Param("t_deg", "float", 1.4, "interval length", unit="degrees", low=0, high=90,
...               open_low=True, open_high=True)
>>> resolve({"t_deg": t_deg}, {}, "spoa", "meshmark schemes spoa")
{'t_deg': 1.4}
>>> resolve({"t_deg": t_deg}, {"t_deg": "abc"}, "spoa", "meshmark schemes spoa")
Traceback (most recent call last):
...
meshmark.errors.ConfigError: spoa: t_deg = 'abc' is text, not a number; valid: a number in (0, 90) \
(degrees); see meshmark schemes spoa
>>> resolve({"t_deg": t_deg}, {"tdeg": 1.4}, "spoa", "meshmark schemes spoa")
Traceback (most recent call last):
...
meshmark.errors.ConfigError: spoa: unknown parameter tdeg = 1.4 (did you mean t_deg?); valid \
parameters: t_deg; see meshmark schemes spoa
>>> parse_assignments(["t_deg=0.7", "operator_params.scale=0.02", "thresholds=0.2,0.3"])
{'t_deg': 0.7, 'operator_params': {'scale': 0.02}, 'thresholds': [0.2, 0.3]}
"""

from __future__ import annotations

import copy
import difflib
import math
import numbers
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .errors import ConfigError


class _Depends:
    """The default of a parameter that depends on others (:attr:`Param.default_text` says how)."""

    def __repr__(self) -> str:
        return "DEPENDS"


#: a default that depends on other parameters; :func:`resolve` leaves such a parameter out
DEPENDS = _Depends()

#: kind -> (short name in tables, what a value of it is, in messages)
KINDS = {
    "int": ("int", "an integer"),
    "float": ("float", "a number"),
    "bool": ("bool", "true or false"),
    "str": ("text", "text"),
    "dict": ("mapping", "a mapping of names to values"),
    "floats": ("list of float", "a list of numbers"),
    "vector": ("vector", "three numbers"),
    "any": ("any", "any value"),
}

#: the ``--param`` syntax, quoted by every message about it
SYNTAX = (
    "write --param NAME=VALUE with VALUE a number, true, false, none or text, a list as "
    "comma-separated values (e.g. thresholds=0.2,0.3) and a nested value with a dot "
    "(e.g. operator_params.scale=0.02), one --param each"
)


@dataclass(frozen=True)
class Param:
    """One parameter: its name, kind, default, meaning and valid values.

    A scheme lists its parameters as a tuple of these (``Scheme.PARAMETERS``), an attack gives
    them to :func:`attacks.register_attack`.

    Attributes
    ----------
    name : str
        As ``--param NAME=VALUE``, a config and a Python call give it.
    kind : str
        One of :data:`KINDS`: ``int``, ``float``, ``bool``, ``str``, ``dict``, ``floats`` (a list
        of numbers), ``vector`` (three numbers, or one of ``choices``) or ``any``.
    default : object
        The value when the parameter is not given; :data:`DEPENDS` if it depends on others.
    meaning : str
        One line: what the parameter does.
    unit : str
        Unit of a number (``degrees``, ``dB``, ...); empty if dimensionless.
    low, high : float or None
        Bounds of a number (of every number of a list); None: unbounded.
    open_low, open_high : bool
        Whether a bound itself is excluded.
    choices : tuple of str, or a callable returning them, or None
        The valid texts of a ``str`` parameter (matched without regard to case), or the named
        directions of a ``vector``.
    also : tuple
        Values accepted beside the kind's (``None``, ``"spoa"``, ``"auto"``).
    default_text : str
        How the default is shown when it is not simply :attr:`default`.
    """

    name: str
    kind: str
    default: Any
    meaning: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    choices: tuple[str, ...] | Callable[[], Sequence[str]] | None = None
    also: tuple = ()
    default_text: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"parameter {self.name!r}: kind {self.kind!r} is not one of {', '.join(KINDS)}")

    # ---- description ----------------------------------------------------------------------
    def valid_choices(self) -> tuple[str, ...]:
        """The choices, asked for now (a registry may have grown)."""
        found = self.choices() if callable(self.choices) else self.choices
        return tuple(found or ())

    def range_text(self) -> str:
        """The bounds of a number: ``(0, 90)``, ``≥ 1``, ``> 0``; empty if unbounded."""
        low, high = self.low, self.high
        if low is not None and high is not None:
            return f"{'(' if self.open_low else '['}{low:g}, {high:g}{')' if self.open_high else ']'}"
        if low is not None:
            return f"{'>' if self.open_low else '≥'} {low:g}"
        if high is not None:
            return f"{'<' if self.open_high else '≤'} {high:g}"
        return ""

    def valid_text(self) -> str:
        """What is valid, in words: ``a number in (0, 90) (degrees), or none``."""
        what = KINDS[self.kind][1]
        bounds = self.range_text()
        if self.kind in ("str", "vector") and self.valid_choices():
            options = ", ".join(self.valid_choices())
            what = f"one of {options}" if self.kind == "str" else f"{options} or three numbers"
        elif bounds:
            joiner = " in " if bounds[0] in "[(" else " "
            what += (", each" if self.kind == "floats" else "") + joiner + bounds
        if self.unit and self.kind in ("int", "float", "floats"):
            what += f" ({self.unit})"
        if self.also:
            what += ", or " + " or ".join(show(v) for v in self.also)
        return what

    def short_valid(self) -> str:
        """:meth:`valid_text` for a table: ``(0, 90)``, ``vertex | area | volume``."""
        if self.kind in ("str", "vector") and self.valid_choices():
            text = " | ".join(self.valid_choices()) + (" | x,y,z" if self.kind == "vector" else "")
        else:
            text = self.range_text() or "any"
        return text + "".join(f" | {show(v)}" for v in self.also)

    def shown_default(self) -> str:
        """The default as shown in tables and help."""
        if self.default_text:
            return self.default_text
        return show(self.default)

    def row(self) -> dict[str, str]:
        """The parameter as a row of :func:`table` (and of ``--json`` output)."""
        return {
            "name": self.name, "type": KINDS[self.kind][0], "unit": self.unit, "valid": self.short_valid(),
            "default": self.shown_default(), "meaning": self.meaning,
        }

    # ---- the check ------------------------------------------------------------------------
    def check(self, value: Any, owner: str, see: str) -> Any:
        """``value`` normalised (an int as int, a number as float, a choice in its own case, a
        list of numbers as a tuple of floats), or a :class:`ConfigError` naming the parameter,
        the value and what is valid.

        Examples
        --------
        >>> frame = Param("frame", "str", "vertex", "which frame", choices=("vertex", "area"))
        >>> frame.check("Area", "spoa", "meshmark schemes spoa")
        'area'
        >>> frame.check("aera", "spoa", "meshmark schemes spoa")
        Traceback (most recent call last):
        ...
        meshmark.errors.ConfigError: spoa: frame = 'aera' is not a valid choice (did you mean area?); \
valid: one of vertex, area; see meshmark schemes spoa
        """
        for accepted in self.also:
            if value is accepted or (type(value) is type(accepted) and value == accepted):
                return value
        check = getattr(self, f"_check_{self.kind}")
        return check(value, owner, see)

    def fail(self, value: Any, problem: str, owner: str, see: str) -> ConfigError:
        """The one-line error about ``value``: ``owner: name = value problem; valid: ...; see ...``
        (a list that is not one shown with its brackets, so that ``[1.4]`` is not read as ``1.4``)."""
        listed = isinstance(value, (list, tuple)) and self.kind != "floats"
        shown = repr(list(value)) if listed else show(value)
        return ConfigError(f"{owner}: {self.name} = {shown} {problem}; valid: {self.valid_text()}; "
                           f"see {see}")

    def _wrong_type(self, value: Any, owner: str, see: str) -> ConfigError:
        expected = KINDS[self.kind][1]
        return self.fail(value, f"is {type_text(value)}, not {expected}", owner, see)

    def _number(self, value: Any, owner: str, see: str, integer: bool) -> float | int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            raise self._wrong_type(value, owner, see)
        number = float(value)
        if integer and math.isfinite(number) and number != round(number):
            raise self.fail(value, "is not a whole number", owner, see)
        inside = math.isfinite(number)
        if self.low is not None:
            inside &= number > self.low if self.open_low else number >= self.low
        if self.high is not None:
            inside &= number < self.high if self.open_high else number <= self.high
        if not inside:
            raise self.fail(value, "is out of range", owner, see)
        return int(round(number)) if integer else number

    def _check_int(self, value: Any, owner: str, see: str) -> int:
        return self._number(value, owner, see, integer=True)

    def _check_float(self, value: Any, owner: str, see: str) -> float:
        return self._number(value, owner, see, integer=False)

    def _check_floats(self, value: Any, owner: str, see: str) -> tuple[float, ...]:
        if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
            value = [value]  # one number: a list of one
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
            raise self._wrong_type(value, owner, see)
        items = list(value)
        if not items:
            raise self.fail(value, "is empty", owner, see)
        for item in items:
            if isinstance(item, (bool, np.bool_)) or not isinstance(item, numbers.Real):
                raise self.fail(value, f"holds {type_text(item)} {show(item)}, not a number", owner, see)
        try:
            return tuple(self._number(item, owner, see, integer=False) for item in items)
        except ConfigError:
            raise self.fail(value, "is out of range", owner, see) from None

    def _check_bool(self, value: Any, owner: str, see: str) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            raise self._wrong_type(value, owner, see)
        return bool(value)

    def _choice(self, value: str, owner: str, see: str) -> str:
        choices = self.valid_choices()
        for choice in choices:
            if value.lower() == choice.lower():
                return choice
        raise self.fail(value, f"is not a valid choice{did_you_mean(value, choices)}", owner, see)

    def _check_str(self, value: Any, owner: str, see: str) -> str:
        if not isinstance(value, str):
            raise self._wrong_type(value, owner, see)
        return self._choice(value, owner, see) if self.valid_choices() else value

    def _check_dict(self, value: Any, owner: str, see: str) -> dict:
        if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
            raise self._wrong_type(value, owner, see)
        return dict(value)

    def _check_vector(self, value: Any, owner: str, see: str):
        if isinstance(value, str) and self.valid_choices():
            return self._choice(value, owner, see)
        try:
            vector = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self._wrong_type(value, owner, see) from None
        if vector.shape != (3,):
            raise self._wrong_type(value, owner, see)
        if not np.all(np.isfinite(vector)):
            raise self.fail(value, "holds a NaN or an infinity, not three finite numbers", owner, see)
        return [float(x) for x in vector]

    def _check_any(self, value: Any, owner: str, see: str) -> Any:
        return value


def show(value: Any) -> str:
    """A value as messages and tables show it (text quoted, ``None`` as none).

    Examples
    --------
    >>> show("area"), show(None), show(1.4), show((0.2, 0.3)), show(False)
    ("'area'", 'none', '1.4', '0.2,0.3', 'false')
    """
    if value is None:
        return "none"
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (tuple, list)) and value and all(isinstance(v, numbers.Real) for v in value):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    if isinstance(value, float):
        plain = value == 0 or (math.isfinite(value) and 1e-4 <= abs(value) < 1e16)
        return f"{value:g}" if plain else repr(value)
    return repr(value)


def type_text(value: Any) -> str:
    """What a given value is, in words (``text``, ``a number``, ``a list``).

    Examples
    --------
    >>> type_text("abc"), type_text(3), type_text(0.5), type_text([1]), type_text(True)
    ('text', 'an integer', 'a number', 'a list', 'true/false')
    """
    if value is None:
        return "none"
    if isinstance(value, (bool, np.bool_)):
        return "true/false"
    if isinstance(value, str):
        return "text"
    if isinstance(value, numbers.Integral):
        return "an integer"
    if isinstance(value, numbers.Real):
        return "a number"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return "a list"
    return f"a {type(value).__name__}"


def did_you_mean(name: str, valid: Iterable[str], cutoff: float = 0.6) -> str:
    """`` (did you mean X?)`` with the valid name nearest ``name`` (difflib), or ``""``.

    Examples
    --------
    >>> did_you_mean("tdeg", ["t_deg", "b"]), did_you_mean("zzz", ["t_deg", "b"])
    (' (did you mean t_deg?)', '')
    """
    close = difflib.get_close_matches(str(name), list(valid), n=1, cutoff=cutoff)
    return f" (did you mean {close[0]}?)" if close else ""


def unknown_entry(what: str, name: Any, valid: Sequence[str], see: str) -> ConfigError:
    """The error for a name a registry does not hold.

    Examples
    --------
    >>> print(unknown_entry("scheme", "sopa", ["poa", "spoa"], "meshmark schemes"))
    unknown scheme 'sopa' (did you mean spoa?); choose one of poa, spoa; see meshmark schemes
    """
    return ConfigError(f"unknown {what} {name!r}{did_you_mean(name, valid, 0.5)}; choose one of "
                       f"{', '.join(valid)}; see {see}")


def unknown_name(name: str, value: Any, valid: Iterable[str], owner: str, see: str,
                 what: str = "parameter") -> ConfigError:
    """The error for a name that is not a parameter: the nearest valid one suggested (difflib)."""
    names = list(valid)
    listed = ", ".join(names) if names else "none"
    return ConfigError(f"{owner}: unknown {what} {name} = {show(value)}{did_you_mean(name, names)}; valid "
                       f"{what}s: {listed}; see {see}")


def param(name: str, kind: str, meaning: str, **valid: Any) -> Param:
    """A :class:`Param` whose default :func:`with_defaults` reads from a signature (attacks' and
    operators' parameters keep their defaults in their signatures).

    Examples
    --------
    >>> param("lam", "float", "step λ", low=0, high=1, open_low=True).valid_text()
    'a number in (0, 1]'
    """
    return Param(name, kind, None, meaning, **valid)


def with_defaults(defaults: Mapping[str, Any], described: Iterable[Param], owner: str) -> dict[str, Param]:
    """One :class:`Param` per parameter of ``defaults`` (name -> default, from a signature): the
    described ones with their default set, the others of kind ``any``.

    Examples
    --------
    >>> specs = with_defaults({"k": 8, "seed": 0}, [param("k", "int", "neighbours", low=1)], "knn")
    >>> specs["k"].default, specs["seed"].kind
    (8, 'any')
    """
    given = {spec.name: spec for spec in described}
    extra = sorted(set(given) - set(defaults))
    if extra:
        raise ValueError(f"{owner}: no keyword parameter {extra}")
    blank = "(see the documentation)"
    return {name: replace(given.get(name) or Param(name, "any", None, blank), default=default)
            for name, default in defaults.items()}


def resolve(specs: Mapping[str, Param], given: Mapping[str, Any], owner: str, see: str) -> dict[str, Any]:
    """Every parameter of ``specs``: the given ones checked (:meth:`Param.check`), the others at
    their defaults (a parameter whose default is :data:`DEPENDS` is left out unless given).

    Raises
    ------
    ConfigError
        An unknown name (the nearest valid one suggested) or an invalid value, in one line that
        ends with ``see <see>``.
    """
    for name in given:
        if name not in specs:
            raise unknown_name(name, given[name], specs, owner, see)
    values: dict[str, Any] = {}
    for name, spec in specs.items():
        if name in given:
            values[name] = spec.check(given[name], owner, see)
        elif spec.default is not DEPENDS:
            values[name] = copy.deepcopy(spec.default)
    return values


def table(specs: Iterable[Param], indent: str = "  ") -> str:
    """The parameters as text: per parameter a line of name, type, valid values, unit and default,
    then a line of meaning.

    Examples
    --------
    >>> print(table([Param("b", "float", 0.6, "tail threshold", unit="σ", low=0, open_low=True)]))
      b: float > 0, σ; default 0.6
          tail threshold
    """
    lines = []
    for spec in specs:
        head = f"{spec.name}: {KINDS[spec.kind][0]}"
        bounds = spec.range_text()
        if spec.kind in ("str", "vector") and spec.valid_choices():
            head += ", one of " + " | ".join(spec.valid_choices())
            head += " | x,y,z" if spec.kind == "vector" else ""
        elif bounds:
            head += ", each" if spec.kind == "floats" else ""
            head += (" in " if bounds[0] in "[(" else " ") + bounds
        if spec.unit:
            head += f", {spec.unit}"
        if spec.also:
            head += ", or " + " | ".join(show(v) for v in spec.also)
        lines += [f"{indent}{head}; default {spec.shown_default()}", f"{indent}    {spec.meaning}"]
    return "\n".join(lines) if lines else f"{indent}(no parameters)"


# ---- the command line's NAME=VALUE ------------------------------------------------------------
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*")
_INTEGER = re.compile(r"[+-]?[0-9]+")


def parse_value(text: str) -> Any:
    """A ``--param`` value: an int, a float, true/false, none, text, or a comma-separated list of
    these.  Quotes keep text as text (``"8"`` is the text 8).

    Examples
    --------
    >>> parse_value("8"), parse_value("1e-3"), parse_value("True"), parse_value("none"), parse_value("area")
    (8, 0.001, True, None, 'area')
    >>> parse_value("0.2,0.3"), parse_value("'8'")
    ([0.2, 0.3], '8')
    """
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if "," in text:
        return [parse_value(part) for part in text.split(",")]
    if _INTEGER.fullmatch(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        pass
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    return text


def parse_assignments(items: Sequence[str] | None, option: str = "--param") -> dict[str, Any]:
    """``NAME=VALUE`` items as a dict, nested by dotted names (:data:`SYNTAX`).

    Raises
    ------
    ConfigError
        An item that is not ``NAME=VALUE``, a value in braces or brackets, a name given twice, or
        an empty list item, with the syntax in the message.

    Examples
    --------
    >>> parse_assignments(["operator=knn", "operator_params.k=6"])
    {'operator': 'knn', 'operator_params': {'k': 6}}
    >>> parse_assignments(["operator_params={k: 6}"])
    Traceback (most recent call last):
    ...
    meshmark.errors.ConfigError: --param 'operator_params={k: 6}': braces and brackets are not read here; \
write --param NAME=VALUE with VALUE a number, true, false, none or text, a list as comma-separated values \
(e.g. thresholds=0.2,0.3) and a nested value with a dot (e.g. operator_params.scale=0.02), one --param each
    """
    params: dict[str, Any] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        path = name.split(".")
        if not sep or not all(_NAME.fullmatch(part) for part in path):
            raise ConfigError(f"{option} {item!r} is not NAME=VALUE; {SYNTAX}")
        if text[:1] in ("{", "["):
            raise ConfigError(f"{option} {item!r}: braces and brackets are not read here; {SYNTAX}")
        value = parse_value(text) if text else ""
        if isinstance(value, list) and any(v == "" for v in value):
            raise ConfigError(f"{option} {item!r} has an empty list item; {SYNTAX}")
        place = params
        for depth, part in enumerate(path[:-1]):
            inner = place.setdefault(part, {})
            if not isinstance(inner, dict):
                given = ".".join(path[:depth + 1])
                raise ConfigError(f"{option} {item!r}: {given} is already given a value; {SYNTAX}")
            place = inner
        if path[-1] in place:
            raise ConfigError(f"{option} {name} is given twice ({show(place[path[-1]])} and {show(value)}); "
                              "give it once")
        place[path[-1]] = value
    return params


__all__ = ["DEPENDS", "KINDS", "SYNTAX", "Param", "did_you_mean", "param", "parse_assignments", "parse_value",
           "resolve", "show", "table", "type_text", "unknown_entry", "unknown_name", "with_defaults"]
