from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tacticli.importers.phac import read_phac
from tacticli.importers.scimeca import read_scimeca
from tacticli.records import CYSKIN_FRAME_HZ, Morphology, Movement, Stream, Trial


@pytest.fixture(scope="session")
def scimeca_trials(datasets: Path) -> list[Trial]:
    """The real scimeca2020 experiment_1: 8 objects x 27 pairs x 10 touches (4 frames x 7)."""
    return list(read_scimeca(datasets / "scimeca2020" / "experiment_1"))


@pytest.fixture(scope="session")
def phac_trials(datasets: Path) -> list[Trial]:
    """The real PHAC-2 HOLD slice: 6 objects x 10 trials, two BioTac fingers."""
    return list(read_phac(datasets / "phac2-hold"))


def cyskin_trials(
    rng: np.random.Generator,
    n: int = 12,
    frames: int = 100,
    pairs: tuple[tuple[str, str], ...] = (("a0", "3mm"),),
    lengths: list[int] | None = None,
) -> list[Trial]:
    """Simulated 50 Hz CySkin touches: 7 taxels, raw baseline plus an object-dependent press."""
    out = []
    period = int(1e9 / CYSKIN_FRAME_HZ)
    for mov, morph in pairs:
        for i in range(n):
            T = frames if lengths is None else lengths[i % len(lengths)]
            obj = f"o{i % 4}"
            t = np.arange(T) / CYSKIN_FRAME_HZ
            shape = np.sin(np.pi * t / max(t[-1], 1e-9))[:, None] * (
                20 + 15 * (i % 4) + np.arange(7)
            )
            taxels = 500 + rng.normal(0, 3, (T, 7)) + shape + rng.integers(-50, 50, 7)
            out.append(
                Trial(
                    trial_id=f"{mov}-{morph}-{i}",
                    sensor="cyskin",
                    object=obj,
                    movement=Movement(mov, "sinusoid", {}, 2.0),
                    morphology=Morphology(morph),
                    labels={"texture": "rough" if i % 4 < 2 else "smooth"},
                    streams={
                        "cyskin/0": Stream(
                            np.arange(T, dtype=np.int64) * period,
                            {"taxels": taxels.astype(np.int32)},
                        )
                    },
                )
            )
    return out
