"""MAVLink 2 signing keys: the file ``security.mavlink_key_file`` names, read by flight-sim and uav-agent.

The file holds either one key (64 hex digits, every vehicle's) or one ``SYSID KEY`` line per vehicle
(system id 1..255). Blank lines and ``#`` comments are skipped. A key is a secret: no message here or
in its readers ever shows one, only the file and line where something is wrong.
"""

from __future__ import annotations

import time
from pathlib import Path

from .loader import ConfigError

KEY_FIELD = "security.mavlink_key_file"
KEY_BYTES = 32
SIGNING_EPOCH_UNIX = 1420070400     # 2015-01-01 00:00 UTC


def signing_time() -> int:
    """The present in MAVLink signing time: 10 µs units since 2015-01-01, on the wall clock (both ends
    of a link stamp with it, so their timestamps are comparable)."""
    return int((time.time() - SIGNING_EPOCH_UNIX) * 100_000)


class SigningKeys:
    """The keys of one file: :meth:`for_sysid` gives a vehicle's (the single key for any sysid)."""

    def __init__(self, path: str, single: bytes | None, by_sysid: dict[int, bytes]):
        self.path, self._single, self._by_sysid = path, single, by_sysid

    @property
    def single_key(self) -> bool:
        return self._single is not None

    def for_sysid(self, sysid: int) -> bytes:
        key = self._single if self._single is not None else self._by_sysid.get(sysid)
        if key is None:
            raise ConfigError(self.path, KEY_FIELD, f"no signing key for vehicle system id {sysid}")
        return key

    def __repr__(self) -> str:   # never the keys
        return f"SigningKeys({self.path!r}, {'one key' if self._single else f'{len(self._by_sysid)} vehicles'})"


def _key(path: str, lineno: int, text: str) -> bytes:
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise ConfigError(path, KEY_FIELD, f"line {lineno}: a key is {2 * KEY_BYTES} hex digits ({KEY_BYTES} bytes)")
    if not any(key):
        # pymavlink and the autopilots take an all-zero key as "signing off".
        raise ConfigError(path, KEY_FIELD, f"line {lineno}: an all-zero key switches signing off")
    return key


def read_keys(path: str | Path) -> SigningKeys:
    """Read and check a key file; a ConfigError says what is wrong, where."""
    path = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(path, KEY_FIELD, f"cannot read the key file: {exc.__class__.__name__}") from None
    single: bytes | None = None
    by_sysid: dict[int, bytes] = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        if len(words) == 1 and single is None and not by_sysid:
            single = _key(path, lineno, words[0])
            continue
        if len(words) != 2 or single is not None:
            raise ConfigError(path, KEY_FIELD, f"line {lineno}: expected one key alone, or 'SYSID KEY' lines")
        if not words[0].isdigit() or not 1 <= int(words[0]) <= 255:
            raise ConfigError(path, KEY_FIELD, f"line {lineno}: a system id is 1..255")
        sysid = int(words[0])
        if sysid in by_sysid:
            raise ConfigError(path, KEY_FIELD, f"line {lineno}: system id {sysid} has a key already")
        by_sysid[sysid] = _key(path, lineno, words[1])
    if single is None and not by_sysid:
        raise ConfigError(path, KEY_FIELD, "the key file holds no key")
    return SigningKeys(path, single, by_sysid)


def signing_keys(config) -> SigningKeys | None:
    """The scenario's keys, or None where signing is off (no key file named)."""
    security = getattr(config, "security", None)    # test doubles of a config may lack the section
    path = security.mavlink_key_file if security is not None else ""
    return read_keys(path) if path else None


__all__ = ["KEY_FIELD", "SigningKeys", "read_keys", "signing_keys", "signing_time"]
