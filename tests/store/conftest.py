from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tacticli.records import Morphology, Movement, Stream, Trial
from tacticli.store import write_session


def make_trials(n: int = 6, frames: int = 200, seed: int = 0) -> list[Trial]:
    """Random BioTac + CySkin + displacement trials, one after another in time."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t0 = i * 10_000_000_000
        t = t0 + np.arange(frames, dtype=np.int64) * 10_000_000
        tc = t0 + np.arange(frames // 2, dtype=np.int64) * 20_000_000
        bio = Stream(
            t_ns=t,
            device_t_ns=t + 123_000,
            fields={
                "electrodes": rng.integers(0, 4096, (frames, 19)).astype(np.uint16),
                "pdc": rng.integers(0, 4096, frames).astype(np.uint16),
                "tac": rng.integers(0, 4096, frames).astype(np.uint16),
                "tdc": rng.integers(0, 4096, frames).astype(np.uint16),
                "pac": rng.integers(0, 4096, (frames, 22)).astype(np.uint16),
            },
        )
        sky = Stream(
            t_ns=tc,
            device_t_ns=tc,
            fields={"taxels": rng.integers(-300, 65535, (frames // 2, 7)).astype(np.int32)},
        )
        disp = Stream(t_ns=t, device_t_ns=t, fields={"disp_mm": rng.normal(size=(frames, 3))})
        out.append(
            Trial(
                trial_id=f"trial-{i:03d}",
                sensor="biotac",
                object=["copper", "foam"][i % 2],
                movement=Movement("press", "press", {"force_n": 1.47}, 4.0),
                morphology=Morphology("3mm", "3 mm cones"),
                session="day1",
                labels={"material": ["metal", "foam"][i % 2]},
                start_ns=t0,
                streams={"biotac/F0": bio, "cyskin/0": sky, "robot/displacement": disp},
                source="synthetic",
            )
        )
    return out


@pytest.fixture(scope="session")
def trials() -> list[Trial]:
    return make_trials()


@pytest.fixture(scope="session")
def session_file(tmp_path_factory: pytest.TempPathFactory, trials: list[Trial]) -> Path:
    path = tmp_path_factory.mktemp("store") / "session.mcap"
    # small chunks: many chunk boundaries for the damage tests
    from tacticli.store import SessionWriter

    with SessionWriter(path, metadata={"sensor": "biotac"}, chunk_size=16 * 1024) as w:
        for t in trials:
            w.write_trial(t)
    return path


def assert_same_trial(a: Trial, b: Trial) -> None:
    assert a.header() == b.header()
    assert set(a.streams) == set(b.streams)
    for name, s in a.streams.items():
        r = b.streams[name]
        np.testing.assert_array_equal(s.t_ns, r.t_ns)
        np.testing.assert_array_equal(s.device_t_ns, r.device_t_ns)
        assert set(s.fields) == set(r.fields)
        for f, v in s.fields.items():
            assert r.fields[f].dtype.kind == np.asarray(v).dtype.kind or f.startswith("disp")
            np.testing.assert_array_equal(v, r.fields[f])


__all__ = ["assert_same_trial", "make_trials", "write_session"]
