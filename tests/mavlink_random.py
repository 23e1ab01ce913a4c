"""Random MAVLink messages of any class of a pymavlink dialect, every field within its type's range
(for the tests of the fast paths beside pymavlink: the transport's decoder, flight-sim's packing)."""

from __future__ import annotations

import random

_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
           "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
           "int64_t": (-2**63, 2**63 - 1)}


def has_text(cls) -> bool:
    return any(t.startswith("char") for t in cls.fieldtypes)


def random_value(rng: random.Random, ftype: str):
    if ftype in ("float", "double"):
        return rng.choice([0.0, 1.5, -3.25, rng.uniform(-1e4, 1e4)])
    lo, hi = _RANGES[ftype]
    return rng.choice([0, lo, hi, rng.randint(lo, hi)])


def random_fields(rng: random.Random, cls) -> list:
    """Values for ``cls``'s fields in their declared order (a list for an array field, bytes for a text
    one); zeros are frequent, so that MAVLink 2's truncation of trailing zeros is exercised."""
    out = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if ftype.startswith("char"):
            out.append(bytes(rng.choice(b"abcxyz") for _ in range(rng.randint(1, max(1, n)))))
        else:
            out.append([random_value(rng, ftype) for _ in range(n)] if n else random_value(rng, ftype))
    return out
