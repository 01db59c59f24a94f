"""Sufficient statistics per (pair, class), stored per feature dimension.

Per (pair, class): trial count ``n``, weight sums ``W = Σw`` and ``W2 = Σw²``, and weighted
moments of ``u = x - c`` about a fixed shift ``c``: ``S1 = Σw u``, ``S2 = Σw u uᵀ``,
``Q3 = Σw (u∘u) uᵀ`` and ``Q4 = Σw (u∘u)(u∘u)ᵀ`` (elementwise squares; the fourth moments that
the Ledoit-Wolf intensity needs in any per-feature units). All are sums, so adding and removing
trials is exact. Files of version 1 held ``T3 = Σw |u|² u`` and ``T4 = Σw |u|⁴`` instead (the
contractions of Q3 and Q4 in the raw units): they are read, the contractions are not used.
"""

from __future__ import annotations

import numpy as np

from tacticli.errors import InputError

_STATS = ("n", "W", "W2", "shift", "S1", "S2", "Q3", "Q4")
_STATS_V1 = _STATS[:6]  # version 1 files: their T3, T4 are not used


def sum_width(d: int) -> int:
    """Columns of one (pair, class)'s weighted sums in ``_Group.sums``: W, W2, S1 (d), S2, Q3
    and Q4 (d x d each)."""
    return 2 + d + 3 * d * d


class _Group:
    """Mutable per-dimension storage: sufficient statistics plus derived densities.

    The weighted sums of a (pair, class) sit side by side in one row of ``sums`` (P, K,
    :func:`sum_width`), so an update adds them all in one indexed add; ``W``, ``W2``, ``S1``,
    ``S2``, ``Q3`` and ``Q4`` are views of it (writing them writes ``sums``)."""

    def __init__(self, d: int, k: int):
        self.d = d
        self.pairs: list[str] = []
        self.n = np.zeros((0, k), np.int64)
        self.shift = np.zeros((0, k, d))
        self.sums = np.zeros((0, k, sum_width(d)))
        self._views()

    def _views(self) -> None:
        s, d = self.sums, self.d
        P, K = s.shape[:2]
        o, dd = 2 + d, d * d
        self.W = s[..., 0]
        self.W2 = s[..., 1]
        self.S1 = s[..., 2:o]
        self.S2 = s[..., o : o + dd].reshape(P, K, d, d)
        self.Q3 = s[..., o + dd : o + 2 * dd].reshape(P, K, d, d)
        self.Q4 = s[..., o + 2 * dd :].reshape(P, K, d, d)

    def add_pairs(self, pairs: list[str]) -> int:
        """Append empty statistics for ``pairs``; returns the row of the first."""
        first = len(self.pairs)
        self.pairs.extend(pairs)
        for name in ("n", "shift", "sums"):
            a = getattr(self, name)
            grow = np.zeros((len(pairs), *a.shape[1:]), a.dtype)
            setattr(self, name, np.concatenate([a, grow]))
        self._views()
        return first


