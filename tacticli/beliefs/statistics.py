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
_SUMS = ("W", "W2", "S1", "S2", "Q3", "Q4")  # weighted sums (zeroed with their class)


class _Group:
    """Mutable per-dimension storage: sufficient statistics plus derived densities."""

    def __init__(self, d: int, k: int):
        self.d = d
        self.pairs: list[str] = []
        self.n = np.zeros((0, k), np.int64)
        self.W = np.zeros((0, k))
        self.W2 = np.zeros((0, k))
        self.shift = np.zeros((0, k, d))
        self.S1 = np.zeros((0, k, d))
        self.S2 = np.zeros((0, k, d, d))
        self.Q3 = np.zeros((0, k, d, d))
        self.Q4 = np.zeros((0, k, d, d))

    def add_pairs(self, pairs: list[str]) -> int:
        """Append empty statistics for ``pairs``; returns the row of the first."""
        first = len(self.pairs)
        self.pairs.extend(pairs)
        for name in _STATS:
            a = getattr(self, name)
            grow = np.zeros((len(pairs), *a.shape[1:]), a.dtype)
            setattr(self, name, np.concatenate([a, grow]))
        return first


def add_rows(
    grp: _Group, r: np.ndarray, Z: np.ndarray, k: np.ndarray, w: np.ndarray, sign: float
) -> None:
    """Add (sign +1) or remove (-1) rows ``Z`` (N, d) of classes ``k`` to group rows ``r``.

    Sums per (pair, class) over contiguous runs of rows sorted by that key: one pass for
    every pair, and no BLAS (tiny products under a threaded BLAS on a busy machine cost far
    more than they compute). Within a run rows keep their order, so the sums are the same
    numbers whether pairs come together or one at a time. Every weighted moment of a row sits
    in one row of a single array, so one ``reduceat`` sums them all (column by column, in the
    same order as one ``reduceat`` per moment would).
    """
    N, d = Z.shape
    if N == 0:
        return
    K = grp.n.shape[1]
    key = r * K + k
    order = np.argsort(key, kind="stable")
    key, Z, w = key[order], Z[order], w[order]
    edge = np.empty(N, bool)
    edge[0] = True
    np.not_equal(key[1:], key[:-1], out=edge[1:])
    starts = np.flatnonzero(edge)
    cnt = np.diff(np.append(starts, N))
    rr, cls = np.divmod(key[starts], K)
    new = grp.n[rr, cls] == 0
    if new.any():
        if sign < 0:
            p = grp.pairs[int(rr[new][0])]
            raise InputError(
                f"pair {p!r}: cannot remove trials of a class it has none of", field="y"
            )
        # the shift only has to be near the data; the first chunk's class mean is
        mean = np.add.reduceat(Z, starts, axis=0)[new] / cnt[new, None]
        grp.shift[rr[new], cls[new]] = mean
    u = Z - np.repeat(grp.shift[rr, cls], cnt, axis=0)
    uu = u * u
    sw = sign * w
    dd = d * d
    M = np.empty((N, 2 + d + 3 * dd))  # sw, sw w, sw u, sw u uᵀ, sw (u∘u) uᵀ, sw (u∘u)(u∘u)ᵀ
    M[:, 0] = sw
    np.multiply(sw, w, out=M[:, 1])
    wu = M[:, 2 : 2 + d]
    np.multiply(sw[:, None], u, out=wu)
    o = 2 + d
    np.multiply(wu[:, :, None], u[:, None, :], out=M[:, o : o + dd].reshape(N, d, d))
    wuu = sw[:, None] * uu
    np.multiply(wuu[:, :, None], u[:, None, :], out=M[:, o + dd : o + 2 * dd].reshape(N, d, d))
    np.multiply(wuu[:, :, None], uu[:, None, :], out=M[:, o + 2 * dd :].reshape(N, d, d))
    T = np.add.reduceat(M, starts, axis=0)
    G = len(starts)
    grp.n[rr, cls] += (sign * cnt).astype(np.int64)
    grp.W[rr, cls] += T[:, 0]
    grp.W2[rr, cls] += T[:, 1]
    grp.S1[rr, cls] += T[:, 2:o]
    grp.S2[rr, cls] += T[:, o : o + dd].reshape(G, d, d)
    grp.Q3[rr, cls] += T[:, o + dd : o + 2 * dd].reshape(G, d, d)
    grp.Q4[rr, cls] += T[:, o + 2 * dd :].reshape(G, d, d)
    rows = rr[np.append(True, rr[1:] != rr[:-1])]  # rr is sorted
    if sign < 0:  # adding weights >= 0 cannot make counts or weights negative
        scale = np.maximum(1.0, np.abs(grp.W[rows]).max(axis=1, keepdims=True))
        bad = (grp.n[rows] < 0).any(axis=1) | (grp.W[rows] < -1e-9 * scale).any(axis=1)
        if bad.any():
            p = grp.pairs[int(rows[bad][0])]
            raise InputError(f"pair {p!r}: removed more trials than were added", field="X")
    empty = grp.n[rows] == 0
    if empty.any():  # exact zeros, not rounding residue, once a class has no trials left
        er, ec = np.nonzero(empty)
        for name in ("shift", *_SUMS):
            getattr(grp, name)[rows[er], ec] = 0.0
