"""Attack registry: one small interface for every attack, plus chains.

Every attack is a pure function ``attack(mesh, level, *, seed=0, **params) -> (Mesh, facts)``
registered by name with :func:`register_attack`.  The registry validates the level and
the parameter names before the attack runs, and fills in the facts every attack shares:

``attack``, ``level`` (as given), ``seed``, ``params`` (every parameter, defaults
included), ``n_vertices_in``, ``n_faces_in``, ``n_vertices``, ``n_faces``, ``reached`` and
``reached_unit`` (the quantity actually reached, e.g. the vertex share removed),
``snr_db`` (eq 30) and ``centred_snr_db`` when the attack keeps the vertex count and
order (NaN otherwise), ``axis_drift_deg`` (angle between the vertex-mean principal axes
of input and output; NaN if either frame is degenerate) and ``seconds`` (wall time).

Randomness comes only from ``np.random.default_rng(seed)`` created inside the attack, so
the same seed gives identical arrays and nothing depends on global state.
"""

from __future__ import annotations

import functools
import inspect
import math
import numbers
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from meshmark.errors import ConfigError, DegenerateFrameError, InvalidMeshError, MeshmarkError
from meshmark.frame import axis_angle_deg, canonical_frame
from meshmark.keys import derive_seed
from meshmark.mesh import Mesh
from meshmark.metrics import centred_snr_db, snr_db
from meshmark.params import Param, show, table, unknown_entry, unknown_name, with_defaults

Level = float | int | str | None
Facts = dict[str, Any]
#: what an attack implementation returns: new vertices, new faces, attack-specific facts
RawResult = tuple[np.ndarray, np.ndarray, Facts]


class AttackFailedError(MeshmarkError):
    """An attack could not reach what was asked (e.g. a decimation missed its vertex share)."""


