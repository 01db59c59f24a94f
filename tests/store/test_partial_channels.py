"""BioTac SP and partial channels in the store: 24 electrodes, 1, 2 or 22 PAC samples per
frame, electrodes only; every value back exactly, and absent channels stay absent."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from tacticli.records import Movement, Stream, Trial
from tacticli.store import SessionWriter, read_trials, write_session


def _trial(fields: dict[str, np.ndarray], n: int, tid: str = "t0", start: int = 0) -> Trial:
    t = start + np.arange(n, dtype=np.int64) * 10_000_000
    return Trial(
        trial_id=tid,
        sensor="biotac-sp",
        object="mug",
        movement=Movement("grasp"),
        streams={"biotac/F0": Stream(t_ns=t, device_t_ns=t, fields=fields)},
    )


@pytest.mark.parametrize(
    "layout",
    [
        {"electrodes": 24},
        {"electrodes": 24, "pac": 2, "pdc": None, "tac": None, "tdc": None},
        {"electrodes": 24, "pac": 1},
        {"electrodes": 19, "pac": 22, "pdc": None},
        {"pac": 22},
    ],
)
def test_channel_subsets_round_trip_exactly(tmp_path, layout):
    rng = np.random.default_rng(len(layout))
    n = 30
    fields = {
        k: rng.integers(0, 4096, n if w is None else (n, w)).astype(np.uint16)
        for k, w in layout.items()
    }
    fields.get("electrodes", np.zeros((n, 1)))[0] = 0  # zeros must survive, not read as absent
    path = tmp_path / "sp.mcap"
    write_session(path, [_trial(fields, n)])
    (back,) = read_trials(path)
    got = back.streams["biotac/F0"].fields
    assert set(got) == set(fields)
    for k, v in fields.items():
        assert got[k].dtype == np.uint16
        np.testing.assert_array_equal(got[k], v)


def _end_records(path) -> list[dict]:
    with open(path, "rb") as fh:
        return [
            rec
            for _, _, m in make_reader(fh).iter_messages(topics=["/tacticli/trial"])
            if (rec := json.loads(m.data))["event"] == "end"
        ]


def test_streaming_writer_records_partial_channels(tmp_path):
    path = tmp_path / "live.mcap"
    rng = np.random.default_rng(0)
    rows = rng.integers(0, 4096, (5, 24)).astype(np.uint16)
    with SessionWriter(path) as w:
        w.begin_trial(_trial({}, 0))
        for i, r in enumerate(rows):
            w.write_frame("biotac/F0", i * 10_000_000, {"electrodes": r})
        w.end_trial(40_000_000)
    assert _end_records(path)[0]["channels"] == {"biotac/F0": ["electrodes"]}
    (back,) = read_trials(path)
    assert list(back.streams["biotac/F0"].fields) == ["electrodes"]
    np.testing.assert_array_equal(back.streams["biotac/F0"]["electrodes"], rows)


def test_full_trials_are_written_as_before(tmp_path):
    """Files of full BioTac trials carry no channel list: older readers read them unchanged."""
    rng = np.random.default_rng(1)
    n = 4
    fields = {
        "electrodes": rng.integers(0, 4096, (n, 19)).astype(np.uint16),
        "pdc": rng.integers(0, 4096, n).astype(np.uint16),
        "tac": rng.integers(0, 4096, n).astype(np.uint16),
        "tdc": rng.integers(0, 4096, n).astype(np.uint16),
        "pac": rng.integers(0, 4096, (n, 22)).astype(np.uint16),
    }
    path = tmp_path / "full.mcap"
    write_session(path, [_trial(fields, n)])
    assert "channels" not in _end_records(path)[0]
    (back,) = read_trials(path)
    assert set(back.streams["biotac/F0"].fields) == set(fields)
