"""Watermark keys: any int or str, or a :class:`Key` that also records the scheme and settings it
is meant for, turned into reproducible random streams.

A key is encoded canonically (an int by its decimal digits, so ``42`` and ``"42"`` are
the same key, which is what the command line passes), hashed with SHA-256 together
with the scheme name, and the digest seeds a :class:`numpy.random.SeedSequence`.
Independent child streams are spawned for positions (angles) and labels (bits).
Values are drawn from the PCG64 raw 64-bit output, whose stream numpy fixes for
good, so the same key gives the same watermark on every machine and version.

:func:`weak_key_warning` says when a key is short or guessable; :func:`derive_seed` derives the
seeds of attacks and trials from a seed and the identity of what it seeds.

Key files
---------
``meshmark keygen OUT`` and :meth:`Key.save` write a key file: one JSON object, created with mode
0600 and never overwritten, with the fields

``meshmark_key``
    the format's version, 1;
``comment``
    a reminder of what the file is (ignored when read);
``secret``
    the secret: 256 random bits from :mod:`secrets`, as 43 URL-safe characters.  It is the key's
    canonical text, so the watermark is the one that the same text given as a plain key embeds;
``fingerprint``
    16 hex digits that name the key in reports and results without revealing it
    (:func:`key_fingerprint`); checked against the secret when the file is read;
``scheme``, ``params``
    the scheme and every one of its parameters, defaults included, as embedding resolved them;
``meshmark_version``, ``created``
    the meshmark that wrote the file, and when (UTC).

Embedding and detection with such a key take the scheme and parameters from it; a scheme or
parameter given beside it that disagrees is an error (:func:`resolve_scheme`).  A file whose
only line is a plain key (no JSON) is read as that key, with no settings.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
import unicodedata
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import ConfigError, KeyFileError, file_path

if TYPE_CHECKING:
    from .schemes import Scheme

#: the scheme of a key that records none, and of ``meshmark embed`` without ``--scheme``
DEFAULT_SCHEME = "spoa"
#: random bytes of a generated secret (256 bits; at least 128 are asked for)
SECRET_BYTES = 32
#: ``meshmark_key`` of the key files this version writes and reads
KEY_FILE_VERSION = 1
#: largest key file read, bytes
MAX_KEY_FILE_BYTES = 1 << 20
_KEY_FILE_FIELDS = ("meshmark_key", "comment", "secret", "fingerprint", "scheme", "params",
                    "meshmark_version", "created")
_EXISTS = ("{path}: exists; a key file is never overwritten: choose another path, or delete the old file "
           "first (meshes marked with its key can then not be checked)")
_COMMENT = ("a meshmark watermark key: keep it secret (whoever has it can detect the mark and try to remove "
            "it); embed and detect read the scheme and parameters from it")


class Key:
    """A watermark key: a secret and, optionally, the scheme and settings it is meant for.

    A key made by :meth:`generate` (or ``meshmark keygen``) or read by :meth:`load` from a key file
    records the scheme and every parameter, resolved to its value; :func:`meshmark.embed` and
    :func:`meshmark.detect` then need no scheme argument.  Its text (:attr:`secret`) is what the
    schemes hash: the watermark is the one the same text gives as a plain ``str`` key.

    Parameters
    ----------
    secret : int or str
        The secret.
    scheme : str, optional
        The scheme the key is meant for; None: a key without settings.
    params : dict, optional
        Scheme parameters (with ``scheme`` only); the others take their defaults.

    Examples
    --------
    >>> import os, tempfile
    >>> key = Key.generate(scheme="spoa", t_deg=1.0)
    >>> key.scheme, key.params["t_deg"], key.params["b"], len(key.secret) >= 22
    ('spoa', 1.0, 0.6, True)
    >>> path = os.path.join(tempfile.mkdtemp(), "my.key")
    >>> key.save(path)
    >>> oct(os.stat(path).st_mode & 0o777), Key.load(path) == key
    ('0o600', True)
    >>> "secret" in repr(key) or key.secret in repr(key)
    False
    """

    def __init__(self, secret: int | str, scheme: str | None = None, params: dict[str, Any] | None = None, *,
                 version: str | None = None, created: str | None = None, path: str | None = None) -> None:
        if isinstance(secret, Key):
            raise ConfigError("Key(secret): the secret is an int or a str, not a Key")
        self.secret = canonical_key(secret)
        if scheme is None and params:
            raise ConfigError("Key: parameters need a scheme (Key(secret, scheme=..., params=...))")
        self.scheme = scheme
        self.params: dict[str, Any] | None = None
        if scheme is not None:
            from .schemes import get_scheme

            self.params = dict(get_scheme(scheme, **dict(params or {})).params)
        self.version = version
        self.created = created
        #: the file the key was read from, if any (named in messages)
        self.path = path

    # ---- making and naming keys ---------------------------------------------------------------
    @classmethod
    def generate(cls, scheme: str = DEFAULT_SCHEME, **params: Any) -> Key:
        """A new key: a random secret of 256 bits (:func:`secrets.token_urlsafe`) for ``scheme`` with
        ``params`` (every other parameter at its default; all checked now)."""
        from . import __version__

        if not isinstance(scheme, str):  # None would make a key that records no settings
            raise ConfigError(f"Key.generate needs a scheme name, got {scheme!r}; e.g. "
                              f"Key.generate(scheme={DEFAULT_SCHEME!r})")
        created = datetime.now(timezone.utc).isoformat(timespec="seconds")
        return cls(secrets.token_urlsafe(SECRET_BYTES), scheme, params, version=__version__, created=created)

    @property
    def fingerprint(self) -> str:
        """16 hex digits that tell keys apart without revealing them (:func:`key_fingerprint`)."""
        return key_fingerprint(self.secret)

    @property
    def settings(self) -> tuple[str, dict[str, Any]] | None:
        """``(scheme, params)`` the key records, or None."""
        return None if self.scheme is None else (self.scheme, dict(self.params or {}))

    def build_scheme(self) -> Scheme:
        """The scheme the key records, with its parameters."""
        if self.scheme is None:
            raise ConfigError(f"the key {self.fingerprint} records no scheme; give one")
        from .schemes import get_scheme

        return get_scheme(self.scheme, **(self.params or {}))

    def describe(self) -> str:
        """``key <fingerprint> for <scheme> (<params>)``: what the key is, without its secret."""
        if self.scheme is None:
            return f"key {self.fingerprint}"
        params = " ".join(f"{k}={_text(v)}" for k, v in (self.params or {}).items())
        return f"key {self.fingerprint} for {self.scheme} ({params})"

    def __repr__(self) -> str:
        return f"Key(scheme={self.scheme!r}, fingerprint={self.fingerprint!r})"

    def _identity(self) -> tuple:
        return self.secret, self.scheme, json.dumps(self.params, sort_keys=True, default=list)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Key) and self._identity() == other._identity()

    def __hash__(self) -> int:
        return hash(self._identity())

    # ---- key files ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The key file's fields (the secret included)."""
        from . import __version__

        return {
            "meshmark_key": KEY_FILE_VERSION,
            "comment": _COMMENT,
            "secret": self.secret,
            "fingerprint": self.fingerprint,
            "scheme": self.scheme,
            "params": self.params,
            "meshmark_version": self.version or __version__,
            "created": self.created or datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the key file ``path``: created with mode 0600, complete or not at all, and never
        over an existing file (:class:`~meshmark.errors.KeyFileError`)."""
        path = file_path(path, "a key file", KeyFileError)
        if path.exists() or path.is_symlink():
            raise KeyFileError(_EXISTS.format(path=path))
        if not path.parent.is_dir():
            raise KeyFileError(f"{path}: the directory {str(path.parent)!r} does not exist; create it first")
        text = json.dumps(self.to_dict(), indent=2, default=list) + "\n"
        _write_new(path, text.encode("utf-8"))

    @classmethod
    def load(cls, path: str | os.PathLike) -> Key:
        """Read a key file written by :meth:`save` (or ``meshmark keygen``), or a plain key file (its
        one line is the key, which then records no settings; a file of more lines, a mesh for one,
        is refused).

        Raises
        ------
        KeyFileError
            The file cannot be read, is empty, is not a valid key file (a field missing, unknown or
            of the wrong type, the fingerprint does not match the secret), or its parameters are
            not valid for its scheme.
        """
        path = file_path(path, "a key file", KeyFileError)
        try:
            if path.exists() and not path.is_file():  # a FIFO or a device would block or never end
                raise KeyFileError(f"{path}: not a regular file; give the key file itself")
            if path.stat().st_size > MAX_KEY_FILE_BYTES:
                raise KeyFileError(f"{path}: larger than {MAX_KEY_FILE_BYTES} bytes; not a key file")
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise KeyFileError(f"{path}: no such key file; make one with meshmark keygen {path}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise KeyFileError(f"{path}: cannot read the key file ({exc.__class__.__name__})") from None
        stripped = text.strip()
        if not stripped:
            raise KeyFileError(f"{path}: the key file is empty; put the key on its first line, or make one "
                               "with meshmark keygen")
        if not stripped.startswith("{"):
            lines = [line for line in stripped.splitlines() if line.strip()]
            if len(lines) > 1:  # a mesh, a README: never a key by accident
                raise KeyFileError(f"{path}: not a key file: a plain key file holds the key alone on one "
                                   f"line, and this file has {len(lines)} lines; give the key file, or make "
                                   "one with meshmark keygen")
            return cls(lines[0].strip(), path=str(path))
        try:
            fields = json.loads(text)
        except json.JSONDecodeError as exc:
            raise KeyFileError(f"{path}: not a valid key file: invalid JSON at line {exc.lineno}, column "
                               f"{exc.colno} ({exc.msg}); make a new one with meshmark keygen") from None
        return cls._from_fields(fields, path)

    @classmethod
    def _from_fields(cls, fields: Any, path: Path) -> Key:
        def bad(problem: str) -> KeyFileError:
            return KeyFileError(f"{path}: not a valid key file: {problem}")

        if not isinstance(fields, dict) or fields.get("meshmark_key") != KEY_FILE_VERSION:
            raise bad(f'it must be a JSON object with "meshmark_key": {KEY_FILE_VERSION}')
        from .params import did_you_mean

        for name in fields:
            if name not in _KEY_FILE_FIELDS:
                raise bad(f"unknown field {name!r}{did_you_mean(name, _KEY_FILE_FIELDS)}; the fields are "
                          f"{', '.join(_KEY_FILE_FIELDS)}")
        plain = fields.get("scheme") is None and not fields.get("params")  # a key without settings
        for name, kind in (("secret", str), ("scheme", str), ("params", dict)):
            if plain and name != "secret":
                continue
            if not isinstance(fields.get(name), kind) or (kind is str and not fields[name]):
                what = "a non-empty text" if kind is str else "an object"
                raise bad(f"{name!r} must be {what}")
        for name in ("fingerprint", "meshmark_version", "created", "comment"):
            if name in fields and not isinstance(fields[name], str):
                raise bad(f"{name!r} must be a text")
        try:
            key = cls(fields["secret"], fields.get("scheme"), fields.get("params"),
                      version=fields.get("meshmark_version"), created=fields.get("created"), path=str(path))
        except ConfigError as exc:
            raise KeyFileError(f"{path}: {exc}") from None
        if "fingerprint" in fields and fields["fingerprint"] != key.fingerprint:
            raise bad("its fingerprint does not match its secret (the file was changed)")
        return key


#: what every function that takes a key accepts: an int, a str or a :class:`Key`
KeyLike = int | str | Key


def _text(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(_text(v) for v in value)
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_text(v)}" for k, v in value.items()) + "}"
    return "none" if value is None else str(value)


def _write_new(path: Path, data: bytes) -> None:
    """Create ``path`` with ``data`` and mode 0600, complete or not at all, never over a file that
    exists: written to a temporary name, then hard-linked into place (a link fails on an existing
    name), where links are not available created exclusively."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    fd = os.open(temporary, flags, 0o600)
    try:
        with os.fdopen(fd, "wb") as handle:
            os.fchmod(handle.fileno(), 0o600)
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        try:
            os.link(temporary, path)
        except FileExistsError:
            raise KeyFileError(_EXISTS.format(path=path)) from None
        except OSError:  # no hard links here: create the file exclusively
            try:
                fd = os.open(path, flags, 0o600)
            except FileExistsError:
                raise KeyFileError(_EXISTS.format(path=path)) from None
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
    finally:
        temporary.unlink(missing_ok=True)


def resolve_scheme(
    key: KeyLike,
    scheme: str | Scheme | None = None,
    params: dict[str, Any] | None = None,
    *,
    detecting: bool = False,
    given_text: Callable[[str, Any], str] | None = None,
) -> Scheme:
    """The scheme to embed or detect ``key`` with.

    A key that records settings (a :class:`Key` from :meth:`Key.generate` or a key file) gives the
    scheme and parameters: ``scheme`` may be left out, and a scheme or parameter given that
    disagrees with the key is a :class:`~meshmark.errors.KeyFileError` naming both values (at
    detection, the scheme's detection-only parameters may differ).  Any other key takes
    ``scheme`` (default :data:`DEFAULT_SCHEME`) and ``params``.  A parameter given that the
    setting does not read (:attr:`Scheme.unread_params`) is an error, and a recorded parameter
    that follows another (:attr:`Scheme.DETECTION_FOLLOWS`: ``thresholds`` follows ``statistic``)
    is not carried when that other one is given a new value.  ``given_text(name, value)`` words a
    given setting in the message (default ``name=value``; the command line names its flags).

    Examples
    --------
    >>> key = Key("alice-0123456789", "spoa", {"t_deg": 1.0})
    >>> resolve_scheme(key).params["t_deg"], resolve_scheme("alice-0123456789").params["t_deg"]
    (1.0, 1.4)
    >>> resolve_scheme(key, params={"t_deg": 1.4})
    Traceback (most recent call last):
    ...
    meshmark.errors.KeyFileError: t_deg=1.4 disagrees with the key, which records t_deg = 1; leave it \
out (the key sets the scheme and its parameters), or make a new key with meshmark keygen
    """
    from .params import show
    from .schemes import Scheme, get_scheme

    params = dict(params or {})
    if isinstance(scheme, Scheme) and params:
        raise ConfigError("pass parameters either to the scheme instance or here, not both")
    word = given_text or (lambda n, v: f"scheme {v!r}" if n == "scheme" else f"{n}={show(v)}")

    def refuse_unread(built: Scheme) -> Scheme:
        unread = sorted(set(params) & set(built.unread_params))
        if unread:
            raise ConfigError(f"{word(unread[0], params[unread[0]])} has no effect: "
                              f"{built.unread_params[unread[0]]}; leave it out")
        return built

    recorded = key.settings if isinstance(key, Key) else None
    if recorded is None:
        if isinstance(scheme, Scheme):
            return scheme
        return refuse_unread(get_scheme(scheme or DEFAULT_SCHEME, **params))
    name, recorded_params = recorded
    where = f"the key file {key.path}" if key.path else "the key"

    def conflict(setting: str, given: Any, kept: Any) -> KeyFileError:
        kept_text = kept if setting == "scheme" else show(kept)
        return KeyFileError(f"{word(setting, given)} disagrees with {where}, which records {setting} = "
                            f"{kept_text}; leave it out (the key sets the scheme and its parameters), or "
                            "make a new key with meshmark keygen")

    wanted = scheme.name if isinstance(scheme, Scheme) else (scheme or name)
    if wanted != name:
        raise conflict("scheme", wanted, name)
    carried = dict(recorded_params)
    if not isinstance(scheme, Scheme):
        from .schemes.base import scheme_class

        for follower, leader in scheme_class(name).DETECTION_FOLLOWS.items():
            if leader in params and params[leader] != recorded_params.get(leader) and follower not in params:
                carried.pop(follower, None)  # another statistic: its own default thresholds
    built = scheme if isinstance(scheme, Scheme) else refuse_unread(get_scheme(name, **{**carried, **params}))
    free = built.detection_only_params if detecting else frozenset()
    now = built.params
    for setting in sorted((set(now) | set(recorded_params)) - free):
        if now.get(setting) != recorded_params.get(setting):
            raise conflict(setting, params.get(setting, now.get(setting)), recorded_params.get(setting))
    return built


def canonical_key(key: KeyLike) -> str:
    """The canonical text of a key (ints by their decimal digits, NFC-normalised str; a
    :class:`Key`'s secret)."""
    if isinstance(key, Key):
        return key.secret
    if isinstance(key, bool) or not isinstance(key, (int, str, np.integer)):
        raise ConfigError(f"a key must be an int, a str or a meshmark.Key, got {type(key).__name__}")
    if isinstance(key, str):
        if key == "":
            raise ConfigError("the key is empty; give a non-empty string or an int")
        return unicodedata.normalize("NFC", key)
    return str(int(key))


def key_digest(scheme: str, key: KeyLike) -> bytes:
    """SHA-256 of the canonical byte encoding of ``(scheme, key)``."""
    payload = b"meshmark-key-v1\x00" + scheme.encode() + b"\x00" + canonical_key(key).encode()
    return hashlib.sha256(payload).digest()


def key_fingerprint(key: KeyLike, salt: str = "meshmark") -> str:
    """A short salted hash that tells keys apart without revealing them."""
    digest = hashlib.sha256(f"{salt}\x00{canonical_key(key)}".encode()).hexdigest()
    return digest[:16]


class KeyStream:
    """A reproducible stream of uniform numbers from one PCG64 child generator."""

    def __init__(self, seed: np.random.SeedSequence) -> None:
        self._bits = np.random.PCG64(seed)

    def uniform(self, size: int) -> np.ndarray:
        """``size`` floats uniform in [0, 1), 53 bits each."""
        raw = self._bits.random_raw(int(size))
        return (raw >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)

    def signs(self, size: int) -> np.ndarray:
        """``size`` values in {−1, +1} (int8), equally likely."""
        raw = self._bits.random_raw(int(size))
        return np.where(raw >> np.uint64(63), 1, -1).astype(np.int8)


def key_streams(scheme: str, key: KeyLike) -> tuple[KeyStream, KeyStream]:
    """The (positions, labels) streams of a key for a scheme.

    Examples
    --------
    >>> positions, labels = key_streams("spoa", "alice-2026")
    >>> float(positions.uniform(1)[0]) == float(key_streams("spoa", "alice-2026")[0].uniform(1)[0])
    True
    """
    entropy = int.from_bytes(key_digest(scheme, key), "big")
    positions, labels = np.random.SeedSequence(entropy).spawn(2)
    return KeyStream(positions), KeyStream(labels)


def derive_seed(*parts) -> int:
    """A 32-bit seed from a seed and the identity of what it seeds (deterministic).

    The parts are joined as text and hashed with SHA-256: an attack chain seeds step ``i``
    with ``derive_seed(seed, i)``, a sweep seeds each attacked mesh with its config seed, the
    mesh's kind, the key, the attack and the level.

    Examples
    --------
    >>> derive_seed(0, 1) == derive_seed(0, 1) != derive_seed(0, 2)
    True
    >>> derive_seed(3, "marked", "k", "noise", "0.5") < 2**32
    True
    """
    text = "\x1f".join(str(p) for p in parts).encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:4], "big")


