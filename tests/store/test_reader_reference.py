"""The reader against an independent decode: the ``mcap`` library's own reader and protobuf
classes built from the schemas stored in the file (mcap_protobuf), knowing nothing of
tacticli's chunk walk, array paths or trial assembly. Sessions are chosen to reach every decode
path: epoch-scale clocks, runs shorter and longer than the array thresholds, proto3-omitted
zeros, effort columns, long trial ids, other units, foreign files without a unit."""

from __future__ import annotations

import json
import struct
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory

from tacticli.errors import FormatError, InputError
from tacticli.records import Movement, Stream, Trial
from tacticli.store import SessionWriter, dataset_files, fastdecode, iter_file, schemas
from tacticli.store.reader import ReadReport

from .conftest import make_trials, record_map, trials_touching

EPOCH = 1_765_800_000_123_456_789  # ns: past 2**53, a float64 would round it


class _Json(McapDecoderFactory):
    def decoder_for(self, message_encoding, schema):  # type: ignore[no-untyped-def]
        return json.loads if message_encoding == "json" else None


def reference(path: Path) -> list[tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]]:
    """(start header, {stream: {"t_ns", "device_t_ns", field: array}}) of every trial that
    ended, decoded message by message by the mcap library."""
    out: list[tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]] = []
    open_: dict[str, Any] | None = None
    rows: dict[str, list[tuple[int, int, Any]]] = {}
    with open(path, "rb") as fh:
        for _schema, channel, message, proto in make_reader(
            fh, decoder_factories=[DecoderFactory(), _Json()]
        ).iter_decoded_messages(log_time_order=False):
            if channel.topic == "/tacticli/trial":
                ev = proto
                if ev["event"] == "start":
                    open_, rows = ev, {}
                elif ev["event"] == "end":
                    assert open_ is not None
                    out.append((open_, _columns(rows, ev.get("channels", {}))))
                    open_ = None
                continue
            parts = channel.topic.strip("/").split("/")
            name = "/".join(parts[:2]) if parts[0] in ("biotac", "cyskin") else "/".join(parts)
            rows.setdefault(name, []).append((message.log_time, message.publish_time, proto))
    return out


def _columns(rows, channels) -> dict[str, dict[str, np.ndarray]]:
    streams = {}
    for name, got in rows.items():
        msgs = [m for _, _, m in got]
        s = {
            "t_ns": np.array([r[0] for r in got], np.int64),
            "device_t_ns": np.array([r[1] for r in got], np.int64),
        }
        kind = type(msgs[0]).__name__
        if kind == "BioTacFrame":
            for f in channels.get(name, ["electrodes", "pdc", "tac", "tdc", "pac"]):
                s[f] = np.array([getattr(m, f) for m in msgs], np.uint16)
        elif kind == "CySkinFrame":
            s["taxels"] = np.array([list(m.taxels) for m in msgs], np.int32)
        else:
            unit = msgs[0].unit or "mm"
            s[f"disp_{unit}"] = np.array([list(m.values) for m in msgs], np.float64)
            if any(len(m.effort) for m in msgs):
                s["effort"] = np.array([list(m.effort) for m in msgs], np.float64)
        streams[name] = s
    return streams


def assert_matches_reference(path: Path, got: list[Trial]) -> None:
    ref = reference(path)
    assert [t.trial_id for t in got] == [h["trial_id"] for h, _ in ref]
    for t, (head, streams) in zip(got, ref, strict=True):
        assert t.header()["object"] == head["object"] and t.start_ns == head["start_ns"]
        assert set(t.streams) == set(streams)
        for name, want in streams.items():
            s = t.streams[name]
            have = {"t_ns": s.t_ns, "device_t_ns": s.device_t_ns, **s.fields}
            assert set(have) == set(want), name
            for f, v in want.items():
                assert have[f].dtype == v.dtype and have[f].shape == v.shape, (name, f)
                np.testing.assert_array_equal(have[f], v, err_msg=f"{name} {f}")