@dataclass(frozen=True)
class AttackInfo:
    """What the registry knows about one attack.

    Attributes
    ----------
    name : str
    function : callable
        The validated public callable ``(mesh, level, *, seed=0, **params)``.
    levels : tuple
        Documented default levels (what a config uses when it gives none).
    level_range : (lo, hi) or None
        Inclusive numeric range of the level; None for attacks whose level is a choice.
    level_choices : tuple of str or None
        Valid string levels (the ``file`` attack's formats).
    integer : bool
        The level must be an integer (iterations, bits).
    level_unit : str
        What the level means, used in messages.
    randomised : bool
        Whether the seed changes the result.
    keeps_vertex_order : bool
        Whether output vertex ``i`` is input vertex ``i`` moved (then eq 30 is defined).
    params : dict
        Parameter name -> default value, read from the function signature.
    specs : dict
        Parameter name -> :class:`~meshmark.params.Param`: kind, valid values and meaning of each
        (the default is the signature's); :meth:`check_params` checks values against it.
    """

    name: str
    function: Callable[..., tuple[Mesh, Facts]]
    levels: tuple
    level_range: tuple[float, float] | None
    level_choices: tuple[str, ...] | None
    integer: bool
    level_unit: str
    randomised: bool
    keeps_vertex_order: bool
    params: dict[str, Any]
    specs: dict[str, Param] = field(default_factory=dict)
    #: checks a level against the parameters (a level valid in one mode only): ``check(level,
    #: params)`` raises :class:`ConfigError`; run before any work, by configs and chains too
    check: Callable[[Level, dict[str, Any]], None] | None = None

    def check_step(self, level: Level, params: dict[str, Any]) -> tuple[Level, dict[str, Any]]:
        """:meth:`check_level`, :meth:`check_params` and the attack's own ``check`` of the two
        together: the checked level and every parameter, the defaults filled in."""
        checked, every = self.check_level(level), self.check_params(params)
        if self.check is not None:
            self.check(checked, every)
        return checked, every

    @property
    def summary(self) -> str:
        """First line of the attack's docstring."""
        doc = inspect.getdoc(self.function) or ""
        return doc.splitlines()[0] if doc else ""

    @property
    def see(self) -> str:
        """The command that explains this attack."""
        return f"meshmark attacks {self.name}"

    def describe(self) -> str:
        """What ``meshmark attacks NAME`` prints: the attack, its level and its parameters.

        Examples
        --------
        >>> import attacks
        >>> print(attacks.attack_info("smooth").describe().splitlines()[1])
          level: integers 0..1000 (iterations); default levels 5, 10, 30, 50 (a config's, when it gives none)
        """
        levels = ", ".join(show(level) if isinstance(level, str) else f"{level:g}" for level in self.levels)
        lines = [
            f"{self.name}: {self.summary}",
            f"  level: {self.valid_levels_text()}; default levels {levels} (a config's, when it gives none)",
            "  " + ("randomised: the seed draws it" if self.randomised
                    else "deterministic: the seed is unused")
            + ("; keeps the vertex order (the attack's own SNR, eq 30, is defined)" if self.keeps_vertex_order
               else "; changes the vertex count or order"),
            "",
            "parameters (--param NAME=VALUE with one --attack; params: {NAME: VALUE} in a config):",
            table(self.specs.values()),
        ]
        return "\n".join(lines)

    def valid_levels_text(self) -> str:
        """Human-readable description of the valid levels, for error messages."""
        if self.level_choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.level_choices)
        lo, hi = self.level_range  # type: ignore[misc]
        kind = "integers" if self.integer else "numbers"
        if lo == hi:
            return f"{lo:g} only (the level is ignored; omit it)"
        return f"{kind} {lo:g}..{hi:g} ({self.level_unit})"

    def check_level(self, level: Level) -> Level:
        """Return the normalised level or raise :class:`ConfigError` naming the valid range."""
        where = f"attack {self.name!r}"
        if self.level_choices is not None:
            if level is None:
                return None  # the attack may take the choice from a parameter instead
            if not isinstance(level, str) or level.lower() not in self.level_choices:
                raise ConfigError(
                    f"{where}: level {level!r} is not valid; use {self.valid_levels_text()}; see {self.see}"
                )
            return level.lower()
        lo, hi = self.level_range  # type: ignore[misc]
        if level is None:
            if lo == hi:
                return lo
            raise ConfigError(
                f"{where} needs a level, e.g. '{self.name}:{self.levels[0]}'; "
                f"valid: {self.valid_levels_text()}; see {self.see}"
            )
        if isinstance(level, bool) or not isinstance(level, numbers.Real):
            raise ConfigError(
                f"{where}: level {level!r} is not a number; valid: {self.valid_levels_text()}; see {self.see}"
            )
        value = float(level)
        if not math.isfinite(value) or value < lo or value > hi:
            raise ConfigError(
                f"{where}: level {level!r} is outside the valid range; "
                f"valid: {self.valid_levels_text()}; see {self.see}"
            )
        if self.integer:
            if value != round(value):
                raise ConfigError(
                    f"{where}: level {level!r} is not an integer; valid: {self.valid_levels_text()}; "
                    f"see {self.see}"
                )
            return int(round(value))
        return value

    def check_params(self, params: dict[str, Any]) -> dict[str, Any]:
        """Check names (the nearest valid one suggested) and values (:attr:`specs`); return every
        parameter, the defaults filled in."""
        owner = f"attack {self.name!r}"
        checked = {}
        for name in sorted(params):
            if name not in self.params:
                raise unknown_name(name, params[name], sorted(self.params), owner, self.see)
            spec = self.specs.get(name)
            checked[name] = params[name] if spec is None else spec.check(params[name], owner, self.see)
        return {**self.params, **checked}


_REGISTRY: dict[str, AttackInfo] = {}