def reference_keys(count: int, salt: str = "meshmark-reference") -> list[str]:
    """Fixed keys used to estimate a suspect mesh's null distribution."""
    return [f"{salt}-{i}" for i in range(int(count))]


# ---- key strength ------------------------------------------------------------------------------

#: minimum length of a key that is not flagged as short
MIN_KEY_LENGTH = 12
#: all-digit keys shorter than this are guessable (20 digits ~ 66 bits)
MIN_DIGIT_KEY_LENGTH = 20

_COMMON_WORDS = frozenset(
    """
    password passwd pass pwd secret secrets test tests testing tester key keys mykey
    watermark mark meshmark mesh model bunny admin root user guest login letmein welcome
    hello world qwerty qwertz azerty asdf asdfgh zxcv abc abcd abcdef abcdefg iloveyou
    love monkey dragon master shadow sunshine princess football baseball default
    changeme example sample demo foo bar baz foobar spam eggs alice bob carol eve
    owner private public token copyright me my the a an
    """.split()
)
_LONGEST_WORD = max(len(word) for word in _COMMON_WORDS)


def _is_common_phrase(letters: str) -> bool:
    """True if ``letters`` is a concatenation of common words ("mysecretkey")."""
    n = len(letters)
    if n == 0:
        return False
    reachable = [True] + [False] * n
    for end in range(1, n + 1):
        for start in range(max(0, end - _LONGEST_WORD), end):
            if reachable[start] and letters[start:end] in _COMMON_WORDS:
                reachable[end] = True
                break
    return reachable[n]