def _trial(trial_id: str, n: int, seed: int, *, t0: int, effort: int, unit: str = "mm",
           zeros: float = 0.0) -> Trial:  # fmt: skip
    """A BioTac + CySkin + displacement trial of ``n`` frames; ``zeros``: the share of BioTac
    and taxel values that are 0 (proto3 leaves zero scalars out of a frame)."""
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n, dtype=np.int64) * 10_000_001
    bio = {
        "electrodes": rng.integers(0, 4096, (n, 19)),
        "pdc": rng.integers(0, 4096, n),
        "tac": rng.integers(0, 4096, n),
        "tdc": rng.integers(0, 4096, n),
        "pac": rng.integers(0, 4096, (n, 22)),
    }
    for v in bio.values():
        v[rng.random(v.shape) < zeros] = 0
    disp = {f"disp_{unit}": rng.normal(size=(n, 3))}
    if effort:
        disp["effort"] = rng.normal(size=(n, effort))
    base = make_trials(1, 2)[0]
    return Trial(
        trial_id=trial_id,
        sensor="biotac",
        object=f"o{seed}",
        movement=Movement("press", "press", {"force_n": 1.0}, 4.0),
        start_ns=int(t[0]),
        streams={
            "biotac/F0": Stream(t, {k: v.astype(np.uint16) for k, v in bio.items()}, t + 7),
            "cyskin/0": Stream(t, {"taxels": rng.integers(-300, 300, (n, 7)).astype(np.int32)}),
            "robot/displacement": Stream(t, disp, t - 5),
        },
        morphology=base.morphology,
    )


@pytest.fixture(scope="module")
def varied(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Trial]]:
    """Trials of 3, 20 and 90 frames (below, between and above the reader's run and array
    thresholds), at epoch-scale times, with zeros, effort of 1 or 2 columns, long trial ids."""
    specs = [
        ("short", 3, dict(effort=1, zeros=0.3)),
        ("x" * 200, 20, dict(effort=2, zeros=0.3)),  # a two-byte length in every frame's tag
        ("mid", 40, dict(effort=0, unit="um")),
        ("long", 90, dict(effort=1, zeros=0.0)),
        ("y" * 1100, 70, dict(effort=0, zeros=0.0)),  # a tag longer than the reader's padding
        ("zeros", 90, dict(effort=2, zeros=0.4)),
    ]
    trials = [
        _trial(tid, n, i, t0=EPOCH + i * 10**12, **kw) for i, (tid, n, kw) in enumerate(specs)
    ]
    path = tmp_path_factory.mktemp("ref") / "varied.mcap"
    with SessionWriter(path, chunk_size=64 * 1024) as w:
        for t in trials:
            w.write_trial(t)
    return path, trials


def test_every_decode_path_gives_what_the_mcap_library_decodes(varied) -> None:
    path, trials = varied
    rep = ReadReport()
    got = list(iter_file(path, report=rep))
    assert rep.intact and rep.trials_ok == len(trials) and rep.frames_orphaned == 0
    assert_matches_reference(path, got)
    # and what was written: epoch-scale times exact, effort as (n, columns), the unit kept
    for a, b in zip(got, trials, strict=True):
        for name, s in b.streams.items():
            np.testing.assert_array_equal(a.streams[name].t_ns, s.t_ns)
            dev = s.t_ns if s.device_t_ns is None else s.device_t_ns  # none: the host's
            np.testing.assert_array_equal(a.streams[name].device_t_ns, dev)
    assert got[2].streams["robot/displacement"].fields.keys() == {"disp_um"}
    assert got[0].streams["robot/displacement"]["effort"].shape == (3, 1)


def test_the_protobuf_path_alone_gives_the_same(varied, monkeypatch) -> None:
    path, _ = varied
    monkeypatch.setattr(fastdecode, "decode", lambda *a: None)
    assert_matches_reference(path, list(iter_file(path)))