def register_attack(
    name: str,
    levels: Sequence[Level],
    level_range: tuple[float, float] | None = None,
    *,
    level_choices: Sequence[str] | None = None,
    integer: bool = False,
    level_unit: str = "",
    randomised: bool = True,
    keeps_vertex_order: bool = True,
    params: Sequence[Param] = (),
    check: Callable[[Level, dict[str, Any]], None] | None = None,
) -> Callable[[Callable[..., RawResult]], Callable[..., tuple[Mesh, Facts]]]:
    """Decorator registering an attack implementation under ``name``.

    The implementation has the public signature ``(mesh, level, *, seed=0, **params)``
    but returns ``(vertices, faces, extra_facts)``; the decorator turns it into the
    public attack returning ``(Mesh, facts)`` after validating the level and the parameters.
    ``params`` describes the keyword parameters (:func:`meshmark.params.param`: kind, valid
    values, meaning; the default is the signature's); a parameter it leaves out takes any value.
    ``extra_facts`` must contain ``reached`` and ``reached_unit``; it may contain
    ``vertex_order_kept`` (bool) to override ``keeps_vertex_order`` for one call.

    Examples
    --------
    >>> @register_attack("doc-identity", levels=[0], level_range=(0, 0), randomised=False)
    ... def identity(mesh, level, *, seed=0):
    ...     '''Return the mesh unchanged.'''
    ...     return mesh.vertices, mesh.faces, {"reached": 0.0, "reached_unit": "nothing"}
    >>> import numpy as np
    >>> out, facts = identity(Mesh(np.eye(3), [[0, 1, 2]]), 0)
    >>> facts["n_vertices"], facts["snr_db"]
    (3, inf)
    >>> _ = _REGISTRY.pop("doc-identity")
    """
    if (level_range is None) == (level_choices is None):
        raise ValueError(f"attack {name!r}: give exactly one of level_range and level_choices")

    def decorate(implementation: Callable[..., RawResult]) -> Callable[..., tuple[Mesh, Facts]]:
        if name in _REGISTRY:
            raise ValueError(f"attack {name!r} is registered twice")
        signature = inspect.signature(implementation)
        defaults = {
            p.name: p.default
            for p in signature.parameters.values()
            if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name != "seed"
        }
        specs = with_defaults(defaults, params, f"attack {name!r}")

        @functools.wraps(implementation)
        def attack(mesh: Mesh, level: Level = None, *, seed: int = 0, **kwargs: Any):
            info = _REGISTRY[name]
            _check_mesh(name, mesh)
            seed = check_seed(seed, name)
            checked_level, all_params = info.check_step(level, kwargs)
            start = time.perf_counter()
            raw = implementation(mesh, checked_level, seed=seed, **all_params)
            return _attacked(info, mesh, level, seed, all_params, raw, time.perf_counter() - start)

        info = AttackInfo(
            name=name,
            function=attack,
            levels=tuple(levels),
            level_range=None if level_range is None else (level_range[0], level_range[1]),
            level_choices=None if level_choices is None else tuple(level_choices),
            integer=integer,
            level_unit=level_unit,
            randomised=randomised,
            keeps_vertex_order=keeps_vertex_order,
            params=defaults,
            specs=specs,
            check=check,
        )
        attack.info = info  # type: ignore[attr-defined]
        _REGISTRY[name] = info
        return attack

    return decorate


def _check_mesh(name: str, mesh: Any) -> None:
    if not isinstance(mesh, Mesh):
        raise InvalidMeshError(f"attack {name!r} needs a meshmark.mesh.Mesh, got {type(mesh).__name__}")


def _attacked(info: AttackInfo, mesh: Mesh, level: Level, seed: int, params: dict[str, Any],
              raw: RawResult, seconds: float) -> tuple[Mesh, Facts]:
    """The public result of one attack: the attacked mesh and every fact."""
    vertices, faces, extra = raw
    order_kept = extra.pop("vertex_order_kept", info.keeps_vertex_order)
    note = f"attack {info.name}:{level} (seed {seed})" if level is not None else (
        f"attack {info.name} (seed {seed})"
    )
    if len(vertices) == 0:  # the attack's doing, not the input's: say so before Mesh blames the file
        raise AttackFailedError(f"attack {info.name}:{level} on {mesh.name} ({mesh.n_vertices:,} vertices) "
                                "leaves no vertices; use a smaller level")
    try:
        if order_kept and np.shape(vertices) == mesh.vertices.shape and np.array_equal(faces, mesh.faces):
            out = mesh.with_vertices(vertices, note)  # the source file's other content stays with it
        else:
            out = Mesh(vertices, faces, mesh.name, mesh.notes + (note,))
    except InvalidMeshError as exc:  # the attack's doing: say so, not only the input's name
        problem = str(exc).removeprefix(f"{mesh.name}: ")
        raise AttackFailedError(f"attack {info.name}:{level} on {mesh.name} made an invalid mesh: {problem}; "
                                "use another level or parameters") from None
    facts = _common_facts(info.name, level, seed, params, mesh, out, order_kept, seconds)
    facts.update(extra)
    return out, facts


#: attacks that run several levels of one mesh at once: name -> implementation
_LEVELS: dict[str, Callable[..., list[RawResult]]] = {}


def register_levels(name: str) -> Callable[[Callable[..., list[RawResult]]], Callable[..., list[RawResult]]]:
    """Decorator registering a registered attack's implementation for several levels at once,
    ``(mesh, levels, *, seeds, **params) -> [RawResult, ...]``, which must give what the
    single-level implementation gives at each level (:func:`apply_attack_levels` runs it)."""

    def decorate(implementation: Callable[..., list[RawResult]]) -> Callable[..., list[RawResult]]:
        if name not in _REGISTRY or name in _LEVELS:
            raise ValueError(f"attack {name!r}: register the attack once, before its levels")
        _LEVELS[name] = implementation
        return implementation

    return decorate


