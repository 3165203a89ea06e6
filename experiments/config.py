"""Experiment configuration: YAML read safely (``yaml.SafeLoader``), validated with pydantic.

Everything a run needs is checked before any work starts — field names and types, that
every mesh exists and loads as a valid mesh, that every scheme can be built with its parameters
(each checked against the scheme's table, as the API and the command line check them), that every
attack is known and its levels and parameters are valid (through the attack registry).
Any problem raises :class:`meshmark.errors.ConfigError` with one line that names the
config file and the field.

Shape of a config::

    name: table2
    meshes: [bunny]                      # shipped names or file paths
    scheme: {name: spoa, t_deg: 1.4, b: 0.6, operator: mean}   # or schemes: [...]
    # a setting may add readings: detection-only parameters scored on the same attacked meshes,
    # each its own setting in the results, e.g. (spoa-robust, embedding scale)
    #   scheme: {name: spoa-robust, statistic: tail-mean, readings: [{statistic: tail-contrast}]}
    keys: {correct: 1000, wrong: 1000, seed: 0}
    attacks:
      - {name: simplify, levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]}   # optional params: {...}
    executor: {kind: local, workers: 2}  # serial | local | dask (address: tcp://...)
    detector: {n_reference: 64, p_fa: 1e-6}   # 0 reference keys: no z-scores
    paper: table2                        # optional: the paper's numbers beside ours

Example
-------
>>> import pathlib, tempfile
>>> path = pathlib.Path(tempfile.mkdtemp()) / "x.yaml"
>>> _ = path.write_text("name: x\\nmeshes: [bunny]\\nscheme: {name: spoa}\\nkeys: {correct: 5}\\n")
>>> load_config(path).keys.wrong
1000
"""

from __future__ import annotations

import json
import math
import numbers
import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationError,
    field_validator,
    model_validator,
)

from meshmark.errors import ConfigError, MeshmarkError
from meshmark.params import did_you_mean
from meshmark.schemes.base import MAX_N_REFERENCE

from .plugins import import_plugins, resolve_plugin

#: the identity attack, a sweep's "no attack" (level 0)
NONE_ATTACK = "none"
#: attacks taken as deterministic when the registry does not say (seed-independent)
DETERMINISTIC_FALLBACK = frozenset({"simplify", "subdivide", "remesh", "quantize", "smooth", "file"})

LevelValue = StrictInt | StrictFloat | StrictStr | None


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SchemeSpec(BaseModel):
    """A scheme name and its parameters (any further fields are the scheme's parameters)."""

    model_config = ConfigDict(extra="allow")
    name: StrictStr
    label: StrictStr | None = Field(
        None,
        min_length=1,
        description="the setting's name in tables and figures (a reading's label adds its "
        "parameters); by default the scheme name and the parameters the config gives",
    )
    readings: list[dict[str, Any]] = Field(
        default_factory=list,
        description="more settings read from the same attacked meshes: each a dict of the "
        "scheme's detection-only parameters (e.g. {statistic: tail-contrast}); the watermark "
        "is embedded and attacked once and scored with every reading",
    )

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, **self.params}


class KeysSpec(_Strict):
    correct: StrictInt = Field(1000, ge=2, description="correct keys (each embedded once per mesh)")
    wrong: StrictInt = Field(1000, ge=2, description="never-used keys, each tried on both H0 kinds")
    seed: StrictInt = Field(0, ge=0, description="derives the keys and every attack seed")
    per_task: StrictInt | None = Field(
        None,
        ge=1,
        description="keys per task (the unit of resumption and load balancing); by default "
        "sized to the run and the workers: about 24 tasks per worker, at most 120 attacked "
        "meshes per task",
    )


class AttackSpec(_Strict):
    name: StrictStr
    levels: list[LevelValue] | None = Field(
        None, min_length=1, description="attack levels; the attack's default levels if omitted"
    )
    params: dict[str, Any] = Field(default_factory=dict)


