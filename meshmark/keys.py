"""Watermark keys: any int or str, turned into reproducible random streams.

A key is encoded canonically (an int by its decimal digits, so ``42`` and ``"42"`` are
the same key, which is what the command line passes), hashed with SHA-256 together
with the scheme name, and the digest seeds a :class:`numpy.random.SeedSequence`.
Independent child streams are spawned for positions (angles) and labels (bits).
Values are drawn from the PCG64 raw 64-bit output, whose stream numpy fixes for
good, so the same key gives the same watermark on every machine and version.

:func:`weak_key_warning` says when a key is short or guessable; :func:`derive_seed` derives the
seeds of attacks and trials from a seed and the identity of what it seeds.
"""

from __future__ import annotations

import hashlib
import re
import unicodedata

import numpy as np

from .errors import ConfigError

Key = int | str


def canonical_key(key: Key) -> str:
    """The canonical text of a key (ints by their decimal digits, NFC-normalised str)."""
    if isinstance(key, bool) or not isinstance(key, (int, str, np.integer)):
        raise ConfigError(f"a key must be an int or a str, got {type(key).__name__}")
    if isinstance(key, str):
        if key == "":
            raise ConfigError("the key is empty; give a non-empty string or an int")
        return unicodedata.normalize("NFC", key)
    return str(int(key))


def key_digest(scheme: str, key: Key) -> bytes:
    """SHA-256 of the canonical byte encoding of ``(scheme, key)``."""
    payload = b"meshmark-key-v1\x00" + scheme.encode() + b"\x00" + canonical_key(key).encode()
    return hashlib.sha256(payload).digest()


def key_fingerprint(key: Key, salt: str = "meshmark") -> str:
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


def key_streams(scheme: str, key: Key) -> tuple[KeyStream, KeyStream]:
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


def weak_key_warning(key: int | str) -> str | None:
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
