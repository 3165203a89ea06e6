"""Detection with a key that names no scheme: the built-in schemes tried in turn.

A plain key (a string or an integer, not a :class:`~meshmark.keys.Key` that records its settings)
says nothing of the scheme it was embedded with.  Read with the default scheme alone, a mesh that
``spoa-robust`` marked would read "not marked".  :func:`detect_any` tries each scheme of
:data:`SEARCHED_SCHEMES` with its defaults and stops at the first that finds the mark; each is
decided at ``p_fa / len(schemes)`` (Bonferroni), so that ``p_fa`` still bounds the chance that an
unmarked mesh reads as marked by any of them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

from .errors import ConfigError, MeshmarkError
from .keys import DEFAULT_SCHEME, Key, KeyLike
from .mesh import Mesh
from .schemes import DetectionResult, Scheme, get_scheme, scheme_names
from .schemes.base import check_detection_args

#: the schemes a plain key is read with, in this order: every built-in scheme, the default first, then
#: the decimation-robust mark, the paper's first scheme and the two noise-robust comparison schemes
#: (a plugin's scheme is read only when named)
SEARCHED_SCHEMES: tuple[str, ...] = (DEFAULT_SCHEME, "spoa-robust", "poa", "cho-1", "cho-2")


def reads_every_scheme(key: KeyLike, scheme: object = None, params: object = None) -> bool:
    """Whether a detection of ``key`` searches (:func:`detect_any`): no scheme and no parameters
    given, and a key that records no settings.

    Examples
    --------
    >>> from meshmark.keys import Key
    >>> reads_every_scheme("plain-key"), reads_every_scheme("plain-key", "spoa")
    (True, False)
    >>> reads_every_scheme(Key("plain-key", "spoa", {}))
    False
    """
    return scheme is None and not params and not (isinstance(key, Key) and key.settings)


def detect_any(
    mesh: Mesh,
    key: KeyLike,
    schemes: Sequence[str] = SEARCHED_SCHEMES,
    *,
    n_reference: int,
    p_fa: float,
) -> DetectionResult:
    """Detect ``key`` with each scheme of ``schemes`` (its defaults) until one finds the mark.

    Each scheme decides at ``p_fa / len(schemes)``; the result is the first that detects, else the
    first scheme's.  Its ``p_fa`` is the whole search's, its ``threshold`` the per-scheme one, its
    p-values the per-scheme ones times ``len(schemes)`` (at most 1), and ``details`` says
    what was tried: ``searched`` (the schemes read, in order), ``per_scheme_p_fa`` and, for a
    scheme that cannot read this mesh, ``search_errors``.

    Parameters
    ----------
    mesh : Mesh
        The suspect mesh.
    key : int or str
        A key without recorded settings.
    schemes : sequence of str
        Registered scheme names, tried in order; the first one's errors are raised.
    n_reference, p_fa : int, float
        As for :meth:`Scheme.detect`; ``p_fa`` is the whole search's false-alarm rate.

    Examples
    --------
    >>> import meshmark
    >>> mesh = meshmark.data.load("bunny-small")
    >>> marked, _ = meshmark.embed(mesh, "plain-key-0123456789", scheme="spoa")
    >>> result = detect_any(marked, "plain-key-0123456789", n_reference=64, p_fa=1e-6)
    >>> result.scheme, result.detected, result.details["searched"]
    ('spoa', True, ['spoa'])
    """
    check_detection_args(p_fa, n_reference)  # here: each scheme is asked for p_fa / len(schemes)
    names = list(dict.fromkeys(schemes))
    if not names:
        raise ConfigError("detect_any needs at least one scheme to try")
    unknown = [name for name in names if name not in scheme_names()]
    if unknown:  # before any detection: a misspelt name is not a scheme that "cannot read the mesh"
        raise ConfigError(f"unknown scheme {unknown[0]!r}; registered: {', '.join(scheme_names())}")
    per_scheme = p_fa / len(names)
    searched: list[str] = []
    errors: dict[str, str] = {}
    first = found = None
    for index, name in enumerate(names):
        try:
            result = get_scheme(name).detect(mesh, key, n_reference=n_reference, p_fa=per_scheme)
        except MeshmarkError as error:
            if index == 0:
                raise
            errors[name] = str(error)  # e.g. too few vertices for this scheme: the others still read
            continue
        searched.append(name)
        first = first or result
        if result.detected:
            found = result
            break
    chosen = found or first
    details = {**chosen.details, "searched": searched, "per_scheme_p_fa": per_scheme}
    if errors:
        details["search_errors"] = errors
    return dataclasses.replace(  # the p-values of the whole search (Bonferroni)
        chosen, p_fa=p_fa, p_value=min(1.0, chosen.p_value * len(names)),
        p_value_empirical=min(1.0, chosen.p_value_empirical * len(names)), details=details)


def settings_to_give(scheme: Scheme) -> dict[str, Any]:
    """What a detection with a plain key must be told to read the mark that ``scheme`` embeds.

    Empty when the search of :func:`detect_any` reads it (a scheme of :data:`SEARCHED_SCHEMES` at
    its defaults); otherwise the scheme's name (``"scheme"``) and every parameter that differs from
    the scheme's default, as the embedding used them (every parameter, for a scheme instance whose
    name is not registered).

    Examples
    --------
    >>> from meshmark import get_scheme
    >>> settings_to_give(get_scheme("spoa")), settings_to_give(get_scheme("spoa", b=0.6))
    ({}, {})
    >>> settings_to_give(get_scheme("spoa", operator="bezier", t_deg=1.0))
    {'scheme': 'spoa', 't_deg': 1.0, 'operator': 'bezier'}
    """
    defaults = get_scheme(scheme.name).params if scheme.name in scheme_names() else {}
    differing = {name: value for name, value in scheme.params.items()
                 if name not in defaults or defaults[name] != value}
    if scheme.name in SEARCHED_SCHEMES and not differing:
        return {}
    return {"scheme": scheme.name, **differing}


def plain_key_note(
    key: KeyLike,
    scheme: Scheme,
    given_text: Callable[[str, Any], str] | None = None,
    keeping: str = "a key that records them (meshmark.Key.generate)",
    separator: str = ", ",
) -> str | None:
    """For a mark embedded with ``key`` by ``scheme``: what a detection given the key alone would
    miss, as a sentence, or None when it finds the mark (the key records its settings, or
    :func:`detect_any` reads them).  ``given_text(name, value)`` words a setting (default
    ``name=value``, joined by ``separator``); ``keeping`` says how to keep the settings with the key
    (``{given}`` in it: the settings as worded).

    Examples
    --------
    >>> from meshmark import get_scheme
    >>> plain_key_note("plain-key-0123456789", get_scheme("spoa")) is None
    True
    >>> print(plain_key_note("plain-key-0123456789", get_scheme("spoa", t_deg=1.0)))
    a plain key records no settings, and a detection given the key alone reads each built-in scheme \
at its defaults: detect this mark with scheme='spoa', t_deg=1, or use a key that records them \
(meshmark.Key.generate)
    """
    if isinstance(key, Key) and key.settings:
        return None
    settings = settings_to_give(scheme)
    if not settings:
        return None
    if scheme.name not in scheme_names():
        return (f"a plain key records no settings, and no detection reads {scheme.name!r}, which is not a "
                "registered scheme, unless it is given: detect this mark with the same scheme")
    from .params import show

    word = given_text or (lambda name, value: f"{name}={show(value)}")
    given = separator.join(word(name, value) for name, value in settings.items())
    return ("a plain key records no settings, and a detection given the key alone reads each built-in "
            f"scheme at its defaults: detect this mark with {given}, or use {keeping.format(given=given)}")


__all__ = ["SEARCHED_SCHEMES", "detect_any", "plain_key_note", "reads_every_scheme", "settings_to_give"]