class ExecutorSpec(_Strict):
    kind: Literal["serial", "local", "dask"] = "local"
    workers: StrictInt = Field(2, ge=1)
    address: StrictStr | None = None

    @model_validator(mode="after")
    def _address_is_dasks(self) -> ExecutorSpec:
        if self.address is not None and self.kind != "dask":
            raise ValueError(f"address applies to kind: dask, not kind: {self.kind}")
        return self


class DetectorSpec(_Strict):
    n_reference: StrictInt = Field(64, ge=0, le=MAX_N_REFERENCE,
                             description="reference keys of the z-score (0: none, else at least 16)")
    p_fa: float = Field(
        1e-6, gt=0.0, lt=0.5,
        description="false-alarm rate of the trials' decision (column detected): z > Φ⁻¹(1 − p_fa), "
        "the rule of meshmark.detect with the scheme named",
    )

    @field_validator("n_reference")
    @classmethod
    def _enough_references(cls, value: int) -> int:
        if 0 < value < 16:
            raise ValueError("must be 0 (no z-scores) or at least 16")
        return value


class ExperimentConfig(_Strict):
    name: StrictStr
    description: StrictStr | None = None
    meshes: list[StrictStr] = Field(min_length=1)
    scheme: SchemeSpec | None = None
    schemes: list[SchemeSpec] | None = Field(None, min_length=1)
    keys: KeysSpec = Field(default_factory=KeysSpec)
    attacks: list[AttackSpec] = Field(
        default_factory=lambda: [AttackSpec(name=NONE_ATTACK, levels=[0])], min_length=1
    )
    executor: ExecutorSpec = Field(default_factory=ExecutorSpec)
    detector: DetectorSpec = Field(default_factory=DetectorSpec)
    paper: Literal["table1", "table2"] | None = None
    plugins: list[StrictStr] = Field(
        default_factory=list,
        description="modules (names, or .py files relative to the config) imported by the driver "
        "and every worker before the run, to register extra schemes or attacks",
    )

    @field_validator("name")
    @classmethod
    def _safe_name(cls, value: str) -> str:
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", value):
            raise ValueError("must be letters, digits, '.', '_' or '-' (it names the results dir)")
        return value

    @model_validator(mode="after")
    def _one_scheme_field(self) -> ExperimentConfig:
        if (self.scheme is None) == (self.schemes is None):
            raise ValueError("give exactly one of 'scheme' (one setting) or 'schemes' (a list)")
        return self

    @property
    def scheme_specs(self) -> list[SchemeSpec]:
        return list(self.schemes) if self.schemes is not None else [self.scheme]  # type: ignore[list-item]


# ---- resolved plan ---------------------------------------------------------------------------
class ResolvedAttack(BaseModel):
    """An attack with validated, normalised levels and all parameters."""

    name: str
    levels: list[Any]
    params: dict[str, Any]
    deterministic: bool


class ResolvedConfig(BaseModel):
    """A validated config with meshes resolved to files and attacks to registry entries."""

    path: str
    config: ExperimentConfig
    mesh_labels: list[str]
    mesh_paths: list[str]
    mesh_shipped: list[bool]
    schemes: list[dict[str, Any]]
    #: every parameter of each scheme as built, defaults included (a changed default changes
    #: the rows, so it must change the task ids)
    scheme_params: list[dict[str, Any]] = []
    #: per setting, the index of the setting whose embedding it reads: itself, or for a reading
    #: (``readings``) the setting it was listed under
    embedded_by: list[int]
    #: per setting, its name in the results (``SchemeSpec.label`` or :func:`setting_label`)
    labels: list[str]
    attacks: list[ResolvedAttack]

    @property
    def name(self) -> str:
        return self.config.name


def setting_label(scheme: dict[str, Any]) -> str:
    """A short label of a scheme setting: its name and the parameters the config gives."""
    params = " ".join(f"{k}={v}" for k, v in scheme.items() if k != "name")
    return f"{scheme['name']} {params}".strip()


def _fail(path: Path, message: str) -> ConfigError:
    return ConfigError(f"{path}: {message}")