def apply_attack_levels(
    mesh: Mesh, name: str, levels: Sequence[Level], seeds: Sequence[int], **params: Any
) -> list[tuple[Mesh, Facts]]:
    """:func:`apply_attack` at each level with its seed, as a list; an attack that shares work
    across levels (``simplify``: one decimation for all of them) does so, with the same results.
    Each level's ``seconds`` is an equal share of the whole call's.

    Examples
    --------
    >>> import attacks, trimesh
    >>> sphere = trimesh.creation.icosphere(3)
    >>> mesh = Mesh(sphere.vertices, sphere.faces)
    >>> out = attacks.apply_attack_levels(mesh, "simplify", [0.2, 0.4], [0, 0])
    >>> [round(facts["reached"], 2) for _, facts in out]
    [0.2, 0.4]
    """
    if len(levels) != len(seeds):
        raise ConfigError(f"attack {name!r}: {len(levels)} levels but {len(seeds)} seeds")
    info = attack_info(name)
    if name not in _LEVELS:
        return [apply_attack(mesh, name, level, seed=seed, **params)
                for level, seed in zip(levels, seeds, strict=True)]
    _check_mesh(name, mesh)
    seeds = [check_seed(seed, name) for seed in seeds]
    all_params = info.check_params(params)
    checked = [info.check_step(level, params)[0] for level in levels]  # the attack's own check too
    start = time.perf_counter()
    raws = _LEVELS[name](mesh, checked, seeds=seeds, **all_params)
    share = (time.perf_counter() - start) / max(1, len(levels))
    return [_attacked(info, mesh, level, seed, all_params, raw, share)
            for level, seed, raw in zip(levels, seeds, raws, strict=True)]


def _common_facts(
    name: str,
    level: Level,
    seed: int,
    params: dict[str, Any],
    original: Mesh,
    attacked: Mesh,
    order_kept: bool,
    seconds: float,
) -> Facts:
    comparable = order_kept and original.n_vertices == attacked.n_vertices
    return {
        "attack": name,
        "level": level,
        "seed": seed,
        "params": dict(params),
        "n_vertices_in": original.n_vertices,
        "n_faces_in": original.n_faces,
        "n_vertices": attacked.n_vertices,
        "n_faces": attacked.n_faces,
        "snr_db": snr_db(original, attacked) if comparable else float("nan"),  # eq 30
        "centred_snr_db": centred_snr_db(original, attacked) if comparable else float("nan"),
        "axis_drift_deg": principal_axis_drift_deg(original.vertices, attacked.vertices),
        "seconds": seconds,
    }


def principal_axis_drift_deg(before: np.ndarray, after: np.ndarray) -> float:
    """Angle in degrees between the vertex-mean principal axes of two vertex sets.

    NaN when either frame is degenerate (too few vertices, near-equal eigenvalues).

    Examples
    --------
    >>> V = np.random.default_rng(0).normal(size=(200, 3)) * [1.0, 2.0, 5.0]
    >>> principal_axis_drift_deg(V, V + 1.0)
    0.0
    """
    try:
        return axis_angle_deg(canonical_frame(before), canonical_frame(after))
    except DegenerateFrameError:
        return float("nan")


def check_seed(seed: Any, name: str = "") -> int:
    """A seed is a non-negative integer (bools rejected)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        where = f"attack {name!r}: " if name else ""
        raise ConfigError(f"{where}seed {seed!r} is not a non-negative integer")
    return int(seed)


def get_attack(name: str) -> Callable[..., tuple[Mesh, Facts]]:
    """The registered attack called ``name`` (its :class:`AttackInfo` is ``.info``).

    Examples
    --------
    >>> import attacks
    >>> attacks.get_attack("smooth").info.levels
    (5, 10, 30, 50)
    """
    return attack_info(name).function


def attack_info(name: str) -> AttackInfo:
    """Registry entry of ``name``; an unknown name raises :class:`ConfigError` suggesting the
    nearest one."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise unknown_entry("attack", name, attack_names(), "meshmark attacks")
    return _REGISTRY[name]





def attack_names() -> list[str]:
    """Names of all registered attacks, sorted."""
    return sorted(_REGISTRY)