def _foreign_displacement(path: Path, n: int, unit: str | None, zstd: bool = True) -> None:
    """A file another tool wrote with the mcap library: Displacement frames whose unit is left
    empty (proto3 then leaves the field out), one trial."""
    fds = schemas.file_descriptor_set_bytes()
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD if zstd else CompressionType.NONE)
        w.start()
        trial_schema = w.register_schema("tacticli.Trial", "jsonschema", b"{}")
        trial_ch = w.register_channel("/tacticli/trial", "json", trial_schema)
        disp_schema = w.register_schema("tacticli.Displacement", "protobuf", fds)
        disp_ch = w.register_channel("/robot/displacement", "protobuf", disp_schema)
        head = {"event": "start", "trial_id": "t1", "sensor": "robot", "object": "cup",
                "movement": {"id": "press", "kind": "press"}, "start_ns": 0}  # fmt: skip
        w.add_message(trial_ch, 0, json.dumps(head).encode(), 0)
        for i in range(n):
            m = schemas.Displacement(trial_id="t1", values=[i * 0.5, -1.0], unit=unit or "")
            w.add_message(disp_ch, i + 1, m.SerializeToString(), i + 1)
        end = {"event": "end", "trial_id": "t1", "frames": {"robot/displacement": n}}
        w.add_message(trial_ch, n + 1, json.dumps(end).encode(), n + 1)
        w.finish()


@pytest.mark.parametrize("n", [10, 100])  # the protobuf path and the array path
@pytest.mark.parametrize("unit", [None, "cm"])
@pytest.mark.parametrize("zstd", [True, False])  # uncompressed chunks too
def test_a_displacement_without_a_unit_is_in_millimetres(tmp_path, n, unit, zstd) -> None:
    path = tmp_path / "foreign.mcap"
    _foreign_displacement(path, n, unit, zstd)
    (t,) = list(iter_file(path))
    (name,) = t.streams["robot/displacement"].fields
    assert name == f"disp_{unit or 'mm'}"
    want = np.stack([np.arange(n) * 0.5, -np.ones(n)], axis=1)
    np.testing.assert_array_equal(t.streams["robot/displacement"][name], want)


def test_a_new_thread_reads_with_its_own_decompressor(session_file) -> None:
    # the zstd decompressor is set up once per thread: a thread that never read before
    out: list[Any] = []
    th = threading.Thread(target=lambda: out.append(list(iter_file(session_file))))
    th.start()
    th.join()
    assert len(out) == 1 and [t.trial_id for t in out[0]] == [
        t.trial_id for t in iter_file(session_file)
    ]


def test_a_folder_without_recordings_names_what_it_lacks(tmp_path) -> None:
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match=r"folder holds no \.mcap files") as err:
        dataset_files(tmp_path)
    assert str(tmp_path) in str(err.value)
    with pytest.raises(InputError, match="no such file or folder"):
        dataset_files(tmp_path / "missing")


def _with_usize(data: bytes, chunk_start: int, usize: int) -> bytes:
    """The file with one chunk's uncompressed-size field set to ``usize``."""
    at = chunk_start + 9 + 16
    return data[:at] + struct.pack("<Q", usize) + data[at + 8 :]


def test_a_chunk_claiming_an_implausible_size_is_refused_before_decompressing(
    session_file, tmp_path
) -> None:
    data = session_file.read_bytes()
    chunks = [r for r in record_map(session_file) if r.op == 0x06]
    c = chunks[2]
    (clen,) = struct.unpack_from("<I", data, c.start + 9 + 28)
    (n,) = struct.unpack_from("<Q", data, c.start + 9 + 32 + clen)
    limit = 1024 * n + (1 << 20)  # more than any zstd frame of n bytes can hold
    for usize, why in (
        (limit + 1, "implausible uncompressed size"),
        (limit, "chunk size mismatch"),
    ):
        bad = tmp_path / "size.mcap"
        bad.write_bytes(_with_usize(data, c.start, usize))
        rep = ReadReport()
        got = {t.trial_id for t in iter_file(bad, report=rep)}
        assert rep.chunks_damaged == 1 and any(
            p.startswith(f"damaged chunk ({why}") for p in rep.problems
        ), rep.problems
        assert got == {t for r in chunks if r is not c for t in r.trials} - c.trials