def add_rows(
    grp: _Group,
    r: np.ndarray | int,
    Z: np.ndarray,
    k: np.ndarray,
    w: np.ndarray | None,
    sign: float,
) -> None:
    """Add (sign +1) or remove (-1) rows ``Z`` (N, d) of classes ``k`` to group rows ``r``
    ((N,), or one int for all), with weights ``w`` (N,) (None: every weight 1, the same
    numbers as ``np.ones(N)``).

    Sums per (pair, class) over contiguous runs of rows sorted by that key: one pass for
    every pair, and no BLAS (tiny products under a threaded BLAS on a busy machine cost far
    more than they compute). Within a run rows keep their order, so the sums are the same
    numbers whether pairs come together or one at a time. Every weighted moment of a row sits
    in one row of a single array, so one ``reduceat`` sums them all (column by column, in the
    same order as one ``reduceat`` per moment would), and one indexed add, at the flat
    (pair, class) index, adds them to ``grp.sums``.
    """
    N, d = Z.shape
    if N == 0:
        return
    K = grp.n.shape[1]
    key = r * K + k  # the flat index of (pair row, class) in (P, K)
    order = np.argsort(key, kind="stable")
    key, Z = key[order], Z[order]
    edge = np.empty(N, bool)
    edge[0] = True
    np.not_equal(key[1:], key[:-1], out=edge[1:])
    starts = np.flatnonzero(edge)
    keys = key[starts]
    cnt = np.empty_like(starts)
    np.subtract(starts[1:], starts[:-1], out=cnt[:-1])
    cnt[-1] = N - starts[-1]
    n_flat = grp.n.reshape(-1)
    shift = grp.shift.reshape(-1, d)
    new = n_flat[keys] == 0
    if new.any():
        if sign < 0:
            p = grp.pairs[int(keys[new][0]) // K]
            raise InputError(
                f"pair {p!r}: cannot remove trials of a class it has none of", field="y"
            )
        # the shift only has to be near the data; the first chunk's class mean is
        shift[keys[new]] = np.add.reduceat(Z, starts, axis=0)[new] / cnt[new, None]
    dd = d * d
    if w is None and sign == 1.0:  # sw = 1: every moment is one entry of [1, u, u∘u]'s outer
        _add_unit(grp, Z - shift[key], starts, keys)
        n_flat[keys] += cnt
        return
    M = np.empty((N, 2 + d + 3 * dd))  # sw, sw w, sw u, sw u uᵀ, sw (u∘u) uᵀ, sw (u∘u)(u∘u)ᵀ
    wu = M[:, 2 : 2 + d]
    if w is None:  # sw = sign x 1 = sign, sw w = sign
        u = Z - shift[key]
        uu = u * u
        M[:, :2] = sign
        np.multiply(u, sign, out=wu)
        wuu = uu * sign
    else:
        u = Z - shift[key]
        uu = u * u
        w = w[order]
        sw = sign * w
        M[:, 0] = sw
        np.multiply(sw, w, out=M[:, 1])
        np.multiply(sw[:, None], u, out=wu)
        wuu = sw[:, None] * uu
    o = 2 + d
    np.multiply(wu[:, :, None], u[:, None, :], out=M[:, o : o + dd].reshape(N, d, d))
    np.multiply(wuu[:, :, None], u[:, None, :], out=M[:, o + dd : o + 2 * dd].reshape(N, d, d))
    np.multiply(wuu[:, :, None], uu[:, None, :], out=M[:, o + 2 * dd :].reshape(N, d, d))
    n_flat[keys] += cnt if sign > 0 else (sign * cnt).astype(np.int64)
    grp.sums.reshape(-1, M.shape[1])[keys] += np.add.reduceat(M, starts, axis=0)
    if sign > 0:  # adding weights >= 0 cannot make counts or weights negative, nor empty a class
        return
    rows = np.unique(keys // K)
    scale = np.maximum(1.0, np.abs(grp.W[rows]).max(axis=1, keepdims=True))
    bad = (grp.n[rows] < 0).any(axis=1) | (grp.W[rows] < -1e-9 * scale).any(axis=1)
    if bad.any():
        p = grp.pairs[int(rows[bad][0])]
        raise InputError(f"pair {p!r}: removed more trials than were added", field="X")
    empty = grp.n[rows] == 0
    if empty.any():  # exact zeros, not rounding residue, once a class has no trials left
        er, ec = np.nonzero(empty)
        grp.shift[rows[er], ec] = 0.0
        grp.sums[rows[er], ec] = 0.0


_UNIT_COLUMNS: dict[int, np.ndarray] = {}


def _unit_columns(d: int) -> np.ndarray:
    """Where each column of ``_Group.sums`` sits in the flattened outer product of
    ``b = [1, u, u∘u]`` (2d + 1) with itself: W = W2 = b0 b0, S1 = b0 u, S2 = u uᵀ, Q3 =
    (u∘u) uᵀ, Q4 = (u∘u)(u∘u)ᵀ."""
    if d not in _UNIT_COLUMNS:
        e = 1 + 2 * d
        u, q = np.arange(1, 1 + d), np.arange(1 + d, e)
        blocks = [[0, 0], u, (u[:, None] * e + u).ravel(), (q[:, None] * e + u).ravel()]
        blocks.append((q[:, None] * e + q).ravel())
        _UNIT_COLUMNS[d] = np.concatenate(blocks)
    return _UNIT_COLUMNS[d]


def _add_unit(grp: _Group, u: np.ndarray, starts: np.ndarray, keys: np.ndarray) -> None:
    """:func:`add_rows`' sums for rows of weight 1 added (sw = 1): with ``b = [1, u, u∘u]``
    each moment's term is one entry of ``b bᵀ`` (1 x u_j is u_j and u_i u_j is (1 x u_i) u_j,
    the same numbers as the weighted path's products), so one product and one ``reduceat``
    give them all. ``u`` (N, d) the rows less their class shift, sorted by (pair, class)."""
    N, d = u.shape
    b = np.empty((N, 1 + 2 * d))
    b[:, 0] = 1.0
    b[:, 1 : 1 + d] = u
    np.multiply(u, u, out=b[:, 1 + d :])
    outer = (b[:, :, None] * b[:, None, :]).reshape(N, -1)
    T = np.add.reduceat(outer, starts, axis=0)
    grp.sums.reshape(-1, grp.sums.shape[-1])[keys] += T[:, _unit_columns(d)]