def _pydantic_message(error: ValidationError) -> str:
    parts = []
    for item in error.errors():
        where = ".".join(str(x) for x in item["loc"]) or "<top level>"
        message = item["msg"]
        if item["type"] == "extra_forbidden":
            message = "unknown field (not allowed here)"
        elif item["type"] == "missing":
            message = "required field is missing"
        elif "input" in item and item["type"] != "value_error":
            message = f"{message} (got {item['input']!r})"
        parts.append(f"{where}: {message.removeprefix('Value error, ')}")
    return "; ".join(parts)


class _ConfigLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that reads ``6e-1`` as a number, as YAML 1.2 and the command line do
    (YAML 1.1 needs a dot: ``6.0e-1``), and refuses a key given twice in one mapping (YAML
    would keep the last silently)."""


_ConfigLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:float"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def _unique_mapping(loader: _ConfigLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"the key {key!r} is given twice (lines {seen[key] + 1} and "
                f"{key_node.start_mark.line + 1}); give it once", key_node.start_mark)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_ConfigLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """The YAML mapping in ``path`` (read as YAML 1.2 reads numbers, a repeated key refused), or a
    one-line ConfigError."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not a config file; give the YAML file (e.g. "
                          "configs/smoke.yaml)")
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=_ConfigLoader)  # noqa: S506 - safe
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise _fail(path, f"invalid YAML{where}: {problem}") from None
    if data is None:
        raise _fail(path, "the config file is empty; see configs/smoke.yaml for one to start from")
    if not isinstance(data, dict):
        raise _fail(path, f"the config must be a YAML mapping, got {type(data).__name__}")
    return data


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate the fields of a config file (no file-system or registry checks)."""
    path = Path(path)
    data = read_yaml(path)
    try:
        return ExperimentConfig.model_validate(data)
    except ValidationError as exc:
        raise _fail(path, _pydantic_message(exc)) from None


def resolve_mesh(spec: str, config_dir: Path) -> tuple[str, str]:
    """(label, file path) of a shipped mesh name or a mesh file (relative to the config, else to the
    current directory: the config's own neighbours first, wherever the run is started)."""
    from meshmark import data

    if spec in data.names():
        return spec, str(data.path(spec))
    for candidate in (config_dir / spec, Path(spec)):
        if candidate.is_file():
            return candidate.stem, str(candidate.resolve())
    raise ConfigError(
        f"mesh {spec!r} is neither a shipped mesh ({', '.join(data.names())}) nor an existing file"
    )


def attack_is_deterministic(name: str, info: Any = None) -> bool:
    """Whether an attack's result does not depend on its seed (the registry's word first)."""
    for attribute, deterministic_if in (("randomised", False), ("stochastic", False)):
        value = getattr(info, attribute, None)
        if isinstance(value, bool):
            return value is deterministic_if
    deterministic = getattr(info, "deterministic", None)
    if isinstance(deterministic, bool):
        return deterministic
    return name in DETERMINISTIC_FALLBACK


def _attack_registry():
    import attacks

    return attacks


def resolve_attack(spec: AttackSpec) -> ResolvedAttack:
    """Validate an attack spec against the registry and normalise its levels."""
    registry = _attack_registry()
    names = list(registry.attack_names())
    if spec.name not in names:
        known = ", ".join(sorted(names))
        near = did_you_mean(spec.name, names)
        raise ConfigError(f"unknown attack {spec.name!r}{near}; choose one of {known}")
    function = registry.get_attack(spec.name)
    info = getattr(function, "info", function)
    levels = list(spec.levels) if spec.levels is not None else list(getattr(info, "levels", []))
    if not levels:
        raise ConfigError(f"attack {spec.name!r}: give its levels")
    check_level = getattr(info, "check_level", None)
    if check_level is not None:
        levels = [check_level(level) for level in levels]
    params = dict(spec.params)
    check_params = getattr(info, "check_params", None)
    every = check_params(params) if check_params is not None else params
    check = getattr(info, "check", None)
    if check is not None:  # each level with the parameters: a level valid in one mode only
        for level in levels:
            check(level, every)
    if len({json.dumps(level) for level in levels}) != len(levels):
        raise ConfigError(f"attack {spec.name!r}: levels {levels!r} repeat a level")
    return ResolvedAttack(
        name=spec.name,
        levels=levels,
        params=params,
        deterministic=attack_is_deterministic(spec.name, info),
    )


def _check_meshes(paths: list[str], shipped: list[bool]) -> None:
    """Load every mesh file (the loader checks it: format, counts, NaN, indices), so that a bad
    one fails the config's validation, not a task.  The package's own meshes are known good
    (the test suite loads each) and are not read again."""
    from meshmark.io import load

    for index, (mesh_path, known) in enumerate(zip(paths, shipped, strict=True)):
        if known:
            continue
        try:
            load(mesh_path)
        except MeshmarkError as exc:
            raise ConfigError(f"meshes[{index}]: {exc}") from None


def resolve_config(
    path: str | Path, *, keys: int | None = None, check_executor: bool = True, check_meshes: bool = True,
) -> ResolvedConfig:
    """Fully validate a config before any work: fields, meshes (each loaded and checked), schemes,
    attacks.

    Parameters
    ----------
    path : str or Path
        The YAML config.
    keys : int, optional
        Override of both key counts (``keys.correct`` and ``keys.wrong``).
    check_executor : bool
        Check that the executor's packages are installed.
    check_meshes : bool
        Load every mesh (a bad file is a :class:`ConfigError` naming it).

    Raises
    ------
    ConfigError
        One line naming the config file and what is wrong.
    """
    from meshmark.schemes.base import get_scheme

    path = Path(path)
    config = load_config(path)
    if keys is not None:
        if isinstance(keys, bool) or not isinstance(keys, numbers.Integral) or keys < 2:
            raise _fail(path, f"the keys override must be an integer of at least 2, got {keys!r}")
        keys = int(keys)
        config = config.model_copy(
            update={"keys": config.keys.model_copy(update={"correct": keys, "wrong": keys})}
        )
    try:
        plugins = [resolve_plugin(spec, path.parent) for spec in config.plugins]
        config = config.model_copy(update={"plugins": plugins})
        import_plugins(config.plugins, path)
        from meshmark import data

        labels, paths = [], []
        for spec in config.meshes:
            label, mesh_path = resolve_mesh(spec, path.parent)
            labels.append(label)
            paths.append(mesh_path)
        shipped = [spec in data.names() for spec in config.meshes]
        if check_meshes:
            _check_meshes(paths, shipped)
        if len(set(paths)) != len(paths):
            raise ConfigError("meshes: the same mesh is listed twice")
        if len(set(labels)) != len(labels):
            raise ConfigError(f"meshes: two meshes share a name ({labels}); rename a file")
        schemes, scheme_params, embedded_by, setting_labels = [], [], [], []
        for index, spec in enumerate(config.scheme_specs):
            where = "scheme" if config.scheme is not None else f"schemes[{index}]"
            try:
                scheme = get_scheme(spec.name, **spec.params)
            except MeshmarkError as exc:
                raise ConfigError(f"{where}: {exc}") from None
            base = len(schemes)
            schemes.append({"name": scheme.name, **spec.params})
            scheme_params.append(dict(scheme.params))
            embedded_by.append(base)
            setting_labels.append(spec.label or setting_label(schemes[-1]))
            for r, reading in enumerate(spec.readings):
                read = _reading_scheme(scheme, spec, reading, f"{where}.readings[{r}]")
                if dict(read.params) in scheme_params[base:]:
                    raise ConfigError(f"{where}.readings[{r}]: reads the watermark as the setting or an "
                                      "earlier reading already does")
                schemes.append({"name": scheme.name, **spec.params, **reading})
                scheme_params.append(dict(read.params))
                embedded_by.append(base)
                setting_labels.append(setting_label(schemes[-1]) if spec.label is None else
                                      setting_label({"name": spec.label, **reading}))
        if len({json.dumps(s, sort_keys=True) for s in schemes}) != len(schemes):
            raise ConfigError("schemes: the same scheme setting is listed twice")
        for index, label in enumerate(setting_labels):
            if label in setting_labels[:index]:
                raise ConfigError(f"schemes: two settings are both labelled {label!r}; give each "
                                  "its own label")
        resolved_settings = [json.dumps({"name": s["name"], **p}, sort_keys=True, default=str)
                             for s, p in zip(schemes, scheme_params, strict=True)]
        for index, setting in enumerate(resolved_settings):
            if setting in resolved_settings[:index]:
                first = setting_labels[resolved_settings.index(setting)]
                raise ConfigError(f"schemes: {setting_labels[index]!r} is the setting {first!r} already is, "
                                  "once its defaults are filled in; list it once")
        attacks = []
        for index, spec in enumerate(config.attacks):
            try:
                attacks.append(resolve_attack(spec))
            except MeshmarkError as exc:
                raise ConfigError(f"attacks[{index}]: {exc}") from None
        if len({a.name for a in attacks}) != len(attacks):
            raise ConfigError("attacks: an attack is listed twice; merge its levels")
        if check_executor and config.executor.kind == "dask":
            try:
                import distributed  # noqa: F401
            except ImportError:
                raise ConfigError(
                    "executor dask needs dask.distributed: pip install 'meshmark[dask]'"
                ) from None
    except MeshmarkError as exc:
        message = str(exc)
        raise ConfigError(message if message.startswith(f"{path}:") else f"{path}: {message}") from None
    return ResolvedConfig(
        path=str(path),
        config=config,
        mesh_labels=labels,
        mesh_paths=paths,
        mesh_shipped=shipped,
        schemes=schemes,
        scheme_params=scheme_params,
        embedded_by=embedded_by,
        labels=setting_labels,
        attacks=attacks,
    )


def _reading_scheme(scheme, spec: SchemeSpec, reading: dict[str, Any], where: str):
    """The scheme of one entry of ``readings``: ``spec`` with ``reading``'s parameters, which must
    all be ones that only detection reads (so the embedding, attacks and prepared meshes are
    shared); raises ``ConfigError`` otherwise."""
    from meshmark.schemes.base import get_scheme

    allowed = scheme.detection_only_params
    if not reading:
        raise ConfigError(f"{where}: empty; give the detection parameters to change, e.g. {{statistic: ...}}")
    changed = sorted(set(reading) - allowed)
    if changed:
        can = f"only {', '.join(sorted(allowed))}" if allowed else "none in this setting"
        raise ConfigError(
            f"{where}: {', '.join(changed)} would change the embedding; a reading may set "
            f"detection-only parameters ({spec.name}: {can}); list another scheme setting instead"
        )
    try:
        read = get_scheme(spec.name, **{**spec.params, **reading})
    except MeshmarkError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    embedding = {k: v for k, v in scheme.params.items() if k not in allowed}
    if {k: v for k, v in read.params.items() if k not in allowed} != embedding:  # pragma: no cover
        raise ConfigError(f"{where}: the reading changes the embedding of {spec.name}")
    return read


def config_schema() -> dict[str, Any]:
    """The JSON schema of a YAML config (for editors that complete and check it).

    Examples
    --------
    >>> schema = config_schema()
    >>> schema["title"], "meshes" in schema["required"]
    ('meshmark experiment config', True)
    """
    schema = ExperimentConfig.model_json_schema()
    schema["title"] = "meshmark experiment config"
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}


def level_text(level: Any) -> str:
    """Canonical text of a level (``0.1``, ``5``, ``stl``), used in seeds, columns and files."""
    if level is None:
        return "none"
    if isinstance(level, float):
        if level == int(level) and math.isfinite(level):
            return repr(float(level))
        return repr(level)
    return str(level)


__all__ = [
    "AttackSpec",
    "ExperimentConfig",
    "ResolvedAttack",
    "ResolvedConfig",
    "config_schema",
    "level_text",
    "load_config",
    "resolve_config",
]
