"""Single-bit flips anywhere in the real Scimeca import (issue 16): only trials with a message in
the damaged record are lost, every flip is reported, and ``recover`` keeps every other trial
bit-exactly with no frame in the wrong trial.

The reference (which record holds which trials) is walked by the MCAP spec alone
(``tests.store.conftest.record_map``), not by tacticli's reader.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tacticli.importers.scimeca import import_scimeca
from tacticli.records import Trial
from tacticli.store import iter_file, read_trials, recover
from tacticli.store.reader import ReadReport
from tests.store.conftest import Record, assert_same_trial, record_map


@pytest.fixture(scope="session")
def exp1(datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list[Record]]:
    """The real experiment_1 import (2,160 trials, as `tacticli import scimeca` writes it)."""
    path = tmp_path_factory.mktemp("exp1") / "exp1.mcap"
    import_scimeca(datasets / "scimeca2020" / "experiment_1", path)
    return path.read_bytes(), record_map(path)


@pytest.fixture(scope="session")
def exp1_timestamps(exp1: tuple[bytes, list[Record]], tmp_path_factory) -> dict[str, dict]:
    path = tmp_path_factory.mktemp("exp1-clean") / "clean.mcap"
    path.write_bytes(exp1[0])
    return {t.trial_id: _stamps(t) for t in iter_file(path, decode=False)}


def _stamps(t: Trial) -> dict[str, bytes]:
    return {name: np.asarray(s.t_ns).tobytes() for name, s in t.streams.items()}


def _flip(data: bytes, byte: int, bit: int, path: Path) -> Path:
    bad = bytearray(data)
    bad[byte] ^= 1 << bit
    path.write_bytes(bytes(bad))
    return path


def _touching(records: list[Record], byte: int) -> frozenset[str]:
    return next((r.trials for r in records if r.start <= byte < r.end), frozenset())


@settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(where=st.floats(0.0, 1.0, exclude_max=True), bit=st.integers(0, 7), head=st.booleans())
def test_a_flipped_bit_loses_only_the_trials_of_its_record(
    where: float,
    bit: int,
    head: bool,
    exp1: tuple[bytes, list[Record]],
    exp1_timestamps: dict[str, dict],
    tmp_path: Path,
) -> None:
    data, records = exp1
    if head:
        # half the examples hit a record's opcode, length or a chunk's own header fields:
        # where a flip once cost every trial behind it
        r = records[int(where * len(records))]
        byte = r.start + int(where * 997) % min(49, r.end - r.start)
    else:
        byte = int(where * len(data))
    bad = _flip(data, byte, bit, tmp_path / "bad.mcap")
    rep = ReadReport()
    got = list(iter_file(bad, report=rep, decode=False))
    ids = [t.trial_id for t in got]
    lost = set(exp1_timestamps) - set(ids)
    assert lost <= _touching(records, byte), (byte, bit, rep.problems[:3])
    assert len(ids) == len(set(ids))
    # every frame of every trial returned is its own, in order (timestamps bit-exact)
    for t in got:
        assert _stamps(t) == exp1_timestamps[t.trial_id], t.trial_id
    # and the damage is reported: validate cannot call this file intact
    assert not rep.intact


@pytest.fixture(scope="session")
def exp1_trials(exp1: tuple[bytes, list[Record]], tmp_path_factory) -> dict[str, Trial]:
    path = tmp_path_factory.mktemp("exp1-decoded") / "clean.mcap"
    path.write_bytes(exp1[0])
    return {t.trial_id: t for t in read_trials(path)}


@settings(
    max_examples=8,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(chunk=st.integers(0, 7), where=st.floats(0.0, 0.3), bit=st.integers(0, 7))
def test_recover_keeps_every_other_trial_bit_exactly(
    chunk: int,
    where: float,
    bit: int,
    exp1: tuple[bytes, list[Record]],
    exp1_trials: dict[str, Trial],
    tmp_path: Path,
) -> None:
    """A flip in a chunk (its fields or its frames): the recovered file holds every trial of
    the other chunks, decoded field by field equal to the clean import, none twice."""
    data, records = exp1
    r = [r for r in records if r.op == 0x06][chunk]
    byte = r.start + int(where * (r.end - r.start))
    bad = _flip(data, byte, bit, tmp_path / "bad.mcap")
    fixed = tmp_path / "fixed.mcap"
    recover(bad, fixed)
    back = read_trials(fixed)
    ids = [t.trial_id for t in back]
    assert len(ids) == len(set(ids))
    assert set(exp1_trials) - set(ids) <= r.trials
    for t in back:
        assert_same_trial(exp1_trials[t.trial_id], t)
