"""Runs of short trials written together give the bytes of writing them message by message."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tacticli.errors import InputError
from tacticli.records import Morphology, Movement, Stream, Trial
from tacticli.store import SessionWriter, batch, read_trials, write_session

from .conftest import assert_same_trial, make_trials


def _slow(path: Path, trials: list[Trial], chunk_size: int) -> bytes:
    """Every message added alone (neither bulk nor batch), the reference bytes."""
    with SessionWriter(path, metadata={"sensor": "x"}, chunk_size=chunk_size) as w:
        w._bulk_ok = False
        for t in trials:
            w.write_trial(t)
    return path.read_bytes()


def _batched(path: Path, trials: list[Trial], chunk_size: int) -> bytes:
    with SessionWriter(path, metadata={"sensor": "x"}, chunk_size=chunk_size) as w:
        w.write_trials(trials)
    return path.read_bytes()


def _trial(
    rng: np.random.Generator, i: int, frames: int, trial_id: str, kind: str, top: int = 2**32 - 1
) -> Trial:
    t0 = i * 1_000_000_000
    t = t0 + np.sort(rng.integers(0, 10**8, frames)).astype(np.int64)
    if kind == "cyskin":
        taxels = rng.choice(np.array([0, 1, -1, 63, -64, 64, 2**31 - 1, -(2**31)]), (frames, 7))
        dev = t if i % 2 else None  # None: the device time is the host time
        streams = {"cyskin/0": Stream(t, {"taxels": taxels.astype(np.int32)}, device_t_ns=dev)}
    else:
        vals = np.array([0, 1, 127, 128, 16383, 16384, top], np.int64)
        streams = {
            "biotac/F1": Stream(
                t,
                {
                    "electrodes": rng.choice(vals, (frames, 19)).astype(np.uint32),
                    "pdc": rng.choice(vals, frames).astype(np.uint32),
                    "tac": rng.choice(vals, frames).astype(np.uint32),
                    "tdc": rng.choice(vals, frames).astype(np.uint32),
                    "pac": rng.choice(vals, (frames, 22)).astype(np.uint32),
                },
                device_t_ns=t + rng.integers(0, 5000, frames),
            ),
            "robot/displacement": Stream(
                t[: frames // 2] + 7, {"disp_mm": rng.normal(size=(frames // 2, 3))}
            ),
        }
    return Trial(
        trial_id,
        kind,
        ["foam", "steel"][i % 2],
        Movement("a0", "sinusoid", {"Ax": -2.5, "wz": float(i)}, 2.0),
        Morphology("0mm", "flat"),
        labels={"texture": "rough"},
        start_ns=t0 + int(rng.integers(0, 2)) * 10**8,  # after some of its frames, at times
        streams=streams,
        meta={"index": str(i)} if i % 3 else {},
    )


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    frames=st.lists(st.integers(0, 12), min_size=2, max_size=14),
    kinds=st.lists(st.sampled_from(["cyskin", "biotac"]), min_size=1, max_size=3),
    ids=st.lists(st.text(max_size=140), min_size=1, max_size=4),
    chunk_size=st.sampled_from([512, 2048, 1 << 18]),
)
def test_any_run_of_short_trials_gives_the_same_bytes(tmp_path_factory, seed, frames, kinds, ids,
                                                      chunk_size) -> None:  # fmt: skip
    rng = np.random.default_rng(seed)
    trials = [
        _trial(rng, i, n, ids[i % len(ids)] + f"{i}" * (i % 2), kinds[i % len(kinds)])
        for i, n in enumerate(frames)
    ]
    tmp = tmp_path_factory.mktemp("batch")
    fast = _batched(tmp / "fast.mcap", trials, chunk_size)
    assert fast == _slow(tmp / "slow.mcap", trials, chunk_size)


def test_the_run_is_serialised_at_once_and_reads_back(tmp_path: Path, monkeypatch) -> None:
    rng = np.random.default_rng(1)
    trials = [_trial(rng, i, 4, f"experiment_1/t{i}", "cyskin") for i in range(30)]
    runs = []
    real = batch.serialise
    monkeypatch.setattr(batch, "serialise", lambda run, *a: runs.append(len(run)) or real(run, *a))
    write_session(tmp_path / "s.mcap", trials)
    assert runs == [29]  # the first trial registers its channel, the rest go at once
    for a, b in zip(trials, read_trials(tmp_path / "s.mcap"), strict=True):
        s = a.streams["cyskin/0"]
        assert_same_trial(replace(a, streams={"cyskin/0": replace(s, device_t_ns=s.t_ns)}), b)


def test_trials_the_fast_path_does_not_take_are_written_one_by_one(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    trials = [_trial(rng, i, 5, f"t{i}", "cyskin") for i in range(8)]
    s = trials[3].streams["cyskin/0"]
    trials[3] = replace(trials[3], streams={"cyskin/0": replace(s, device_t_ns=s.t_ns * 1.0)})
    trials[5] = make_trials(1, 60)[0]  # other streams (new channels) and many frames
    assert _batched(tmp_path / "f.mcap", trials, 1024) == _slow(tmp_path / "s.mcap", trials, 1024)


def _with(trial: Trial, name: str, **fields: object) -> Trial:
    s = trial.streams[name]
    return replace(trial, streams={**trial.streams, name: replace(s, fields=fields)})


def test_a_partial_biotac_trial_in_a_run_keeps_its_channels(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    trials = [_trial(rng, i, 3, f"t{i}", "biotac", top=4095) for i in range(6)]
    trials[4] = _with(trials[4], "biotac/F1", pdc=trials[4].streams["biotac/F1"]["pdc"])
    assert _batched(tmp_path / "f.mcap", trials, 4096) == _slow(tmp_path / "s.mcap", trials, 4096)
    assert list(read_trials(tmp_path / "f.mcap")[4].streams["biotac/F1"].fields) == ["pdc"]


@pytest.mark.parametrize("bad", ["no channels", "negative pdc", "negative start"])
def test_a_bad_trial_in_a_run_fails_as_message_by_message(tmp_path: Path, bad: str) -> None:
    rng = np.random.default_rng(5)
    trials = [_trial(rng, i, 3, f"t{i}", "biotac") for i in range(6)]
    bio = trials[4].streams["biotac/F1"]
    if bad == "no channels":
        trials[4] = _with(trials[4], "biotac/F1")
    elif bad == "negative pdc":
        trials[4] = _with(
            trials[4], "biotac/F1", **{**bio.fields, "pdc": -1 - bio["pdc"].astype(np.int64)}
        )
    else:
        trials[4] = replace(trials[4], start_ns=-5)
    errors = []
    for write in (_batched, _slow):
        with pytest.raises(Exception) as exc:
            write(tmp_path / f"{write.__name__}.mcap", trials, 4096)
        errors.append((type(exc.value), str(exc.value)))
    assert errors[0] == errors[1]


def test_trials_handed_over_before_the_source_fails_are_kept(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    trials = [_trial(rng, i, 4, f"t{i}", "cyskin") for i in range(5)]

    def source():
        yield from trials
        raise InputError("bad row", path="x.csv")

    path = tmp_path / "live.mcap"
    with pytest.raises(InputError), SessionWriter(path, on_error="finish") as w:
        w.write_trials(source())
    assert [t.trial_id for t in read_trials(path)] == [t.trial_id for t in trials]


def test_runs_of_longer_trials_give_the_same_bytes(tmp_path: Path, monkeypatch) -> None:
    """Trials of a few hundred frames (three streams, chunks cut inside trials) go in runs too."""
    trials = make_trials(5, 150, seed=9)
    runs = []
    real = batch.serialise
    monkeypatch.setattr(batch, "serialise", lambda run, *a: runs.append(len(run)) or real(run, *a))
    assert _batched(tmp_path / "f.mcap", trials, 8192) == _slow(tmp_path / "s.mcap", trials, 8192)
    assert runs == [4]
