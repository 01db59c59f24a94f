from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tacticli.records import Morphology, Movement, Stream, Trial
from tacticli.store import write_session


def cyskin_trials(n_per: int = 3, frames: int = 6, seed: int = 0) -> list[Trial]:
    """CySkin trials: 2 objects x 2 pairs x n_per, 7 taxels at 50 Hz, 14 s apart."""
    rng = np.random.default_rng(seed)
    out = []
    i = 0
    for pair in (("a0", "0mm"), ("a1", "3mm")):
        for obj, texture in (("rrh", "rough"), ("rsh", "smooth")):
            for _ in range(n_per):
                t0 = i * 14_000_000_000
                t = t0 + np.arange(frames, dtype=np.int64) * 20_000_000
                taxels = rng.integers(-50, 4000, (frames, 7)).astype(np.int32)
                out.append(
                    Trial(
                        trial_id=f"t{i:03d}",
                        sensor="cyskin",
                        object=obj,
                        movement=Movement(pair[0], "press", {"force_n": 1.0}, 2.0),
                        morphology=Morphology(pair[1]),
                        session="s1",
                        labels={"texture": texture},
                        start_ns=t0,
                        streams={
                            "cyskin/0": Stream(t_ns=t, device_t_ns=t, fields={"taxels": taxels})
                        },
                    )
                )
                i += 1
    return out


def biotac_trials(n: int = 2, frames: int = 50, seed: int = 1) -> list[Trial]:
    """BioTac trials at 100 Hz with 22 PAC samples per frame, plus displacement."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t0 = i * 5_000_000_000
        t = t0 + np.arange(frames, dtype=np.int64) * 10_000_000
        bio = Stream(
            t_ns=t,
            device_t_ns=t,
            fields={
                "electrodes": rng.integers(0, 4096, (frames, 19)).astype(np.uint16),
                "pdc": rng.integers(0, 4096, frames).astype(np.uint16),
                "tac": rng.integers(0, 4096, frames).astype(np.uint16),
                "tdc": rng.integers(0, 4096, frames).astype(np.uint16),
                "pac": rng.integers(0, 4096, (frames, 22)).astype(np.uint16),
            },
        )
        disp = Stream(t_ns=t, device_t_ns=t, fields={"disp_mm": rng.normal(size=(frames, 3))})
        out.append(
            Trial(
                trial_id=f"b{i}",
                sensor="biotac",
                object=["foam", "steel"][i % 2],
                movement=Movement("hold", "hold", {}, 0.5),
                session="d1",
                labels={"compliance": ["soft", "rigid"][i % 2]},
                start_ns=t0,
                streams={"biotac/F0": bio, "robot/displacement": disp},
            )
        )
    return out


@pytest.fixture(scope="session")
def cyskin() -> list[Trial]:
    return cyskin_trials()


@pytest.fixture(scope="session")
def biotac() -> list[Trial]:
    return biotac_trials()


@pytest.fixture(scope="session")
def cyskin_file(tmp_path_factory: pytest.TempPathFactory, cyskin: list[Trial]) -> Path:
    path = tmp_path_factory.mktemp("viz") / "cyskin.mcap"
    write_session(path, cyskin)
    return path
