"""Plugins: modules or ``.py`` files that register schemes or attacks, named by a config.

Kept apart from :mod:`experiments.config` so that a worker process imports plugins without the
config's validation machinery (pydantic)."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

from meshmark.errors import ConfigError


def resolve_plugin(spec: str, config_dir: Path) -> str:
    """A plugin entry as imported: a module name as given, a ``.py`` file as an absolute path
    (found relative to the config, else to the current directory)."""
    if not spec.endswith(".py"):
        return spec
    for candidate in (config_dir / spec, Path(spec)):
        if candidate.is_file():
            return str(candidate.resolve())
    raise ConfigError(f"plugins: no such file {spec!r} (relative to the config or the current directory)")


def import_plugins(modules: list[str], path: Path | str = "<config>") -> None:
    """Import the plugins (which register schemes or attacks): module names, or ``.py`` files."""
    import sys
    from importlib.util import module_from_spec, spec_from_file_location

    for module in modules:
        try:
            if not module.endswith(".py"):
                importlib.import_module(module)
                continue
            name = "meshmark_plugin_" + re.sub(r"\W", "_", str(Path(module).resolve()))
            if name in sys.modules:
                continue
            spec = spec_from_file_location(name, module)
            if spec is None or spec.loader is None:
                raise ImportError(f"not a Python file: {module}")
            loaded = module_from_spec(spec)
            sys.modules[name] = loaded
            try:
                spec.loader.exec_module(loaded)
            except BaseException:
                del sys.modules[name]
                raise
        except (ImportError, OSError) as exc:
            raise ConfigError(f"{path}: plugins: cannot import {module!r} ({exc})") from None
        except SyntaxError as exc:
            raise ConfigError(f"{path}: plugins: {module!r} has a syntax error at line {exc.lineno}: "
                              f"{exc.msg}") from None
        except Exception as exc:  # noqa: BLE001 - a plugin's own error, reported as the plugin's
            raise ConfigError(f"{path}: plugins: importing {module!r} raised {type(exc).__name__}: "
                              f"{exc}") from None
