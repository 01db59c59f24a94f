from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from tacticli.records import Trial
from tacticli.store import iter_trials, read_trials, validate, write_session

from .conftest import assert_same_trial


def test_round_trip_is_bit_exact(session_file: Path, trials: list[Trial]) -> None:
    back = read_trials(session_file)
    assert len(back) == len(trials)
    for a, b in zip(trials, back, strict=True):
        assert_same_trial(a, b)


class JsonDecoderFactory(McapDecoderFactory):
    def decoder_for(self, message_encoding, schema):  # type: ignore[no-untyped-def]
        return json.loads if message_encoding == "json" else None


def test_any_mcap_reader_decodes_every_field(session_file: Path, trials: list[Trial]) -> None:
    """The mcap library's own protobuf decoder, knowing nothing of tacticli, reads every field."""
    seen: dict[str, int] = {}
    first = trials[0]
    with open(session_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        for schema, channel, _message, proto in reader.iter_decoded_messages():
            if schema.encoding != "protobuf":
                assert proto["trial_id"].startswith("trial-")
                continue
            k = seen.get(channel.topic, 0)
            seen[channel.topic] = k + 1
            if k == 0 and channel.topic == "/biotac/F0/frame":
                np.testing.assert_array_equal(
                    list(proto.electrodes), first.streams["biotac/F0"]["electrodes"][0]
                )
                np.testing.assert_array_equal(list(proto.pac), first.streams["biotac/F0"]["pac"][0])
                assert proto.pdc == first.streams["biotac/F0"]["pdc"][0]
                assert proto.trial_id == first.trial_id
            if k == 0 and channel.topic == "/cyskin/0/taxels":
                np.testing.assert_array_equal(
                    list(proto.taxels), first.streams["cyskin/0"]["taxels"][0]
                )
            if k == 0 and channel.topic == "/robot/displacement":
                np.testing.assert_array_equal(
                    list(proto.values), first.streams["robot/displacement"]["disp_mm"][0]
                )
                assert proto.unit == "mm"
    total = {name: sum(len(t.streams[name]) for t in trials) for name in trials[0].streams}
    assert seen == {
        "/biotac/F0/frame": total["biotac/F0"],
        "/cyskin/0/taxels": total["cyskin/0"],
        "/robot/displacement": total["robot/displacement"],
    }


def test_summary_and_chunking(session_file: Path) -> None:
    with open(session_file, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.chunk_count > 5
    chunk = summary.chunk_indexes[0]
    assert chunk.compression == "zstd"
    assert chunk.uncompressed_size <= 16 * 1024 + 2048
    [rep] = validate(session_file)
    assert rep.intact and rep.trials_ok == 6


def test_filters(session_file: Path) -> None:
    got = [t.trial_id for t in iter_trials(session_file, objects=["foam"])]
    assert got == ["trial-001", "trial-003", "trial-005"]
    assert not list(iter_trials(session_file, sessions=["day2"]))
    assert len(list(iter_trials(session_file, morphologies=["3mm"], movements=["press"]))) == 6


def test_folder_of_files(tmp_path: Path, trials: list[Trial]) -> None:
    write_session(tmp_path / "a.mcap", trials[:2])
    (tmp_path / "sub").mkdir()
    write_session(tmp_path / "sub" / "b.mcap", trials[2:5])
    back = read_trials(tmp_path)
    assert [t.trial_id for t in back] == [t.trial_id for t in trials[:5]]


def test_frames_are_stored_in_time_order(tmp_path: Path, trials: list[Trial]) -> None:
    path = tmp_path / "x.mcap"
    write_session(path, trials[:1])
    with open(path, "rb") as f:
        times = [m.log_time for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times)
