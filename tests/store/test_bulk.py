"""The numpy trial writer gives the same bytes as writing message by message, or steps aside."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.records import Movement, Stream, Trial
from tacticli.store import SessionWriter, read_trials, writer

from .conftest import assert_same_trial, make_trials


def _write(path: Path, trials: list[Trial], bulk: bool, chunk_size: int = 4096) -> bytes:
    with SessionWriter(path, metadata={"sensor": "x"}, chunk_size=chunk_size) as w:
        w._bulk_ok = bulk
        for t in trials:
            w.write_trial(t)
    return path.read_bytes()


def _both(tmp_path: Path, trials: list[Trial], chunk_size: int = 4096) -> tuple[bytes, bytes]:
    return (
        _write(tmp_path / "fast.mcap", trials, True, chunk_size),
        _write(tmp_path / "slow.mcap", trials, False, chunk_size),
    )


def test_same_bytes_as_message_by_message(tmp_path: Path) -> None:
    trials = make_trials(4, 120, seed=3)
    fast, slow = _both(tmp_path, trials)
    assert fast == slow
    for a, b in zip(trials, read_trials(tmp_path / "fast.mcap"), strict=True):
        assert_same_trial(a, b)


values = st.integers(0, 2**32 - 1) | st.sampled_from([0, 1, 127, 128, 16383, 16384])
taxel = st.integers(-(2**31), 2**31 - 1) | st.sampled_from([0, -1, 1, -64, 64])


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(48, 90),
    seed=st.integers(0, 2**31),
    bio=st.lists(values, min_size=3, max_size=3),
    tax=st.lists(taxel, min_size=2, max_size=2),
    trial_id=st.text(min_size=0, max_size=140),
    effort=st.booleans(),
    finger=st.sampled_from(["F0", "F1", "F12"]),
)
def test_any_values_give_the_same_bytes(tmp_path_factory, n, seed, bio, tax, trial_id, effort,
                                        finger) -> None:  # fmt: skip
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 10**10, n)).astype(np.int64)
    elec = rng.choice(np.array(bio, np.int64), (n, 19)).astype(np.uint32)
    elec[rng.random((n, 19)) < 0.2] = 0  # proto3 omits zeros: many rows hit every case
    scal = rng.choice(np.array([*bio, 0], np.int64), (3, n)).astype(np.uint32)
    taxels = rng.choice(np.array([*tax, 0], np.int64), (n // 2, 7)).astype(np.int32)
    disp = {"disp_mm": rng.normal(size=(n, 2))}
    if effort:
        disp["effort"] = rng.normal(size=n)
    streams = {
        f"biotac/{finger}": Stream(
            t,
            {
                "electrodes": elec,
                "pdc": scal[0],
                "tac": scal[1],
                "tdc": scal[2],
                "pac": rng.choice(np.array(bio, np.int64), (n, 22)).astype(np.uint32),
            },
            device_t_ns=t + rng.integers(0, 5000, n),
        ),
        "cyskin/0": Stream(t[: n // 2] + 3, {"taxels": taxels}),
        "robot/displacement": Stream(t, disp),
    }
    trial = Trial(trial_id, "biotac", "o", Movement("m"), start_ns=int(t[0]), streams=streams)
    tmp = tmp_path_factory.mktemp("bulk")
    fast, slow = _both(tmp, [trial, trial], chunk_size=2048)
    assert fast == slow


def test_values_the_schema_cannot_hold_fail_as_before(tmp_path: Path) -> None:
    base = make_trials(1, 100)[0]
    bio = base.streams["biotac/F0"]
    bad = {**bio.fields, "pdc": np.full(100, -1, np.int64)}
    trial = Trial("x", "biotac", "o", Movement("m"),
                  streams={"biotac/F0": Stream(bio.t_ns, bad, bio.device_t_ns)})  # fmt: skip
    errors = []
    for bulk in (True, False):
        with pytest.raises(ValueError) as exc:
            _write(tmp_path / f"{bulk}.mcap", [trial], bulk)
        errors.append(str(exc.value))
    assert errors[0] == errors[1]


def test_small_trials_take_the_message_path(tmp_path: Path, monkeypatch) -> None:
    called = []
    monkeypatch.setattr(writer.bulk, "trial_payloads", lambda *a: called.append(1))
    _write(tmp_path / "s.mcap", make_trials(2, 10), True)
    assert not called


def test_one_reused_compressor_gives_the_library_s_own_bytes(tmp_path: Path, monkeypatch) -> None:
    trials = make_trials(3, 150, seed=5)
    ours = _write(tmp_path / "ours.mcap", trials, True)
    monkeypatch.setattr(writer.bulk, "reuse_compressor", lambda w: False)
    library = _write(tmp_path / "library.mcap", trials, True)
    assert ours == library
    with SessionWriter(tmp_path / "x.mcap") as w:
        assert w._mcap._Writer__finalize_chunk.__name__ == "__finalize_chunk"  # not replaced
