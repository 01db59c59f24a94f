"""Seeds of the simulated rigs: one generator per trial, keyed by names, so a trial does not
depend on which other trials are simulated (and the same seed gives byte-identical files)."""

from __future__ import annotations

import zlib

import numpy as np

from tacticli.errors import InputError


def stable_hash(key: object) -> int:
    """A hash of ``str(key)`` that is the same in every process (unlike ``hash``)."""
    return zlib.crc32(str(key).encode())


def keyed_rng(seed: int, *keys: object) -> np.random.Generator:
    """A generator for ``seed`` and the names ``keys``."""
    return np.random.default_rng([seed, *(stable_hash(k) for k in keys)])


def seed_of(seed: int | np.random.Generator) -> int:
    """A non-negative int seed (drawn from a Generator if one is given)."""
    if isinstance(seed, np.random.Generator):
        return int(seed.integers(0, 2**63 - 1))
    if isinstance(seed, bool | float) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"expected a non-negative integer seed, got {seed!r}", field="seed")
    return int(seed)
