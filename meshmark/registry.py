"""Registries by name: the one mechanism behind ``register_scheme`` and ``register_operator``."""

from __future__ import annotations

import os
from collections.abc import Callable


def class_registrar(store: dict[str, type], name: str) -> Callable[[type], type]:
    """A class decorator that sets ``cls.name = name`` and files the class in ``store``."""

    def wrap(cls: type) -> type:
        held = store.get(name)
        if held is not None and _origin(held) != _origin(cls):
            raise ValueError(f"{name!r} is registered already, by {held.__module__}.{held.__qualname__}; "
                             f"register {cls.__qualname__} under another name")
        cls.name = name
        store[name] = cls
        return cls

    return wrap


def _origin(cls: type) -> tuple[str, str]:
    """Where a class is defined: its qualified name and its module's file (a file imported twice,
    under two module names, defines the same class)."""
    import sys

    module = sys.modules.get(cls.__module__)
    where = getattr(module, "__file__", None) or cls.__module__
    return cls.__qualname__, os.path.realpath(where) if os.path.exists(where) else where
