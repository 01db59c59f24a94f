from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zstandard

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


@dataclass(frozen=True)
class Record:
    """One top-level MCAP record of a clean file: its byte range and, for a chunk, the trials
    whose messages (start, frames, end) it holds."""

    start: int
    end: int
    op: int
    trials: frozenset[str]


def record_map(path: Path) -> list[Record]:
    """Top-level records of a clean tacticli MCAP file, walked by the MCAP spec alone (not by
    tacticli's reader): the reference the damage tests compare against."""
    data = Path(path).read_bytes()
    out, off = [], 8
    while off < len(data) - 8:
        op, length = struct.unpack_from("<BQ", data, off)
        end = off + 9 + length
        trials: set[str] = set()
        if op == 0x06:
            pos = off + 9 + 28
            (clen,) = struct.unpack_from("<I", data, pos)
            pos += 4 + clen
            (n,) = struct.unpack_from("<Q", data, pos)
            inner = (
                zstandard.ZstdDecompressor().decompressobj().decompress(data[pos + 8 : pos + 8 + n])
            )
            i = 0
            while i < len(inner):
                iop, ilen = struct.unpack_from("<BQ", inner, i)
                body = inner[i + 9 + 22 : i + 9 + ilen]
                if iop == 0x05:
                    if body[:1] == b"{":
                        trials.add(json.loads(body)["trial_id"])
                    else:  # protobuf field 1 (trial_id), a one-byte length in these tests
                        trials.add(body[2 : 2 + body[1]].decode())
                i += 9 + ilen
        out.append(Record(off, end, op, frozenset(trials)))
        off = end
    return out


def trials_touching(records: list[Record], lo: int, hi: int) -> set[str]:
    """Trials with a message in any record overlapping bytes lo..hi (hi exclusive)."""
    return {t for r in records if r.start < hi and lo < r.end for t in r.trials}


__all__ = [
    "Record",
    "assert_same_trial",
    "make_trials",
    "record_map",
    "trials_touching",
    "write_session",
]