def weak_key_warning(key: KeyLike) -> str | None:
    """A one-line warning if ``key`` is short or guessable, else ``None``.

    Flags integers and all-digit keys of fewer than 20 digits, keys shorter than 12
    characters, keys with fewer than 5 distinct characters, and keys made of common
    words ("password", "secret", "test", ...) plus digits or punctuation.  The
    warning never repeats the key.  A key's strength is what stops someone from
    trying likely keys on a marked mesh and claiming it; detection itself works with
    any key.

    Examples
    --------
    >>> weak_key_warning("p7Zq-Lm2x-9Rwe-Tk4b") is None
    True
    >>> print(weak_key_warning(42).split(";")[0])
    the watermark key is a small number (2 digits): anyone can try every such key
    >>> weak_key_warning("Secret-2026!") is not None
    True
    >>> weak_key_warning("correct horse battery staple") is None
    True
    """
    advice = (
        'use at least 12 random characters, e.g. python -c "import secrets; '
        'print(secrets.token_urlsafe(16))"'
    )
    if isinstance(key, Key):
        key = key.secret
    if isinstance(key, bool):
        return None  # not a key at all; canonical_key reports it
    if isinstance(key, int):
        text = str(key).lstrip("-")
        if len(text) < MIN_DIGIT_KEY_LENGTH:
            return (
                f"the watermark key is a small number ({len(text)} digits): anyone can try "
                f"every such key; {advice}"
            )
        return None
    if not isinstance(key, str):
        return None
    text = key.strip()
    if text.isdigit() and len(text) < MIN_DIGIT_KEY_LENGTH:
        return (
            f"the watermark key is only digits ({len(text)} of them): anyone can try every "
            f"such key; {advice}"
        )
    if len(text) < MIN_KEY_LENGTH:
        return f"the watermark key is short ({len(text)} characters); {advice}"
    if len(set(text.lower())) < 5:
        return f"the watermark key repeats a few characters ({len(set(text))} distinct); {advice}"
    letters = re.sub(r"[^a-z]", "", text.lower())
    if _is_common_phrase(letters):
        return (
            "the watermark key is made of common words plus digits or punctuation, which are "
            f"tried first when guessing; {advice}"
        )
    return None