def apply_attack(
    mesh: Mesh, name: str, level: Level = None, seed: int = 0, **params: Any
) -> tuple[Mesh, Facts]:
    """Run the attack ``name`` at ``level``; see the attack's docstring for its parameters.

    Examples
    --------
    >>> import attacks, numpy as np
    >>> mesh = Mesh(np.random.default_rng(1).normal(size=(50, 3)), np.zeros((0, 3)))
    >>> out, facts = attacks.apply_attack(mesh, "quantize", 4)
    >>> int(max(np.unique(out.vertices[:, k]).size for k in range(3))) <= 16
    True
    """
    return get_attack(name)(mesh, level, seed=seed, **params)


def _parse_level(text: str) -> Level:
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def parse_attack_spec(spec: str) -> tuple[str, Level]:
    """Parse ``"name:level"`` (or just ``"name"``) and validate both.

    Integers stay integers, other numbers become floats, anything else stays a string.

    Examples
    --------
    >>> import attacks
    >>> attacks.parse_attack_spec("smooth:10"), attacks.parse_attack_spec("simplify:0.3")
    (('smooth', 10), ('simplify', 0.3))
    >>> attacks.parse_attack_spec("file:stl"), attacks.parse_attack_spec("reorder")
    (('file', 'stl'), ('reorder', None))
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(
            f"attack spec {spec!r} is empty; write it as 'name:level', e.g. 'smooth:10'"
        )
    name, sep, level_text = spec.strip().partition(":")
    name = name.strip()
    info = attack_info(name)
    if not sep:
        info.check_level(None)  # raises if this attack needs a level
        return name, None
    if not level_text.strip():
        raise ConfigError(f"attack spec {spec!r} has an empty level; write it as '{name}:<level>'")
    level = _parse_level(level_text)
    info.check_level(level)
    return name, level


ChainStep = str | tuple[str, Level] | tuple[str, Level, dict[str, Any]]


def _normalise_step(step: ChainStep) -> tuple[str, Level, dict[str, Any]]:
    if isinstance(step, str):
        name, level = parse_attack_spec(step)
        return name, level, {}
    if isinstance(step, Sequence) and len(step) in (2, 3) and isinstance(step[0], str):
        if len(step) == 3 and not isinstance(step[2], dict):
            raise ConfigError(f"chain step {step!r}: its params must be a dict, got {type(step[2]).__name__}")
        params = dict(step[2]) if len(step) == 3 else {}
        return step[0], step[1], params
    raise ConfigError(
        f"chain step {step!r} is not 'name:level', (name, level) or (name, level, params)"
    )


def apply_chain(
    mesh: Mesh, steps: Iterable[ChainStep], seed: int = 0
) -> tuple[Mesh, list[Facts]]:
    """Apply attacks one after the other; step ``i`` is seeded with ``derive_seed(seed, i)``.

    Parameters
    ----------
    mesh : Mesh
    steps : iterable of ``"name:level"`` strings, ``(name, level)`` or ``(name, level, params)``
    seed : int
        Chain seed.

    Returns
    -------
    (Mesh, list of dict)
        The final mesh and one facts dict per step (with ``step`` and ``chain_seed`` added).
        Each step's facts compare that step's input and output.

    Examples
    --------
    >>> import attacks, numpy as np
    >>> mesh = Mesh(np.random.default_rng(2).normal(size=(40, 3)), np.zeros((0, 3)))
    >>> out, facts = attacks.apply_chain(mesh, [("noise", 40), "quantize:8"], seed=3)
    >>> [f["attack"] for f in facts], round(facts[0]["snr_db"], 6)
    (['noise', 'quantize'], 40.0)
    """
    if isinstance(steps, str) or (isinstance(steps, tuple) and steps and isinstance(steps[0], str)):
        steps = [steps]  # one step given alone: "noise:40" or ("noise", 40)
    if not isinstance(steps, Iterable):
        raise ConfigError(f"apply_chain needs a list of steps, got {type(steps).__name__}")
    normalised = [_normalise_step(step) for step in steps]
    for name, level, params in normalised:  # fail before any work is done
        attack_info(name).check_step(level, params)
    chain_seed = check_seed(seed)
    all_facts: list[Facts] = []
    current = mesh
    for index, (name, level, params) in enumerate(normalised):
        current, facts = apply_attack(
            current, name, level, seed=derive_seed(chain_seed, index), **params
        )
        facts["step"] = index
        facts["chain_seed"] = chain_seed
        all_facts.append(facts)
    return current, all_facts