def test_a_lost_channel_record_is_rebuilt_from_its_metadata_with_its_encoding(
    tmp_path, trials
) -> None:
    """The chunk holding a JSON record channel's Channel record is damaged: the channel comes
    back from the tacticli.channel metadata written outside chunks, and the later records on
    it are still records (not frames), every one outside the damaged chunk."""
    path = tmp_path / "decisions.mcap"
    with SessionWriter(path, chunk_size=16 * 1024) as w:
        for i, t in enumerate(trials):
            w.write_record("/tacticli/decision", "tacticli.Decision", {}, t.start_ns,
                           {"trial_id": f"d{i}", "k": i})  # fmt: skip
            w.write_trial(t)
    chunks = [r for r in record_map(path) if r.op == 0x06]
    first = next(c for c in chunks if "d0" in c.trials)
    data = path.read_bytes()
    mid = (first.start + first.end) // 2
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(data[:mid] + bytes([data[mid] ^ 0xFF]) + data[mid + 1 :])
    rep = ReadReport()
    got = [t.trial_id for t in iter_file(bad, report=rep)]
    lost = first.trials
    assert got == [t.trial_id for t in trials if t.trial_id not in lost]
    want = [f"d{i}" for i in range(len(trials)) if f"d{i}" not in lost]
    assert len(want) >= 3 and [d["trial_id"] for _, _, d in rep.records] == want
    assert {topic for topic, _, _ in rep.records} == {"/tacticli/decision"}


def _chunks(path: Path) -> list[tuple[bytes, list[bytes]]]:
    """Each decompressed chunk and the message index records after it (the spec's layout)."""
    from tacticli.store import reader

    buf = memoryview(path.read_bytes())
    out: list[tuple[bytes, list[bytes]]] = []
    for op, payload in reader._FileScan(buf, ReadReport()).records():
        if op == reader.OP_CHUNK:
            out.append((payload, []))
        elif op == reader.OP_MESSAGE_INDEX and out:
            out[-1][1].append(payload)
    return out


