"""Independent references for the Bhattacharyya tests: random SPD matrices and a textbook loop."""

from __future__ import annotations

import numpy as np


def random_spd(rng: np.random.Generator, d: int, lead: tuple[int, ...] = ()) -> np.ndarray:
    """Random symmetric positive definite (*lead, d, d), eigenvalues bounded below by 0.05."""
    A = rng.normal(size=(*lead, d, d + 2))
    return A @ np.swapaxes(A, -1, -2) / (d + 2) + 0.05 * np.eye(d)


def bc_loop(mi, Si, mj, Sj) -> float:
    """Textbook formula with numpy's own slogdet and solve, one pair at a time."""
    Sb = 0.5 * (Si + Sj)
    dm = mi - mj
    db = dm @ np.linalg.solve(Sb, dm) / 8 + 0.5 * (
        np.linalg.slogdet(Sb)[1] - 0.5 * (np.linalg.slogdet(Si)[1] + np.linalg.slogdet(Sj)[1])
    )
    return float(np.exp(-db))
