"""Shared pieces of the replays: runners, seeds and JSON output.

Seeds: run ``i`` of every policy uses child ``i`` of ``SeedSequence(seed).spawn(n_seeds)``, and
within it the trial draws and the policy's own randomness have separate child streams, so every
policy sees the same draws for the same seed (common random numbers: the ratios are paired).
A run depends only on its seed, so results are identical whatever runs them
(:mod:`tacticli.parallel` fans runs out to processes or a Dask cluster via ``runner``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.records import NO_MORPHOLOGY, split_pair

Runner = Callable[[Callable[..., Any], Sequence[tuple[Any, ...]]], list[Any]]


def sequential(fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]]) -> list[Any]:
    """The default runner: ``[fn(*args) for args in tasks]``."""
    return [fn(*args) for args in tasks]


def spawn_seeds(seed: int | np.random.SeedSequence, n: int) -> list[np.random.SeedSequence]:
    """``n`` independent child seeds of ``seed`` (run ``i`` always gets child ``i``)."""
    if n < 1:
        raise InputError(f"expected at least 1 seed, got {n}", field="seeds")
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    return root.spawn(int(n))


def children(ss: np.random.SeedSequence, n: int) -> list[np.random.SeedSequence]:
    # spawn from a copy: spawning advances n_children_spawned, and a run must not depend on
    # whether its SeedSequence was used before (e.g. by another policy in the same process)
    fresh = np.random.SeedSequence(ss.entropy, spawn_key=ss.spawn_key, pool_size=ss.pool_size)
    return fresh.spawn(n)


def streams(ss: np.random.SeedSequence, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(c) for c in children(ss, n)]


def jsonable(obj: Any) -> Any:
    """``obj`` with NaN and infinities as None and numpy scalars/arrays as Python values."""
    if isinstance(obj, Mapping):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def movement_name(pair: str) -> str:
    mov, morph = split_pair(pair)
    return mov if morph == NO_MORPHOLOGY else pair