def test_an_index_missing_entries_is_completed_by_walking_the_gaps(session_file) -> None:
    """Message indexes with an entry left out (first, middle or last): the records the index
    does not list are walked, so every record of the chunk is found, in order."""
    from tacticli.store import reader

    checked = 0
    for chunk, hint in _chunks(session_file):
        walk = [start - 9 for _, start, _ in reader._record_spans(memoryview(chunk))]
        pad = np.zeros(len(chunk) + reader._PAD, np.uint8)
        pad[: len(chunk)] = np.frombuffer(chunk, np.uint8)
        heads = reader.windows(pad, reader._HEAD)
        listed = sorted(
            int.from_bytes(h[6 + 16 * e + 8 : 6 + 16 * e + 16], "little")
            for h in hint
            for e in range((len(h) - 6) // 16)
        )
        for drop in {listed[0], listed[len(listed) // 2], listed[-1]}:
            damaged = []
            for h in hint:
                keep = [
                    h[6 + 16 * e : 6 + 16 * e + 16]
                    for e in range((len(h) - 6) // 16)
                    if int.from_bytes(h[6 + 16 * e + 8 : 6 + 16 * e + 16], "little") != drop
                ]
                damaged.append(h[:2] + (16 * len(keep)).to_bytes(4, "little") + b"".join(keep))
            got = reader._chain(chunk, heads, damaged)
            assert got is not None and got[0].tolist() == walk
            checked += walk[0] == 0  # the chunk starts with a listed message
    assert checked >= 3


def test_a_file_too_short_or_unfinished_says_so(tmp_path, trials) -> None:
    short = tmp_path / "short.mcap"
    short.write_bytes(b"\x89MCAP")
    with pytest.raises(FormatError, match=r"not an MCAP file \(too short\)"):
        list(iter_file(short))
    path = tmp_path / "open.mcap"
    w = SessionWriter(path, chunk_size=16 * 1024)
    w.write_trial(trials[0])
    w.flush()
    w.abort()  # ends at a record boundary: not cut, only never finished
    rep = ReadReport()
    assert [t.trial_id for t in iter_file(path, report=rep)] == [trials[0].trial_id]
    assert rep.problems == ["file was not finished (no footer)"] and not rep.finished


def test_bytes_already_read_give_what_the_file_gives(session_file, tmp_path) -> None:
    """``content=``: the bytes the cache fingerprinted are decoded, not the file again."""
    data = session_file.read_bytes()
    a, b = ReadReport(), ReadReport()
    from_file = list(iter_file(session_file, report=a))
    elsewhere = tmp_path / "gone.mcap"  # only names the file: it need not exist
    from_bytes = list(iter_file(elsewhere, report=b, content=data))
    assert b.as_dict() == {**a.as_dict(), "path": str(elsewhere)} and b.bytes_total == len(data)
    assert [t.header() for t in from_bytes] == [t.header() for t in from_file]
    for x, y in zip(from_bytes, from_file, strict=True):
        for name, s in x.streams.items():
            for f, v in s.fields.items():
                np.testing.assert_array_equal(v, y.streams[name].fields[f])
    cut = data[: len(data) // 2]
    c = ReadReport()
    assert len(list(iter_file(session_file, report=c, content=cut))) < len(from_file)
    assert not c.finished and c.bytes_total == len(cut)
    with pytest.raises(FormatError, match="too short"):
        list(iter_file(session_file, content=data[:7]))


def test_only_the_magic_reads_as_an_empty_unfinished_file_from_disk_or_bytes(tmp_path) -> None:
    path = tmp_path / "magic.mcap"
    path.write_bytes(b"\x89MCAP0\r\n")
    for content in (None, path.read_bytes()):
        rep = ReadReport()
        assert list(iter_file(path, report=rep, content=content)) == []
        assert rep.bytes_total == 8 and not rep.finished and not rep.bytes_unreadable
        assert rep.problems == ["file was not finished (no footer)"]


def test_a_json_schema_that_is_not_utf8_still_reads_its_records(tmp_path) -> None:
    """Another tool's JSON channel whose schema text is not UTF-8: its records are kept and
    the schema text is carried with replacement characters, the read goes on."""
    path = tmp_path / "latin.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("lab.Note", "jsonschema", b'{"title": "caf\xe9"}')
        cid = w.register_channel("/lab/note", "json", sid)
        w.add_message(cid, 5, b'{"text": "hello"}', 5)
        w.finish()
    rep = ReadReport()
    assert list(iter_file(path, report=rep)) == []
    assert rep.records == [("/lab/note", 5, {"text": "hello"})]
    assert rep.record_schemas["/lab/note"] == ("lab.Note", '{"title": "caf\ufffd"}')
    assert not any("unreadable record" in p for p in rep.problems)


def test_orphaned_frames_are_counted_across_every_chunk(tmp_path) -> None:
    """200 frames naming another trial than the open one, spread over many chunks: each is
    counted once, whichever path (run or one by one) files its chunk's frames."""
    a, b = make_trials(2, 200)
    path = tmp_path / "orphans.mcap"
    with SessionWriter(path, chunk_size=4096) as w:
        w.write_trial(a)
        w.begin_trial(b)
        s = b.streams["biotac/F0"]
        w._open["trial_id"] = "someone-else"  # frames whose trial is not the open one
        for j in range(len(s)):
            w.write_frame("biotac/F0", int(s.t_ns[j]), {k: v[j] for k, v in s.fields.items()})
        w._open["trial_id"] = b.trial_id
        w.end_trial(int(s.t_ns[-1]))
    assert sum(r.op == 0x06 for r in record_map(path)) >= 5
    rep = ReadReport()
    got = list(iter_file(path, report=rep, partial=True))
    assert [t.trial_id for t in got] == [a.trial_id, b.trial_id]
    assert got[1].complete is False and not got[1].streams  # b's frames were none of its own
    assert rep.frames_orphaned == 200 and rep.trials_incomplete == [b.trial_id]


def test_every_trial_cut_short_when_recorded_is_counted(tmp_path, trials) -> None:
    path = tmp_path / "partial.mcap"
    with SessionWriter(path, chunk_size=16 * 1024) as w:
        for i, t in enumerate(trials[:4]):
            w.begin_trial(t)
            s = t.streams["cyskin/0"]
            for j in range(len(s)):
                w.write_frame("cyskin/0", int(s.t_ns[j]), {"taxels": s["taxels"][j]})
            w.end_trial(int(s.t_ns[-1]), complete=i % 2 == 0)  # trials 1 and 3 cut short
    rep = ReadReport()
    got = list(iter_file(path, report=rep, partial=True))
    assert [t.complete for t in got] == [True, False, True, False]
    assert rep.trials_partial == 2 and rep.trials_ok == 2 and not rep.trials_incomplete


def test_a_damaged_byte_only_the_crc_can_show_is_one_damaged_span(session_file, tmp_path) -> None:
    """A letter changed inside a metadata record: every record still parses, the data
    section's CRC shows it, as exactly one damaged span; every trial is back."""
    data = session_file.read_bytes()
    meta = [r for r in record_map(session_file) if r.op == 0x0C]
    at = meta[-1].end - 1  # the last letter of the record's last value
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(data[:at] + bytes([data[at] ^ 0x01]) + data[at + 1 :])
    rep = ReadReport()
    got = [t.trial_id for t in iter_file(bad, report=rep)]
    assert got == [t.trial_id for t in iter_file(session_file)]
    assert rep.spans_damaged == 1 and not rep.intact and rep.bytes_unreadable == 0
    assert [p for p in rep.problems if "CRC" in p] == [
        "data section CRC mismatch: a byte outside the trials' frames is damaged"
    ]


def test_a_damaged_magic_is_one_damaged_span(session_file, tmp_path) -> None:
    data = session_file.read_bytes()
    bad = tmp_path / "magic.mcap"
    bad.write_bytes(b"\x89MCAQ0\r\n" + data[8:])
    rep = ReadReport()
    got = list(iter_file(bad, report=rep))
    assert [t.trial_id for t in got] == [t.trial_id for t in iter_file(session_file)]
    assert rep.problems == ["damaged magic at bytes 0..8"]
    assert rep.spans_damaged == 1 and rep.bytes_unreadable == 8 and not rep.intact


def test_a_chunk_whose_fields_overrun_its_length_is_skipped_by_its_length(
    session_file, tmp_path
) -> None:
    """A chunk's compression-name length off by one: its fields no longer add up to its
    length, which still leads to the next record: that chunk alone is lost, by its length."""
    data = session_file.read_bytes()
    records = record_map(session_file)
    chunks = [r for r in records if r.op == 0x06]
    c = chunks[3]
    at = c.start + 9 + 28  # the u32 length of the compression name ("zstd")
    bad = tmp_path / "overrun.mcap"
    bad.write_bytes(data[:at] + struct.pack("<I", 5) + data[at + 4 :])
    rep = ReadReport()
    got = {t.trial_id for t in iter_file(bad, report=rep)}
    assert got == {t.trial_id for t in iter_file(session_file)} - trials_touching(
        records, c.start, c.end
    )
    assert f"damaged record (opcode 6) at bytes {c.start}..{c.end}" in rep.problems
    assert rep.chunks_damaged == 1 and rep.bytes_unreadable == c.end - c.start


def test_a_trial_event_that_is_not_json_is_named_and_the_read_goes_on(tmp_path) -> None:
    path = tmp_path / "notjson.mcap"
    fds = schemas.file_descriptor_set_bytes()
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start()
        trial_ch = w.register_channel(
            "/tacticli/trial", "json", w.register_schema("tacticli.Trial", "jsonschema", b"{}")
        )
        disp_ch = w.register_channel(
            "/robot/displacement",
            "protobuf",
            w.register_schema("tacticli.Displacement", "protobuf", fds),
        )
        w.add_message(trial_ch, 0, b"not json", 0)
        head = {"event": "start", "trial_id": "t1", "sensor": "robot", "object": "cup",
                "movement": {"id": "press", "kind": "press"}, "start_ns": 1}  # fmt: skip
        w.add_message(trial_ch, 1, json.dumps(head).encode(), 1)
        m = schemas.Displacement(trial_id="t1", values=[1.5], unit="mm")
        w.add_message(disp_ch, 2, m.SerializeToString(), 2)
        end = {"event": "end", "trial_id": "t1", "frames": {"robot/displacement": 1}}
        w.add_message(trial_ch, 3, json.dumps(end).encode(), 3)
        w.finish()
    rep = ReadReport()
    (t,) = list(iter_file(path, report=rep))
    assert t.trial_id == "t1" and t.streams["robot/displacement"]["disp_mm"].tolist() == [[1.5]]
    assert len(rep.problems) == 1
    assert rep.problems[0].startswith("unreadable record (opcode 5): JSONDecodeError(")
